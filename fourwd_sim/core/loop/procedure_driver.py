"""
The driver of a standard procedure in the Figure 1 loop, from what ``odom`` carries (no ROS).

One definition for ``fourwd-sim maneuver --loop closed`` offline and for the
``path_driver`` node: each state of the car is answered with the driver's inputs of the
reference model, a steering demand (rad) and an acceleration demand (m/s^2), stamped
with the state's time. The steering follows the procedure (a step, a ramp, a swept sine,
a sine with dwell, or the ISO 3888-2 lanes by pure pursuit); the acceleration demand is
a speed controller on the car's speed until ``hold_until_s``, 0 from then on.

The driver reads the state as the ``odom`` message carries it (:func:`odom_view`): the
yaw through the orientation quaternion. Offline and through the nodes it therefore sees
the same numbers, bit for bit.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, fields
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from ..model.vehicle import VX, VY, X, Y, YAW, YAW_RATE
from ...errors import InputError

#: The procedures the driver knows.
PROCEDURES = ('slowly-increasing-steer', 'step-steer', 'swept-sine', 'sine-with-dwell',
              'double-lane-change')
#: The speed controller before the steer (m/s^2 of demand per m/s of speed error).
DRIVER_SPEED_GAIN = 2.0
#: ISO 3888-2, full size (m): section lengths (lane 1, transition, lane 3, transition,
#: lane 5) and the offset between lanes 1 and 3.
DLC_SECTIONS_M = (12.0, 13.5, 11.0, 12.5, 12.0)
DLC_OFFSET_M = 1.0
#: The lane-change driver model: pure pursuit of the lanes' centre line, looking ahead
#: max(DLC_PREVIEW_S v, DLC_PREVIEW_MIN_M lambda) along it.
DLC_PREVIEW_S, DLC_PREVIEW_MIN_M = 0.15, 1.5


def yaw_quaternion(yaw_rad: float) -> tuple[float, float]:
    """Return (z, w) of the quaternion of a rotation by ``yaw_rad`` about z (x = y = 0)."""
    half = 0.5 * yaw_rad
    return math.sin(half), math.cos(half)


def quaternion_yaw(x: float, y: float, z: float, w: float) -> float:
    """Return the yaw (rad, about z) of a unit quaternion (ZYX Euler angles)."""
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


@dataclass(frozen=True)
class OdomView:
    """
    A state as ``odom`` carries it: stamp (s), pose in odom, twist in base_link.

    ``x_m``, ``y_m`` of the CoG, ``yaw_rad`` (through the quaternion), ``vx_m_s``,
    ``vy_m_s``, ``yaw_rate_rad_s``.
    """

    t_s: float
    x_m: float
    y_m: float
    yaw_rad: float
    vx_m_s: float
    vy_m_s: float
    yaw_rate_rad_s: float


def odom_view(t_s: float, state: np.ndarray) -> OdomView:
    """Return the state (NX,) at t_s (s) as the ``odom`` message of it reads."""
    z, w = yaw_quaternion(float(state[YAW]))
    return OdomView(t_s, float(state[X]), float(state[Y]), quaternion_yaw(0.0, 0.0, z, w),
                    float(state[VX]), float(state[VY]), float(state[YAW_RATE]))


class DriverSpecError(InputError):
    """A procedure driver's specification is refused; the message names the field."""


@dataclass(frozen=True)
class DriverSpec:
    """
    One procedure's driver, resolved to numbers (model scale, SI).

    Fields not used by ``maneuver`` stay 0. ``speed_m_s``: the speed held before the
    steer (``hold_until_s``, s; ``inf``: throughout); ``start_s``: the beginning of the
    steer; ``amplitude_rad``; step: ``rise_s``; ramp: ``rate_rad_s`` up to
    ``max_steering_rad``; swept sine: ``f0_hz`` to ``f1_hz`` over ``length_s``; sine with
    dwell: ``freq_hz``, ``dwell_s``; lane change: the car's width ``width_m`` (track plus
    tyre, unscaled), the length scale ``scale_length``, the straight ``run_in_m`` before
    the course and the steering limit ``max_steering_rad``, with the wheelbase
    ``wheelbase_m`` of the pursuit.
    """

    maneuver: str
    speed_m_s: float
    hold_until_s: float
    start_s: float = 0.0
    amplitude_rad: float = 0.0
    rise_s: float = 0.0
    rate_rad_s: float = 0.0
    max_steering_rad: float = 0.0
    f0_hz: float = 0.0
    f1_hz: float = 0.0
    length_s: float = 0.0
    freq_hz: float = 0.0
    dwell_s: float = 0.0
    width_m: float = 0.0
    scale_length: float = 1.0
    run_in_m: float = 0.0
    wheelbase_m: float = 0.0

    def __post_init__(self) -> None:
        if self.maneuver not in PROCEDURES:
            raise DriverSpecError(f'maneuver: {self.maneuver!r} is none of '
                                  f"{', '.join(PROCEDURES)}")
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name != 'maneuver' and not (isinstance(value, (int, float)) and
                                             not math.isnan(value)):
                raise DriverSpecError(f'{f.name}: expected a number, got {value!r}')
        if self.maneuver == 'double-lane-change' and not (self.width_m > 0.0 and
                                                          self.wheelbase_m > 0.0):
            raise DriverSpecError('double-lane-change: width_m and wheelbase_m must be > 0')

    def to_dict(self) -> dict[str, Any]:
        """Return the fields as a JSON-ready mapping (``inf`` as the string 'inf')."""
        return {k: ('inf' if isinstance(v, float) and math.isinf(v) else v)
                for k, v in asdict(self).items()}

    @classmethod
    def from_dict(cls, d: Any) -> 'DriverSpec':
        """Return the spec of a mapping (:meth:`to_dict`'s); :class:`DriverSpecError` if bad."""
        if not isinstance(d, dict):
            raise DriverSpecError(f'driver: expected a mapping, got {type(d).__name__}')
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise DriverSpecError(f'driver: unknown field {unknown[0]!r}')
        values: dict[str, Any] = {k: (math.inf if v == 'inf' else v) for k, v in d.items()}
        try:
            return cls(**values)
        except TypeError as exc:      # a required field missing
            raise DriverSpecError(f'driver: {exc}') from None


@dataclass(frozen=True)
class Course:
    """The ISO 3888-2 lanes at model scale: x from the course entry, lane edges in y (m)."""

    starts: tuple[float, ...]          # x of each section's start, and the end
    lanes: tuple[tuple[float, float], ...]   # (y_right, y_left) of sections 1, 3, 5

    @classmethod
    def of(cls, width_m: float, scale_length: float) -> 'Course':
        """
        Return the course for a car of width W (unscaled); the rest scaled by lambda.

        Lanes 1.1 W + 0.25 m, W + 1 m and 1.3 W + 0.25 m (at least 3 m), the absolute
        constants and the section lengths times ``scale_length``.
        """
        w, c = width_m, scale_length
        w1 = 1.1 * w + 0.25 * c
        w3 = w + 1.0 * c
        w5 = max(1.3 * w + 0.25 * c, 3.0 * c)
        lane1 = (-w1 / 2, w1 / 2)
        lane3 = (w1 / 2 + DLC_OFFSET_M * c, w1 / 2 + DLC_OFFSET_M * c + w3)
        lane5 = (-w1 / 2, -w1 / 2 + w5)
        starts = np.concatenate([[0.0], np.cumsum(DLC_SECTIONS_M) * c])
        return cls(tuple(float(x) for x in starts), (lane1, lane3, lane5))

    def centre(self, x: float) -> float:
        """Return the centre line's y at x: lane centres, cosine blends in the transitions."""
        ys = [0.5 * (a + b) for a, b in self.lanes]
        s = self.starts
        if x <= s[1]:
            return ys[0]
        if x < s[2]:
            w = (x - s[1]) / (s[2] - s[1])
            return ys[0] + (ys[1] - ys[0]) * 0.5 * (1 - math.cos(math.pi * w))
        if x <= s[3]:
            return ys[1]
        if x < s[4]:
            w = (x - s[3]) / (s[4] - s[3])
            return ys[1] + (ys[2] - ys[1]) * 0.5 * (1 - math.cos(math.pi * w))
        return ys[2]

    def lane_at(self, x: float) -> tuple[float, float] | None:
        """Return the lane edges (y_right, y_left) where x is in a lane, else None."""
        s = self.starts
        for k, (lo, hi) in zip((0, 2, 4), ((s[0], s[1]), (s[2], s[3]), (s[4], s[5]))):
            if lo <= x <= hi:
                return self.lanes[k // 2]
        return None


def sine_with_dwell_steering(amplitude: float, freq_hz: float, dwell_s: float):
    """Return steering(t) from the beginning of steer (t = 0) and the completion time (s)."""
    quarter = 0.25 / freq_hz
    end = 1.0 / freq_hz + dwell_s

    def steering(t: float) -> float:
        if t <= 0.0:
            return 0.0
        if t < 3 * quarter:
            return amplitude * math.sin(2 * math.pi * freq_hz * t)
        if t < 3 * quarter + dwell_s:
            return -amplitude
        if t < end:
            return amplitude * math.sin(2 * math.pi * freq_hz * (t - dwell_s))
        return 0.0

    return steering, end


class ProcedureDriver:
    """The procedure's driver: answers a state (:class:`OdomView`) with its two demands."""

    def __init__(self, spec: DriverSpec) -> None:
        self.spec = spec
        self.course = (Course.of(spec.width_m, spec.scale_length)
                       if spec.maneuver == 'double-lane-change' else None)
        self._swd = (sine_with_dwell_steering(spec.amplitude_rad, spec.freq_hz, spec.dwell_s)[0]
                     if spec.maneuver == 'sine-with-dwell' else None)

    def steering(self, view: OdomView) -> float:
        """Return the steering demand (rad) for the state."""
        s, t = self.spec, view.t_s
        if s.maneuver == 'step-steer':
            if t <= s.start_s:
                return 0.0
            return s.amplitude_rad * min((t - s.start_s) / s.rise_s, 1.0)
        if s.maneuver == 'slowly-increasing-steer':
            return min(s.rate_rad_s * t, s.max_steering_rad)
        if s.maneuver == 'swept-sine':
            tau = t - s.start_s
            if tau <= 0.0 or tau >= s.length_s:
                return 0.0
            k_rate = (s.f1_hz - s.f0_hz) / s.length_s
            return s.amplitude_rad * math.sin(2 * math.pi * (s.f0_hz * tau
                                                             + 0.5 * k_rate * tau * tau))
        if s.maneuver == 'sine-with-dwell':
            assert self._swd is not None
            return self._swd(t - s.start_s)
        return self._pursuit(view)

    def _pursuit(self, view: OdomView) -> float:
        """Pure pursuit of the lanes' centre line (the lane change's driver model)."""
        s, course = self.spec, self.course
        assert course is not None
        cx0 = view.x_m - s.run_in_m
        v = math.hypot(view.vx_m_s, view.vy_m_s)
        look = max(DLC_PREVIEW_S * v, DLC_PREVIEW_MIN_M * s.scale_length)
        # the point `look` ahead on the centre line, in the car's frame
        dx, dy = look, course.centre(cx0 + look) - view.y_m
        alpha = math.atan2(dy, dx) - view.yaw_rad
        delta = math.atan2(2.0 * s.wheelbase_m * math.sin(alpha), math.hypot(dx, dy))
        return min(max(delta, -s.max_steering_rad), s.max_steering_rad)

    def done(self, view: OdomView) -> bool:
        """Tell whether the procedure is over at the state (the lane change: course left)."""
        if self.course is None:
            return False
        return view.x_m - self.spec.run_in_m >= self.course.starts[-1]

    def at(self, view: OdomView) -> tuple[float, float]:
        """Return (steering demand rad, acceleration demand m/s^2) answering the state."""
        accel = 0.0
        if view.t_s < self.spec.hold_until_s:     # the speed held, then no demand
            accel = DRIVER_SPEED_GAIN * (self.spec.speed_m_s
                                         - math.hypot(view.vx_m_s, view.vy_m_s))
        return self.steering(view), accel


#: Largest maneuver file read, bytes.
MAX_MANEUVER_FILE_BYTES = 1024 ** 2


def plan_driver(doc: Any) -> tuple[DriverSpec, float]:
    """
    Return the driver and its run's length (s) of a maneuver document.

    The document is what ``fourwd-sim maneuver --ros`` writes and the ``maneuver`` topic
    carries: ``{"maneuver": ..., "plan": {"driver": {...}, "duration_s": ...}, ...}``.
    """
    plan = doc.get('plan') if isinstance(doc, dict) else None
    if not isinstance(plan, dict):
        raise DriverSpecError('maneuver: no "plan" mapping (written by fourwd-sim maneuver '
                              '--ros)')
    duration = plan.get('duration_s')
    if not (isinstance(duration, (int, float)) and math.isfinite(duration) and duration > 0):
        raise DriverSpecError(f'maneuver: plan.duration_s must be a time > 0, got {duration!r}')
    return DriverSpec.from_dict(plan.get('driver')), float(duration)


def load_maneuver_file(path: str) -> tuple[str, DriverSpec, float]:
    """Return a maneuver file's text, driver and run length (s); DriverSpecError if bad."""
    from ...params.rcl_yaml import read_text

    text = read_text(Path(path), 'maneuver file', MAX_MANEUVER_FILE_BYTES, DriverSpecError)
    try:
        doc = json.loads(text)
    except (ValueError, RecursionError) as exc:
        raise DriverSpecError(f'{path}: maneuver file is not valid JSON '
                              f'({str(exc).splitlines()[0][:120]})') from None
    spec, duration = plan_driver(doc)
    return text, spec, duration
