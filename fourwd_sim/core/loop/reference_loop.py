"""
The reference model's time keeping and driver inputs, free of ROS.

:class:`ReferenceRunner` advances a
:class:`~fourwd_sim.core.control.reference.ReferenceGenerator` to the times the node
clock gives it, with the driver's demands held in between:

* every input source (the plain ``driver/*`` topics, the stamped
  ``driver/input`` the ``driver`` executable publishes, later Ackermann or
  Twist commands) goes through :meth:`ReferenceRunner.demand`, so one
  timeout covers them all: no valid acceleration demand for
  ``timeout_s`` and the reference brakes to standstill at ``decel_m_s2``
  until a fresh demand arrives; a stale steering demand holds;
* on sim time with a stamped source present, the interval [t0, t1] is
  integrated only once that source's input for t0 is in (no wall-clock wait
  decides what the reference does): the loop is deterministic;
* on sim time nothing is published before the first demand that says how
  fast to go (an acceleration, a speed target or a stamped input; a steering
  demand alone does not start it), and with a stamped source connected not
  before that source's first input: the loop cannot start before its driver
  is there, nor on the half of its inputs whose subscription matched first.
"""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass
import math

from ..control.reference import ReferenceGenerator
from ...checks import positive
from ...errors import InputError

#: Stamps within this are the same instant (stamps are whole nanoseconds).
STAMP_EPS_S = 1e-6
#: Below this reference speed a yaw-rate target does not steer (m/s).
YAW_RATE_MIN_SPEED_M_S = 0.1
#: Small steering angle that probes the linear model's steady yaw-rate gain (rad).
_GAIN_PROBE_RAD = 1e-3


@dataclass(frozen=True)
class Target:
    """
    A speed target with either a steering or a yaw-rate target (cmd_vel, drive).

    ``speed_m_s`` is reached at ``accel_limit_m_s2`` (None: the runner's max_accel), exactly
    (the reference speed integrates the acceleration). A negative speed brakes to standstill
    and holds: the reference drives forward only. ``steering_rad`` moves at
    ``steering_rate_rad_s`` (None: at once); ``yaw_rate_rad_s`` is turned into the steering
    whose steady yaw rate of the reference model it is, within the friction bound.
    """

    speed_m_s: float
    accel_limit_m_s2: float | None = None
    steering_rad: float | None = None
    steering_rate_rad_s: float | None = None
    yaw_rate_rad_s: float | None = None


@dataclass(frozen=True)
class ReferenceSample:
    """One published reference: time (s), speed (m/s), side slip (rad), yaw rate (rad/s)."""

    t: float
    v_r: float
    beta_r: float
    r_r: float


class ReferenceRunner:
    """Reference state over node-clock time, from time-stamped driver demands."""

    def __init__(self, gen: ReferenceGenerator, period_s: float, timeout_s: float = 0.5,
                 decel_m_s2: float = 2.0, max_accel_m_s2: float = 20.0,
                 wait_for_first_demand: bool = False) -> None:
        if not (math.isfinite(period_s) and period_s > 0.0):
            raise InputError(f'period_s: must be > 0, got {period_s!r}')
        self.gen = gen
        self.period_s = period_s
        self.timeout_s = timeout_s
        self.decel_m_s2 = decel_m_s2
        self.max_accel_m_s2 = max_accel_m_s2
        self.wait_for_first_demand = wait_for_first_demand
        self.t: float | None = None           # time of the current state
        self.steering = 0.0
        self.accel = 0.0
        self.accel_time = -math.inf           # node-clock time of the last valid accel demand
        self.demands = 0
        self._stamped: deque[tuple[float, float, float]] = deque()
        self._stamped_until = -math.inf       # newest stamp of the stamped source
        self._rebase = False
        self.target: Target | None = None     # a speed target in charge (cmd_vel, drive)

    def configure(self, timeout_s: float, decel_m_s2: float, max_accel_m_s2: float) -> None:
        """
        Set the driver timeout (s), the braking after it (m/s^2) and the acceleration bound.

        They apply from the next step on; the nodes call this with their parameters.
        """
        for name, value in (('driver_timeout_s', timeout_s),
                            ('driver_timeout_deceleration', decel_m_s2),
                            ('max_acceleration', max_accel_m_s2)):
            positive(name, value)
        self.timeout_s, self.decel_m_s2, self.max_accel_m_s2 = \
            float(timeout_s), float(decel_m_s2), float(max_accel_m_s2)

    # -- demands ------------------------------------------------------------
    def demand(self, now: float, steering: float | None = None,
               accel: float | None = None) -> None:
        """Take held demands from a plain source at node-clock time now (None: not given)."""
        if steering is not None:
            self.steering = self._clamp_steering(steering)
        if accel is not None:
            self.accel = min(max(accel, -self.max_accel_m_s2), self.max_accel_m_s2)
            self.accel_time = now
            self.target = None                # the newest source is in charge
        self.demands += 1

    def demand_target(self, now: float, target: Target) -> None:
        """Take a speed target at node-clock time now (it counts as a fresh demand)."""
        for name in ('speed_m_s', 'accel_limit_m_s2', 'steering_rad', 'steering_rate_rad_s',
                     'yaw_rate_rad_s'):
            value = getattr(target, name)
            if value is not None and not math.isfinite(value):
                raise InputError(f'{name}: must be finite, got {value!r}')
        self.target = target
        self.accel_time = now
        self.demands += 1

    def _follow_target(self, dt_s: float) -> None:
        """Set the held steering and acceleration that move toward the target over dt_s."""
        tg = self.target
        assert tg is not None
        # "as fast as allowed": what the road gives (the reference's friction bound)
        limit = min(self.max_accel_m_s2, self.gen.max_lateral_accel)
        if tg.accel_limit_m_s2:
            limit = min(abs(tg.accel_limit_m_s2), limit)
        v = float(self.gen.state[0])
        goal = min(max(tg.speed_m_s, 0.0), self.gen.params.reference.max_speed)
        # exact: the reference speed integrates a held acceleration (Eq. 3.26)
        self.accel = min(max((goal - v) / dt_s, -limit), limit)
        if tg.yaw_rate_rad_s is not None:
            self.steering = self._steering_for_yaw_rate(v, tg.yaw_rate_rad_s)
        elif tg.steering_rad is not None:
            goal = self._clamp_steering(tg.steering_rad)
            if tg.steering_rate_rad_s:
                step = abs(tg.steering_rate_rad_s) * dt_s
                goal = min(max(goal, self.steering - step), self.steering + step)
            self.steering = goal

    def _steering_for_yaw_rate(self, v: float, yaw_rate: float) -> float:
        """Steering whose steady reference yaw rate at v is ``yaw_rate`` (friction-bounded)."""
        if v < YAW_RATE_MIN_SPEED_M_S:
            return 0.0
        gen = self.gen
        r_max = gen.max_lateral_accel / v
        r = min(max(yaw_rate, -r_max), r_max)
        # the reference's own steady gain: below its dynamic speed r scales with v
        vd = max(v, gen.MIN_DYNAMIC_SPEED_M_S)
        gain = gen.model.steady_state(vd, _GAIN_PROBE_RAD).yaw_rate_rad_s / _GAIN_PROBE_RAD
        gain *= v / vd
        return self._clamp_steering(r / gain)

    def demand_stamped(self, stamp: float, steering: float, accel: float) -> None:
        """Take a stamped demand (the ``driver`` executable): it holds from its stamp on."""
        if stamp <= self._stamped_until + STAMP_EPS_S:
            return   # a repeat (the loop re-announces its state while it waits)
        self._stamped.append((stamp, steering, accel))
        self._stamped_until = stamp
        self.demands += 1

    def _clamp_steering(self, value: float) -> float:
        limit = self.gen.params.vehicle.max_steering_angle
        return min(max(value, -limit), limit)

    def _apply_stamped_until(self, t: float) -> None:
        """Take over every stamped demand that holds at t."""
        while self._stamped and self._stamped[0][0] <= t + STAMP_EPS_S:
            stamp, steering, accel = self._stamped.popleft()
            self.demand(stamp, steering, accel)
            self.demands -= 1   # counted once, when it arrived

    def stale(self, t: float) -> bool:
        """Tell whether the acceleration demand has timed out at t."""
        return t - self.accel_time > self.timeout_s + STAMP_EPS_S

    # -- time ---------------------------------------------------------------
    def reset(self, speed_m_s: float | None = None) -> None:
        """Back to the initial state (or straight at ``speed_m_s``); the next time as it is."""
        self.gen.reset(speed_m_s)
        self._rebase = True

    def ready(self) -> bool:
        """Tell whether anything can be published yet (see the module docstring)."""
        # a steering demand alone would start the reference braking under the timeout: a
        # restarted node whose driver/steering matched before driver/acceleration did so
        speed_demanded = self.accel_time > -math.inf or self._stamped_until > -math.inf
        return not self.wait_for_first_demand or speed_demanded

    def can_start(self, stamped_source: bool = False) -> bool:
        """Tell whether the first sample can be taken (with a stamped source: its input is in)."""
        return self.ready() and not (stamped_source and self._stamped_until == -math.inf)

    def advance(self, target: float, stamped_source: bool = False) -> ReferenceSample | None:
        """
        Integrate up to target (s); return the sample to publish (None: nothing yet).

        ``stamped_source``: a stamped demand source is connected; then each
        interval waits for its input, and what is missing follows on the next
        call. A target not after the current state re-publishes it (the loop
        re-announces its state while it waits).
        """
        if not self.ready() or (self.t is None and not self.can_start(stamped_source)):
            return None
        if self.t is None or self._rebase or target < self.t - STAMP_EPS_S:
            # the first sample, a reset or a clock that went back: start here
            self._rebase = False
            self.t = target
            self._apply_stamped_until(target)
            return self._sample()
        if target <= self.t + STAMP_EPS_S:
            return self._sample()
        moved = False
        while self.t < target - STAMP_EPS_S:
            if stamped_source and self._stamped_until < self.t - STAMP_EPS_S:
                break   # the demand holding from t is not in yet
            self._apply_stamped_until(self.t)
            end = self.t + self.period_s
            if end >= target - STAMP_EPS_S:
                end = target                # the target exactly: no drift of the sum
            if self._stamped and self._stamped[0][0] < end - STAMP_EPS_S:
                end = self._stamped[0][0]   # a demand changes inside: split there
            if self.target is not None and not self.stale(self.t):
                self._follow_target(end - self.t)
            accel = -self.decel_m_s2 if self.stale(self.t) else self.accel  # v_r stays >= 0
            self.gen.step(end - self.t, self.steering, accel)
            self.t = end
            moved = True
        return self._sample() if moved else None

    def _sample(self) -> ReferenceSample:
        assert self.t is not None
        v, beta, r = (float(q) for q in self.gen.output())
        return ReferenceSample(self.t, v, beta, r)
