"""Shared pieces of the nodes: QoS profiles, schema parameters, throttled warnings, spin."""
from __future__ import annotations

import os
import re
import signal
import sys
import time
from typing import Any, Callable, Iterable, Sequence

from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                SetParametersResult)
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, LivelinessPolicy, QoSProfile,
                       ReliabilityPolicy)

from ..core.control.torque_only import TorqueOnlyMap
from ..core.loop.timekeeping import clock_conflict, Throttle
from ..errors import FourWDError, ParameterError
from ..params.flat_keys import from_flat, MODEL_PREFIXES, TYRE_CURVE_KEYS, tyre_rule
from ..params.model_params import ModelParams
from ..params.node_settings import is_known_key, unknown_key_message
from ..params.ros_args import shadowed
from ..params.schema import by_key, DOUBLE, DOUBLE_ARRAY, INTEGER, Spec

#: State outputs (odom, joint_states, tyre states, reference): reliable, so
#: that a recorder loses nothing; depth covers a second of scheduling hiccups.
STATE_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                       reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.VOLATILE)
#: The reference as its publishers offer it, and as the controller on sim time takes it:
#: STATE_QOS, TRANSIENT_LOCAL. Discovery between two new processes can take one 3 s
#: announcement period; a controller matched after the lockstep loop's first samples went
#: out gets them from the history, in order. VOLATILE readers (a recorder, a viewer, the
#: controller on the wall clock, where a reference's age is its arrival and a history
#: delivered late would look fresh) match it as before.
REFERENCE_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                           reliability=ReliabilityPolicy.RELIABLE,
                           durability=DurabilityPolicy.TRANSIENT_LOCAL)
#: Commands and driver inputs: reliable, latest matters.
COMMAND_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.VOLATILE)
#: Commands as the controller publishes them: COMMAND_QOS with a deeper history, so that
#: a recorder falling behind a lockstep loop that runs as fast as it can loses none (it
#: lost 26 of 3101 with 10; a reader keeps its own depth, the simulator's stays 10).
COMMAND_OUT_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                             reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.VOLATILE)
#: State as the simulator publishes it (odom, joint_states, tyre_states, the sensors): the
#: same deep writer history, for the same reason (a recorder the CPU starved for 0.7 s
#: lost 2 odom messages with STATE_QOS's 100: make demo, 2 cores, six processes).
STATE_OUT_QOS = COMMAND_OUT_QOS
#: The driver's stamped input: as STATE_QOS, with a 1 s AUTOMATIC liveliness lease, so
#: that a killed driver is known gone within a second (not the 20 s DDS lease) and a
#: lockstep reference model steps on under its driver timeout.
DRIVER_LEASE_S = 1.0
DRIVER_INPUT_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                              reliability=ReliabilityPolicy.RELIABLE,
                              durability=DurabilityPolicy.VOLATILE,
                              liveliness=LivelinessPolicy.AUTOMATIC,
                              liveliness_lease_duration=Duration(seconds=DRIVER_LEASE_S))
#: /clock as rclpy's time source subscribes to it (best effort is compatible).
CLOCK_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                       reliability=ReliabilityPolicy.RELIABLE)
#: /clock as the simulator publishes it: a recorder that fell behind the lockstep loop
#: lost 59 ticks with 10 (the same run as STATE_OUT_QOS's).
CLOCK_OUT_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                           reliability=ReliabilityPolicy.RELIABLE)
#: Latched state (the model parameters): the last one reaches late subscribers.
LATCHED_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
#: Diagnostics at 1 Hz.
DIAGNOSTICS_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                             reliability=ReliabilityPolicy.RELIABLE)
#: /tf as tf2's TransformBroadcaster publishes it.
TF_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                    reliability=ReliabilityPolicy.RELIABLE)
#: Visualisation markers: the newest matter.
MARKER_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=5,
                        reliability=ReliabilityPolicy.RELIABLE)
#: Seconds between checks of who publishes on the topics a node subscribes.
TOPIC_WATCH_PERIOD_S = 1.0


def descriptor(spec: Spec) -> ParameterDescriptor:
    """Return the ROS parameter descriptor of a schema spec (description with unit and range)."""
    unit = f', {spec.unit}' if spec.unit and spec.unit != '1' else ''
    rng = spec.range_text()
    d = ParameterDescriptor(name=spec.key, read_only=spec.read_only,
                            description=f'{spec.description}{unit}',
                            additional_constraints=f'valid: {rng}' if rng else '')
    if spec.kind == DOUBLE:
        # "mass: 3" is an integer in a parameters file: accept it for a double
        # (checked by the schema), and optional keys start unset (None)
        d.dynamic_typing = True
        if spec.low is not None and spec.high is not None and not spec.allow_inf:
            d.floating_point_range = [FloatingPointRange(
                from_value=float(spec.low), to_value=float(spec.high), step=0.0)]
    elif spec.kind == DOUBLE_ARRAY:
        d.dynamic_typing = True   # [0, 1, 0.5] is an integer-and-double list to rcl
    elif spec.kind == INTEGER and spec.low is not None and spec.high is not None:
        d.integer_range = [IntegerRange(from_value=int(spec.low), to_value=int(spec.high),
                                        step=0)]
    return d


def model_from_values(values: dict[str, Any]) -> ModelParams:
    """Build ModelParams from node parameter values (None: unset, the schema default)."""
    return from_flat({k: v for k, v in values.items() if k.startswith(MODEL_PREFIXES)})


def note_torque_only_map(node: Node, new: TorqueOnlyMap | None,
                         old: TorqueOnlyMap | None = None) -> TorqueOnlyMap | None:
    """Log where a torque-only limit map came from, once per map; return it."""
    if new is not None and new is not old:
        # a start that computes one takes seconds: say so, and where it is stored
        node.get_logger().info(f'torque-only limit map {new.origin}')
    return new


#: Parameters rclpy declares itself on every node.
ROS_OWN_PARAMETERS = ('use_sim_time', 'start_type_description_service')

#: The process's command line, for the checks of what it asked (set by spin_node).
COMMAND_LINE: list[str] = []


class ValidatedParameters:
    """
    Declares a node's parameters from the schema; validates, then applies, every change.

    The on-set callback is registered *before* declaration, so values from a
    parameters file or the command line are checked exactly like run-time
    ``ros2 param set`` calls: each value by its spec, then the whole set by
    ``validate(values)`` (raises ``ValueError`` with the reason). Accepted
    changes are applied in rclpy's post-set callback (``on_change(values)``).
    Overrides of keys no fourwd_sim node knows are warned about, naming the
    closest known key.
    """

    def __init__(self, node: Node, specs: Iterable[Spec],
                 validate: Callable[[dict[str, Any]], None],
                 on_change: Callable[[dict[str, Any]], None] | None = None) -> None:
        self._node = node
        self._specs = by_key(specs)
        self._validate = validate
        self._on_change = on_change
        self.values: dict[str, Any] = {}
        self._ready = False
        node.add_on_set_parameters_callback(self._on_set)
        node.add_post_set_parameters_callback(self._on_post_set)
        node.declare_parameters('', [(s.key, _ros_default(s), descriptor(s))
                                     for s in self._specs.values()])
        self.values = {k: s.check(_declared_value(node, k, s)) for k, s in self._specs.items()}
        # rclpy declares one parameter at a time: the set as a whole (e.g. all
        # of tyre.c1, c2, c3) is checked once they are all there
        try:
            validate(self.values)
        except (FourWDError, ValueError) as exc:
            raise ParameterError(f'invalid parameters: {exc}') from None
        self._ready = True
        for key in getattr(node, '_parameter_overrides', {}):
            if not is_known_key(key):
                node.get_logger().warning(unknown_key_message(key))
        for sh in shadowed(COMMAND_LINE, node.get_name(), node.get_namespace()):
            if sh.key in self.values and self.values[sh.key] != sh.given:
                node.get_logger().warning(
                    f"-p {sh.key}:={sh.given!r} has no effect: the '{sh.section}' section of "
                    f"{sh.path} sets {sh.key} and a node's own section beats -p (rcl); in "
                    f'force: {self.values[sh.key]!r}. To override it, give a second '
                    f'--params-file after it with that section and key')

    def _candidate(self, params: Sequence[Parameter]) -> dict[str, Any]:
        candidate = dict(self.values)
        for p in params:
            spec = self._specs.get(p.name)
            if spec is None:
                if self._ready and p.name not in ROS_OWN_PARAMETERS and \
                        not p.name.startswith('qos_overrides.'):
                    raise ParameterError(unknown_key_message(p.name) if not is_known_key(
                        p.name) else f'{p.name}: not a parameter of this node')
                continue  # e.g. use_sim_time: not ours
            if p.value is None and self._ready and p.name not in TYRE_CURVE_KEYS:
                raise ParameterError(f'{p.name}: cannot be unset at run time')
            value = p.value
            if value is None and isinstance(spec.default, (list, tuple)):
                value = list(spec.default)   # an empty list declared unset
            candidate[p.name] = value if value is None else spec.check(value)
        for key, spec in self._specs.items():
            candidate.setdefault(key, spec.default)
        if self._ready and TYRE_CURVE_KEYS[0] in self._specs:
            candidate = tyre_rule(candidate, (p.name for p in params))
        return candidate

    def _on_set(self, params: Sequence[Parameter]) -> SetParametersResult:
        try:
            candidate = self._candidate(params)
            if self._ready:
                self._validate(candidate)
        except (FourWDError, ValueError) as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def _on_post_set(self, params: Sequence[Parameter]) -> None:
        candidate = self._candidate(params)
        changed = candidate != self.values
        self.values = candidate
        if changed and self._ready and self._on_change is not None:
            self._on_change(candidate)
        if self._ready:
            self._follow_up(candidate)

    def _follow_up(self, values: dict[str, Any]) -> None:
        """Show the keys a rule changed (the tyre curve) as ROS parameters too, next turn."""
        node = self._node
        stale = [k for k in TYRE_CURVE_KEYS if k in self._specs
                 and node.get_parameter(k).value != values[k]]
        if not stale:
            return
        update = [Parameter(k, Parameter.Type.NOT_SET) if values[k] is None else
                  Parameter(k, value=values[k]) for k in stale]

        def once() -> None:
            node.destroy_timer(timer)
            node.set_parameters_atomically(update)
        timer = node.create_timer(0.0, once, clock=Clock(clock_type=ClockType.STEADY_TIME))


def _ros_default(spec: Spec) -> Any:
    if isinstance(spec.default, (list, tuple)):
        if spec.default:
            return list(spec.default)
        # rclpy cannot type an empty list: a dynamically typed double list starts
        # unset, a string list is declared by its type (its value stays unset)
        return None if spec.kind == DOUBLE_ARRAY else Parameter.Type.STRING_ARRAY
    return spec.default


def _declared_value(node: Node, key: str, spec: Spec) -> Any:
    from rclpy.exceptions import ParameterUninitializedException

    try:
        value = node.get_parameter(key).value
    except ParameterUninitializedException:
        value = None
    if value is None and isinstance(spec.default, (list, tuple)):
        return list(spec.default)
    return value


_VALUES = re.compile(r'\(.*?\)|\[.*?\]|[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?|nan|inf')


class RejectionLog:
    """
    Counts rejected messages per topic and warns, throttled per topic and kind.

    ``kind`` names the sort of problem (e.g. "not finite"), not the value, so
    a stream of ever-different bad values is one warning per period.
    """

    def __init__(self, node: Node, period_s: float = 2.0) -> None:
        self._node = node
        self._throttle = Throttle(period_s)
        self.counts: dict[str, int] = {}

    def reject(self, topic: str, reason: str, kind: str | None = None) -> None:
        """Count a rejected message; warn unless this topic and kind warned recently."""
        self.counts[topic] = self.counts.get(topic, 0) + 1
        if kind is None:
            # the reason without its values: "steering # rad is beyond +-pi/#"
            kind = _VALUES.sub('#', reason)
        if self._throttle.should_log(topic, kind, time.monotonic()):
            more = self._throttle.take_suppressed(topic, kind)
            self._node.get_logger().warning(
                f"rejected message on '{topic}': {reason} "
                f'({self.counts[topic]} rejected on this topic so far)'
                + (f', {more} like it not logged' if more else ''))

    @property
    def total(self) -> int:
        return sum(self.counts.values())


def warn_throttled(node: Node, throttle: Throttle, topic: str, message: str) -> None:
    """Warn about a message on ``topic`` that was taken but changed (a clamp), throttled."""
    if throttle.should_log(topic, 'changed', time.monotonic()):
        node.get_logger().warning(f"on '{topic}': {message}")


def type_name(msg_class: Any) -> str:
    """'pkg/msg/Name' of a message class, as the ROS graph names types."""
    module = msg_class.__module__.split('.')
    return f'{module[0]}/{module[1]}/{msg_class.__name__}'


class TopicWatch:
    """
    Never silence on a command topic: warns about publishers the node cannot hear.

    A publisher of another type on a subscribed topic (the graph knows its type) gets a
    warning naming the expected type within ``TOPIC_WATCH_PERIOD_S``; a publisher whose QoS
    cannot match the subscription gets one naming the topic and the policy (rmw's
    incompatible-QoS event). Each (topic, type, node) is reported once.
    """

    def __init__(self, node: Node) -> None:
        from rclpy.clock import Clock, ClockType

        self._node = node
        self._expected: dict[str, str] = {}      # resolved topic -> type name
        self._also: dict[str, set[str]] = {}      # resolved topic -> types not warned about
        self._reported: set[tuple[str, str, str]] = set()
        self.warnings = 0
        node.create_timer(TOPIC_WATCH_PERIOD_S, self.check,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))

    def expect(self, topic: str, msg_class: Any, also: Iterable[str] = ()) -> None:
        """Watch a topic the node subscribes with ``msg_class`` (``also``: types it may take)."""
        resolved = self._node.resolve_topic_name(topic)
        self._expected[resolved] = type_name(msg_class)
        self._also[resolved] = set(also)

    def events(self, topic: str, offer: str = 'reliable, volatile') -> Any:
        """
        Return subscription event callbacks that report incompatible QoS on ``topic``.

        ``offer``: what a publisher must offer, for the warning.
        """
        from rclpy.event_handler import SubscriptionEventCallbacks

        resolved = self._node.resolve_topic_name(topic)

        def incompatible(event: Any) -> None:
            policy = getattr(event.last_policy_kind, 'name', str(event.last_policy_kind))
            policy = policy.replace('RMW_QOS_POLICY_', '').lower()
            self.warnings += 1
            self._node.get_logger().warning(
                f"a publisher on '{resolved}' offers a QoS incompatible with this subscription "
                f'(policy: {policy}; {event.total_count} incompatible so far): its messages '
                f'are not received; publish {policy} as this node subscribes '
                f'(e.g. {offer})')
        return SubscriptionEventCallbacks(incompatible_qos=incompatible)

    def check(self) -> None:
        """Warn about each publisher of an unexpected type (once per topic, type, node)."""
        node = self._node
        for topic, expected in self._expected.items():
            try:
                infos = node.get_publishers_info_by_topic(topic)
            except Exception:  # noqa: BLE001 - the context is going down
                return
            for info in infos:
                if info.topic_type == expected or info.topic_type in self._also.get(topic, ()):
                    continue
                who = f"{info.node_namespace.rstrip('/')}/{info.node_name}"
                key = (topic, info.topic_type, who)
                if key in self._reported:
                    continue
                self._reported.add(key)
                self.warnings += 1
                node.get_logger().warning(
                    f"'{who}' publishes {info.topic_type} on '{topic}', which expects "
                    f'{expected}: its messages are ignored')


CMD_VEL_TYPES = {'stamped': 'geometry_msgs/msg/TwistStamped', 'plain': 'geometry_msgs/msg/Twist'}


def cmd_vel_mode(node: Node, values: dict[str, Any]) -> str:
    """Return ``cmd_vel_type`` (auto, stamped, plain); the deprecated alias if given."""
    mode = values['cmd_vel_type']
    if 'cmd_vel_stamped' in getattr(node, '_parameter_overrides', {}):
        node.get_logger().warning('cmd_vel_stamped is deprecated: use cmd_vel_type '
                                  '(stamped | plain | auto)')
        if mode == 'auto':
            mode = 'stamped' if values['cmd_vel_stamped'] else 'plain'
    return mode


class CmdVelSubscriber:
    """
    The ``cmd_vel`` subscription of a node, as TwistStamped, Twist, or the type first seen.

    ``auto``: subscribed as TwistStamped (the Jazzy convention) until the first publisher
    appears in the graph (looked at on the steady clock); a plain Twist one makes it
    resubscribe as Twist. From then on the node's :class:`TopicWatch` warns about
    publishers of the other type.
    """

    def __init__(self, node: Node, topic: str, callback: Callable[[Any], None], qos: Any,
                 mode: str, watch: 'TopicWatch | None') -> None:
        self._node, self._topic, self._callback, self._qos = node, topic, callback, qos
        self._watch = watch
        self.mode = mode
        self._timer = None
        self._sub = None
        if mode == 'auto':
            self._resolved = node.resolve_topic_name(topic)
            self._subscribe('stamped', watched=False)
            self._timer = node.create_timer(0.2, self._look,
                                            clock=Clock(clock_type=ClockType.STEADY_TIME))
        else:
            self._subscribe(mode)

    def _subscribe(self, mode: str, watched: bool = True) -> None:
        from geometry_msgs.msg import Twist, TwistStamped

        kind = TwistStamped if mode == 'stamped' else Twist
        if self._sub is not None:
            self._node.destroy_subscription(self._sub)
        if self._watch is not None:
            # auto, undecided: a plain Twist publisher is not wrong (it will be taken)
            self._watch.expect(self._topic, kind,
                               () if watched else (CMD_VEL_TYPES['plain'],))
        events = self._watch.events(self._topic) if self._watch is not None else None
        self._sub = self._node.create_subscription(kind, self._topic, self._callback,
                                                   self._qos, event_callbacks=events)
        self.mode = mode

    def _look(self) -> None:
        try:
            infos = self._node.get_publishers_info_by_topic(self._resolved)
        except Exception:  # noqa: BLE001 - the context is going down
            return
        for info in infos:
            for mode, name in CMD_VEL_TYPES.items():
                if info.topic_type == name:
                    self._node.destroy_timer(self._timer)
                    self._node.get_logger().info(
                        f"cmd_vel_type auto: '{self._resolved}' as {name} (the type of "
                        f"'{info.node_name}')")
                    if mode != 'stamped':
                        self._subscribe(mode)           # Twist: subscribe again as that
                    elif self._watch is not None:
                        self._watch.expect(self._topic, self._sub.msg_type)
                    return


def _die(message: str) -> None:
    """One line on stderr and exit code 2 (bad parameters file, value or setting)."""
    import rclpy

    print(f'error: {message}', file=sys.stderr)
    rclpy.try_shutdown()
    sys.exit(2)


def refuse_second_clock(node: Node, clock_topic: str, wait_s: float,
                        own_publisher: bool) -> None:
    """
    Raise FourWDError naming the other node if someone else publishes ``clock_topic``.

    Looks for ``wait_s`` (discovery takes time); an endpoint whose node name the graph
    does not know yet gets 1 s more for the name.
    """
    deadline = time.monotonic() + wait_s
    names_deadline: float | None = None
    me = (node.get_name(), node.get_namespace())
    while True:
        now = time.monotonic()
        others = [(i.node_name, i.node_namespace)
                  for i in node.get_publishers_info_by_topic(clock_topic)]
        if own_publisher and me in others:
            others.remove(me)
        if others:
            names_deadline = names_deadline or now + 1.0
            error = clock_conflict(others, clock_topic, now >= names_deadline)
            if error:
                raise FourWDError(error)
        elif now >= deadline:
            return
        time.sleep(0.05)


def watched(publisher: Any) -> bool:
    """
    Tell whether anything subscribes to ``publisher`` now.

    The nodes skip building and sending what nobody reads (tyre states, TF, markers,
    tracking error): the graph query costs a few µs, the message tens.
    """
    return publisher.get_subscription_count() > 0


#: set to ``rclpy`` to spin the nodes in rclpy's own executor
EXECUTOR_ENV = 'FOURWD_SIM_EXECUTOR'


#: Set to 1, no node process starts (the test suite's check of its ``ros`` marker).
NODES_FORBIDDEN_ENV = 'FOURWD_NODES_FORBIDDEN'


def make_executor(context: Any, kind: str | None = None) -> Any:
    """
    Return the executor a node spins in: :class:`~fourwd_sim.nodes.executor.FastExecutor`.

    ``kind='rclpy'``, or ``FOURWD_SIM_EXECUTOR=rclpy`` in the environment, gives rclpy's
    own ``SingleThreadedExecutor`` instead (to compare, or to rule ours out).
    """
    if (kind or os.environ.get(EXECUTOR_ENV, '')) == 'rclpy':
        from rclpy.executors import SingleThreadedExecutor
        return SingleThreadedExecutor(context=context)
    from .executor import FastExecutor
    return FastExecutor(context=context)


#: Steady seconds a node on sim time waits for its first /clock before it says so.
CLOCK_WAIT_S = 5.0


class ClockWatch:
    """
    A node with ``use_sim_time: true`` and no ``/clock`` does nothing: say so, once.

    After :data:`CLOCK_WAIT_S` on the steady clock without a tick it logs one warning
    naming ``use_sim_time``; :attr:`missing` tells the node's diagnostics (WARN).
    """

    def __init__(self, node: Node) -> None:
        self.node = node
        self.missing = False
        self._start = time.monotonic()
        self._timer = None
        if node.get_parameter('use_sim_time').value:
            self._timer = node.create_timer(0.5, self._check,
                                            clock=Clock(clock_type=ClockType.STEADY_TIME))

    def _check(self) -> None:
        if self.node.get_clock().now().nanoseconds > 0:
            self.missing = False
            self.node.destroy_timer(self._timer)
            return
        if not self.missing and time.monotonic() - self._start >= CLOCK_WAIT_S:
            self.missing = True
            self.node.get_logger().warning(
                f'use_sim_time is true but no /clock arrived in {CLOCK_WAIT_S:g} s: nothing '
                'happens until one does (start the simulator with publish_clock:=true, or '
                'run this node with use_sim_time:=false)')


#: Set once SIGINT or SIGTERM arrived (see _note_stop_signals).
STOP_ASKED = False


def _note_stop_signals() -> None:
    """
    Remember a SIGINT/SIGTERM before rclpy's handlers chain to Python's.

    A KeyboardInterrupt raised while pybind11 converts a message (``take_message``) comes
    out as a RuntimeError ("Unable to convert call argument") with the context still up:
    without this the node took its own Ctrl-C for a crash and exited 1 (1 in ~30 stops of
    the restart tests).
    """
    def stop(signum: int, frame: Any) -> None:
        global STOP_ASKED
        STOP_ASKED = True
        raise KeyboardInterrupt

    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, stop)


def _hold_stop_signals() -> None:
    """
    From here on a SIGINT/SIGTERM is noted, never raised: the node is shutting down.

    Ctrl-C at a terminal signals the whole process group, so a node started by
    ``fourwd-sim up`` (or ``ros2 launch``) gets the terminal's SIGINT and then its
    parent's: the second one raised KeyboardInterrupt inside the recorder's
    ``BagWriter.close()``, and the bag lost its summary and metadata.yaml.
    """
    def note(signum: int, frame: Any) -> None:
        global STOP_ASKED
        STOP_ASKED = True

    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, note)


def spin_node(node_factory: Callable[[], Node], args: Sequence[str] | None = None,
              executor_kind: str | None = None) -> None:
    """Init rclpy, spin the node until Ctrl-C or shutdown, clean up (see make_executor)."""
    import gc

    if os.environ.get(NODES_FORBIDDEN_ENV) == '1':
        # the test suite sets it for tests not marked `ros`: `-m "not ros"` must start none
        _die(f'{NODES_FORBIDDEN_ENV}=1: this process may not start a node (a test that '
             'starts node processes is marked @pytest.mark.ros)')

    import rclpy
    from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
    from rclpy.executors import ExternalShutdownException
    from rclpy.signals import uninstall_signal_handlers

    COMMAND_LINE[:] = list(sys.argv if args is None else args)
    _note_stop_signals()
    try:
        rclpy.init(args=args)
    except Exception as exc:  # noqa: BLE001 - rcl's argument/params-file errors (RCLError)
        # e.g. a missing or malformed --params-file: rcl's reason, one line
        reason = ' '.join(str(exc).split())
        _die(f'cannot start: {reason}')
    node = executor = None
    try:
        node = node_factory()
        if not hasattr(node, 'clock_watch'):
            node.clock_watch = ClockWatch(node)     # type: ignore[attr-defined]
        # Everything allocated so far (modules, the node, numba kernels) lives
        # for the whole run: keep it out of the collector, so that periodic
        # collections stay short and do not show up as gaps in the 100 Hz output.
        gc.collect()
        gc.freeze()
        executor = make_executor(node.context, executor_kind)
        rclpy.spin(node, executor=executor)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (InvalidParameterValueException, InvalidParameterTypeException) as exc:
        # a bad value in the parameters file: one clear line, exit code 2
        _die(f"invalid parameter: {' '.join(str(exc).split())}")
    except FourWDError as exc:
        _die(str(exc))   # a setting the node cannot work with (e.g. output exists)
    except Exception:
        # SIGINT/SIGTERM shut the context down while a callback was using it
        # (e.g. a graph query): that is the shutdown asked for, not a crash.
        # With the context still up, it is a real error and propagates.
        if node is None or (node.context.ok() and not STOP_ASKED):
            raise
    finally:
        # before rclpy's handlers go: their uninstall puts Python's trampoline back, which
        # then calls the handler set here
        _hold_stop_signals()
        # rclpy's signal thread triggers the executors' SIGINT guard conditions from a
        # lock-free list: destroying one while it does crashed the recorder (SIGSEGV in
        # rcl_trigger_guard_condition, 2 exits in ~360 here). Uninstalling joins the thread.
        uninstall_signal_handlers()
        if executor is not None:
            executor.shutdown()         # before the node and the context go
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
