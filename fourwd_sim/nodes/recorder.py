"""
``recorder``: records the project's topics into a rosbag2 (MCAP) directory.

Messages are stored as the CDR bytes rclpy receives (raw subscriptions), with
the node clock's receive time (sim time under ``use_sim_time``). The pending
chunk is flushed every ``flush_period_s``: a SIGKILL loses at most that much;
SIGINT/SIGTERM close the bag cleanly.

Its status on ``/diagnostics`` (``<namespace>/recorder: recording``, every second and at
once when a publisher is matched or lost) gives, for each recorded topic, how many
publishers its subscription is matched with and the messages recorded: what ``fourwd-sim
up --record`` and the demo wait on (discovery can take a few seconds). Its own status is
not recorded.
"""
from __future__ import annotations

from collections import deque
from datetime import datetime
import importlib
import sys
from types import MappingProxyType
from typing import Any, Mapping

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import serialize_message

from .common import DIAGNOSTICS_QOS, spin_node, ValidatedParameters
from .. import topics
from ..bag.writer import bag_qos, BagWriter
from ..messages import diagnostic_array
from ..params.node_settings import NODE_SPECS
from ..topics import LATCHED_TOPICS, TOPIC_TYPES

#: The task of the recorder's DiagnosticStatus (see :func:`fourwd_sim.topics.diagnostic_name`).
RECORDING_TASK = 'recording'
#: Status values: one per subscribed topic (the key), e.g. '2 publishers, 901 messages'
_TOPIC_VALUE = '{} publishers, {} messages'
#: the status messages it published last: not recorded (the bag holds what others said)
_OWN_STATUS_KEPT = 8


def topic_status(values: Mapping[str, str]) -> dict[str, tuple[int, int]]:
    """Return topic -> (matched publishers, messages recorded) from the status's values."""
    out = {}
    for key, text in values.items():
        if key.startswith('/'):
            publishers, messages = (int(part.split()[0]) for part in text.split(','))
            out[key] = (publishers, messages)
    return out


def watch_status(node: Node, recorder_fqn: str) -> dict[str, tuple[int, int]]:
    """
    Subscribe ``node`` to a recorder's status; return the dict it keeps up to date.

    topic -> (matched publishers, messages recorded), from the newest status of the
    recorder named ``recorder_fqn`` (e.g. '/car1/recorder'); empty until one arrives.
    """
    name = topics.diagnostic_name(recorder_fqn, RECORDING_TASK)
    status: dict[str, tuple[int, int]] = {}

    def on_diagnostics(msg: DiagnosticArray) -> None:
        for st in msg.status:
            if st.name == name:
                status.clear()
                status.update(topic_status({kv.key: kv.value for kv in st.values}))
    node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, on_diagnostics,
                             DIAGNOSTICS_QOS)
    return status


#: Topic (relative to the namespace) -> type of everything the project publishes.
PROJECT_TOPICS = TOPIC_TYPES

RECORD_QOS = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
#: Latched topics (the model parameters): subscribed transient local, so the
#: message published before the recorder started is recorded too.
RECORD_LATCHED_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                                durability=DurabilityPolicy.TRANSIENT_LOCAL)


def _message_class(msgtype: str) -> Any:
    pkg, kind, name = msgtype.split('/')
    return getattr(importlib.import_module(f'{pkg}.{kind}'), name)


class RecorderNode(Node):
    """Raw subscriptions straight into a bag; topics appearing later are picked up."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('recorder', **{'allow_undeclared_parameters': True, **kwargs})
        self._params = ValidatedParameters(self, NODE_SPECS['recorder'], lambda values: None,
                                           self._on_params)
        v = self._params.values
        out = v['output'] or datetime.now().strftime('fourwd_%Y%m%d_%H%M%S')
        self._bag = BagWriter(out, v['storage'])
        wanted = [t for t in v['topics'] if t] or list(PROJECT_TOPICS)
        self._pending = {self.resolve_topic_name(t): PROJECT_TOPICS.get(t) for t in wanted}
        self._latched = {self.resolve_topic_name(t) for t in LATCHED_TOPICS}
        self._subs: dict[str, Any] = {}
        self._matched: dict[str, int] = {}
        self._pub_diag = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS,
                                               DIAGNOSTICS_QOS)
        self._own_status: deque[bytes] = deque(maxlen=_OWN_STATUS_KEPT)
        n_topics = len(self._pending)
        self._subscribe_known()
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        # matching is checked often: a publisher matched late is reported within 0.1 s
        self.create_timer(0.1, self._check_matched, clock=steady)
        self.create_timer(0.5, self._subscribe_known, clock=steady)
        self.create_timer(1.0, self._publish_status, clock=steady)
        self._steady = steady
        self._flush_timer = self.create_timer(v['flush_period_s'], self._bag.flush, clock=steady)
        self.get_logger().info(f'recording {n_topics} topics into {out}')

    @property
    def applied(self) -> Mapping[str, Any]:
        """Return what the node applies now, by parameter name (read-only)."""
        return MappingProxyType({'flush_period_s': self._flush_timer.timer_period_ns * 1e-9})

    def _on_params(self, values: dict[str, Any]) -> None:
        """Apply a new flush period at once (the other settings are read-only)."""
        self.destroy_timer(self._flush_timer)
        self._flush_timer = self.create_timer(values['flush_period_s'], self._bag.flush,
                                              clock=self._steady)

    def _subscribe_known(self) -> None:
        graph = dict(self.get_topic_names_and_types())
        for topic, (msgtype, _) in list(self._subs.items()):
            # a topic published with another type than the table's (cmd_vel as a plain
            # Twist): record what is published; a bag holds one type per topic
            if topic in self._bag.counts or topic not in graph:
                continue
            types = sorted({i.topic_type for i in self.get_publishers_info_by_topic(topic)})
            if types and msgtype not in types:
                self.destroy_subscription(self._subs.pop(topic)[1])
                self._pending[topic] = types[0]
        for topic, msgtype in list(self._pending.items()):
            msgtype = msgtype or (graph.get(topic) or [None])[0]
            if msgtype is None:
                continue   # not seen yet; try again later
            self._subs[topic] = (msgtype, self.create_subscription(
                _message_class(msgtype), topic, self._writer_for(topic, msgtype),
                RECORD_LATCHED_QOS if topic in self._latched else RECORD_QOS, raw=True))
            del self._pending[topic]

    def _check_matched(self) -> None:
        """Publish the status at once when a subscription gains or loses a publisher."""
        matched = {t: sub.get_publisher_count() for t, (_, sub) in self._subs.items()}
        if matched != self._matched:
            self._matched = matched
            self._publish_status()

    def _publish_status(self) -> None:
        counts = self._bag.counts
        values = {'output': str(self._bag.path)} | {
            t: _TOPIC_VALUE.format(n, counts.get(t, 0)) for t, n in sorted(self._matched.items())}
        arr = diagnostic_array(
            topics.diagnostic_name(self.get_fully_qualified_name(), RECORDING_TASK),
            DiagnosticStatus.OK, f'{sum(counts.values())} messages on {len(counts)} topics',
            values, self.get_clock().now().to_msg())
        raw = serialize_message(arr)
        self._own_status.append(raw)
        self._pub_diag.publish(raw)

    def _writer_for(self, topic: str, msgtype: str):
        clock = self.get_clock()
        bag = self._bag

        own = self._own_status if topic == topics.DIAGNOSTICS else ()

        def write(data: bytes) -> None:
            if data in own:
                return      # its own status, come back through its subscription
            if topic not in bag.counts:
                # registered with its first message, when its publishers are known: the
                # bag keeps their QoS, which `ros2 bag play` replays with
                qos = [bag_qos(i.qos_profile) for i in self.get_publishers_info_by_topic(topic)]
                bag.add_topic(topic, msgtype, qos)
            bag.write(topic, clock.now().nanoseconds, data)
        return write

    def destroy_node(self) -> None:
        """Close the bag cleanly on the way out."""
        # after a signal the context is gone (no rosout): report on stderr
        try:
            self._bag.close()
            counts = ', '.join(f'{t} {n}' for t, n in self._bag.counts.items() if n)
            print(f'[recorder] bag {self._bag.path} closed: {counts}', file=sys.stderr)
        except Exception as exc:  # noqa: BLE001 - report, never hide the shutdown
            print(f'[recorder] closing the bag failed: {exc}', file=sys.stderr)
        super().destroy_node()


def main(args: list[str] | None = None) -> None:
    """Console script ``recorder``."""
    # not in any loop's path: rclpy's own executor, whose every edge case a bag relies on
    spin_node(RecorderNode, args, executor_kind='rclpy')


if __name__ == '__main__':
    main()
