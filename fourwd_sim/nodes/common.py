"""Shared pieces of the nodes: QoS profiles, validated parameters, throttled warnings."""
from __future__ import annotations

from dataclasses import dataclass
import math
import sys
import time
from typing import Any, Callable, Iterable, Sequence

from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                SetParametersResult)
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from ..core.errors import FourWDError
from ..core.params import from_flat, MODEL_PREFIXES, ModelParams

#: State outputs (odom, joint_states, tyre states, reference): reliable, so
#: that a recorder loses nothing; depth covers a second of scheduling hiccups.
STATE_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                       reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.VOLATILE)
#: Commands and driver inputs: reliable, latest matters.
COMMAND_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.VOLATILE)
#: /clock as rclpy's time source subscribes to it (best effort is compatible).
CLOCK_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                       reliability=ReliabilityPolicy.RELIABLE)
#: Diagnostics at 1 Hz.
DIAGNOSTICS_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                             reliability=ReliabilityPolicy.RELIABLE)


@dataclass(frozen=True)
class Spec:
    """One declared parameter: default, description and (numeric) range."""

    name: str
    default: Any
    description: str
    low: float | None = None
    high: float | None = None
    read_only: bool = False

    def descriptor(self) -> ParameterDescriptor:
        d = ParameterDescriptor(name=self.name, description=self.description,
                                read_only=self.read_only)
        if isinstance(self.default, (bool, str, list)):
            return d
        # "mass: 3" in YAML is an integer; accept it for a double and check
        # the number ourselves rather than fail on the type.
        d.dynamic_typing = True
        if self.low is not None and self.high is not None:
            if isinstance(self.default, int):
                d.integer_range = [IntegerRange(from_value=int(self.low),
                                                to_value=int(self.high), step=0)]
            else:
                d.floating_point_range = [FloatingPointRange(
                    from_value=float(self.low), to_value=float(self.high), step=0.0)]
        return d


def _model_specs() -> list[Spec]:
    inf = 1e9
    return [
        Spec('vehicle.mass', 3.5, 'vehicle mass, kg', 1e-3, 1e4),
        Spec('vehicle.yaw_inertia', 0.047, 'yaw moment of inertia J_z, kg m^2', 1e-6, 1e5),
        Spec('vehicle.cog_to_front_axle', 0.16, 'l_f, CoG to front axle, m', 0.0, 10.0),
        Spec('vehicle.cog_to_rear_axle', 0.17, 'l_r, CoG to rear axle, m', 0.0, 10.0),
        Spec('vehicle.track_width', 0.24, "track width (the report's l_w), m", 1e-3, 5.0),
        Spec('vehicle.wheel_radius', 0.05, 'unloaded wheel radius r_0, m', 1e-3, 2.0),
        Spec('vehicle.tyre_vertical_stiffness', 2e4, 'tyre vertical stiffness k_w, N/m',
             1.0, 1e9),
        Spec('vehicle.wheel_inertia', 1e-4, 'wheel spin inertia J_w, kg m^2', 1e-7, 100.0),
        Spec('vehicle.max_steering_angle', 0.4, 'steering command limit, rad', 1e-3, 1.5708),
        Spec('vehicle.max_wheel_torque', 0.6, 'per-wheel torque command limit, N m', 1e-3, inf),
        Spec('vehicle.rolling_resistance', 0.0, 'rolling resistance coefficient f_r', 0.0, 0.5),
        Spec('tyre.surface', 'dry_asphalt',
             'Table 2 surface: dry_asphalt, wet_asphalt, dry_concrete, dry_cobblestones, '
             'wet_cobblestones, snow, ice (changeable at run time)'),
        Spec('reference.front_axle_cornering_stiffness', 0.0,
             'C_f of the reference model, N/rad (0 = 2 c Fz_f of the surface)', 0.0, 1e7),
        Spec('reference.rear_axle_cornering_stiffness', 0.0,
             'C_r of the reference model, N/rad (0 = 2 c Fz_r of the surface)', 0.0, 1e7),
        Spec('reference.understeer_gradient', 0.005,
             'understeer gradient K of the reference, rad/(m/s^2) (0 = the printed, '
             'neutral-steer model)', 0.0, 1.0),
        Spec('reference.friction_margin', 0.85,
             'fraction of mu_peak g the reference may ask for', 0.05, 1.0),
        Spec('reference.max_side_slip', 0.1047, 'bound on the reference side slip, rad',
             1e-3, 0.785),
    ]


MODEL_SPECS: tuple[Spec, ...] = tuple(_model_specs())


STEERING_MODE_SPEC = Spec(
    'steering_mode', 'steer', 'steer: steering and torque vectoring; torque_only: steering '
    'held at 0, the car turns by wheel torques alone (the reference is bounded to match)')


def model_from_values(values: dict[str, Any]) -> ModelParams:
    """Build ModelParams from node parameter values (0 stiffness means 'default')."""
    flat = {k: v for k, v in values.items() if k.startswith(MODEL_PREFIXES)}
    if 'steering_mode' in values:
        flat['reference.steering_mode'] = values['steering_mode']
    for key in ('reference.front_axle_cornering_stiffness',
                'reference.rear_axle_cornering_stiffness'):
        if flat.get(key) in (0, 0.0):
            flat.pop(key, None)
    return from_flat(flat)


class ValidatedParameters:
    """
    Declares parameters with descriptors; every change is validated first.

    The on-set callback is registered *before* declaration, so values from a
    parameters file or the command line are checked exactly like run-time
    ``ros2 param set`` calls. ``validate(values)`` raises ``ValueError``
    (message = the reason); ``on_change(values)`` runs after acceptance.
    """

    def __init__(self, node: Node, specs: Iterable[Spec],
                 validate: Callable[[dict[str, Any]], None],
                 on_change: Callable[[dict[str, Any]], None] | None = None) -> None:
        self._node = node
        self._specs = {s.name: s for s in specs}
        self._validate = validate
        self._on_change = on_change
        self.values: dict[str, Any] = {}
        self._ready = False
        node.add_on_set_parameters_callback(self._on_set)
        node.declare_parameters('', [(s.name, s.default, s.descriptor())
                                     for s in self._specs.values()])
        self.values = {s: _coerce(self._specs[s], node.get_parameter(s).value)
                       for s in self._specs}
        self._ready = True

    def _on_set(self, params: Sequence[Parameter]) -> SetParametersResult:
        candidate = dict(self.values)
        for p in params:
            if p.name not in self._specs:
                continue  # e.g. use_sim_time: not ours
            spec = self._specs[p.name]
            value = p.value
            reason = _type_error(spec, value)
            if reason:
                return SetParametersResult(successful=False, reason=reason)
            candidate[p.name] = _coerce(spec, value)
        for name, spec in self._specs.items():
            candidate.setdefault(name, spec.default)
        try:
            self._validate(candidate)
        except (FourWDError, ValueError) as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        changed = candidate != self.values
        self.values = candidate
        if changed and self._ready and self._on_change is not None:
            self._on_change(candidate)
        return SetParametersResult(successful=True)


def _coerce(spec: Spec, value: Any) -> Any:
    if isinstance(spec.default, float) and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    return value


def _type_error(spec: Spec, value: Any) -> str:
    d = spec.default
    if isinstance(d, list):
        ok = isinstance(value, list) and all(isinstance(x, str) for x in value)
    elif isinstance(d, bool):
        ok = isinstance(value, bool)
    elif isinstance(d, str):
        ok = isinstance(value, str)
    elif isinstance(d, int):
        ok = isinstance(value, int) and not isinstance(value, bool)
    else:
        ok = isinstance(value, (int, float)) and not isinstance(value, bool)
    if not ok:
        return f'{spec.name}: expected {type(d).__name__}, got {value!r}'
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        if not math.isfinite(value):
            return f'{spec.name}: must be finite, got {value!r}'
        if spec.low is not None and value < spec.low:
            return f'{spec.name}: must be >= {spec.low}, got {value!r}'
        if spec.high is not None and value > spec.high:
            return f'{spec.name}: must be <= {spec.high}, got {value!r}'
    return ''


class RejectionLog:
    """Counts rejected messages per (topic, reason) and warns, throttled."""

    def __init__(self, node: Node, period_s: float = 2.0) -> None:
        self._node = node
        self._period_s = period_s
        self._last: dict[tuple[str, str], float] = {}
        self.counts: dict[str, int] = {}

    def reject(self, topic: str, reason: str) -> None:
        self.counts[topic] = self.counts.get(topic, 0) + 1
        key = (topic, reason.split(' (')[0])
        now = time.monotonic()
        if now - self._last.get(key, -math.inf) >= self._period_s:
            self._last[key] = now
            self._node.get_logger().warning(
                f"rejected message on '{topic}': {reason} "
                f'({self.counts[topic]} rejected on this topic so far)')

    @property
    def total(self) -> int:
        return sum(self.counts.values())


def spin_node(node_factory: Callable[[], Node], args: Sequence[str] | None = None) -> None:
    """Init rclpy, spin the node until Ctrl-C or shutdown, clean up."""
    import rclpy
    from rclpy.exceptions import InvalidParameterValueException
    from rclpy.executors import ExternalShutdownException

    import gc

    rclpy.init(args=args)
    node = None
    try:
        node = node_factory()
        # Everything allocated so far (modules, the node, numba kernels) lives
        # for the whole run: keep it out of the collector, so that periodic
        # collections stay short and do not show up as gaps in the 100 Hz output.
        gc.collect()
        gc.freeze()
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except InvalidParameterValueException as exc:
        # a bad value in the parameters file: one clear line, exit code 2
        print(f'error: invalid parameter: {exc}', file=sys.stderr)
        rclpy.try_shutdown()
        sys.exit(2)
    except Exception:
        # SIGINT/SIGTERM shut the context down while a callback was using it
        # (e.g. a graph query): that is the shutdown asked for, not a crash.
        # With the context still up, it is a real error and propagates.
        if node is None or node.context.ok():
            raise
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
