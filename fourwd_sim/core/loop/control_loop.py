"""
Which odometry the controller answers, and with which reference (no ROS).

The controller node hands every reference, wheel-speed and odometry message
to a :class:`ControlScheduler` and runs the law for each :class:`Job` it
returns. The rules:

* every odometry stamp is answered once (a re-announced state is not
  answered again), at most at ``rate_hz`` on average (a token bucket: clock
  jitter cannot trip it);
* **wall clock**: at once, with the newest reference if it is fresher than
  ``reference_timeout_s`` (its age since it arrived), else with the safe command
  (no torque);
* **sim time**: with the reference and wheel speeds of the *same* stamp, as
  soon as both are in, whatever the wall clock does (a lockstep loop is then
  deterministic). A newer odometry arriving first (the simulator does not
  wait, ``real_time_factor`` > 0) answers the older one with what is there.
  Before the first reference nothing is answered (the loop does not start
  without its reference model); when the reference model went away the
  newest reference is used while it is within ``reference_timeout_s`` of the
  state's stamp, then the safe command. The reference answered with is the one
  of the state's time (the newest stamped at or before it): a state answered late
  (the controller on sensors answers an IMU sample a dead time after it was taken)
  is matched with the reference of its own instant, whatever arrived since;
* the acceleration feed-forward is the reference's own: the change of v_r
  between consecutive reference samples over their stamps, so every driver
  input source and the driver timeout act through the reference alone.
"""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass
import math
from typing import Any, Sequence

import numpy as np

from .reference_loop import STAMP_EPS_S
from .timekeeping import RateCap
from ...checks import positive

#: Largest time step handed to the law (s): a gap longer than this (a
#: stall, a reset) must not wind up the integrators.
MAX_LAW_DT_S = 0.1
#: References kept to answer a late state with the reference of its own time.
REFERENCE_HISTORY = 16


@dataclass(frozen=True)
class Job:
    """One answer: run the law (``track``) or send the safe command, for odometry stamp t."""

    t: float
    track: bool
    state: tuple[float, float, float]       # vx m/s, vy m/s, yaw rate rad/s
    omega: np.ndarray | None                 # wheel speeds rad/s (track only)
    ref: np.ndarray | None                   # [v_r, beta_r, r_r] (track only)
    accel_ff: float                          # m/s^2, the reference's dv_r/dt
    dt: float                                # s since the last answered stamp
    ident: Any = None                        # what the caller gave with the state (its stamp)
    accel: tuple[float, float] | None = None  # measured (a_x, a_y), m/s^2: an accelerometer


class ControlScheduler:
    """Matches odometry with reference and wheel speeds; see the module docstring."""

    def __init__(self, sim_time: bool, rate_hz: float, reference_timeout_s: float) -> None:
        self.sim_time = sim_time
        self.rate = RateCap(rate_hz)
        self.period_s = 1.0 / rate_hz
        self.reference_timeout_s = reference_timeout_s
        self.answered_until = -math.inf      # newest odometry stamp answered or skipped
        self.capped = 0                      # odometry skipped by the rate cap
        self.reset()

    def configure(self, rate_hz: float, reference_timeout_s: float) -> None:
        """Set the control rate (Hz) and the reference timeout (s), from the next state on."""
        positive('control_rate_hz', rate_hz)
        positive('reference_timeout_s', reference_timeout_s)
        if rate_hz != self.rate.rate_hz:
            self.rate = RateCap(rate_hz)
            self.period_s = 1.0 / rate_hz
        self.reference_timeout_s = float(reference_timeout_s)

    def reset(self) -> None:
        """Forget references and pending work (after a loop reset); stamps keep rising."""
        # (stamp, ref, receipt, dv_r/dt since the one before), oldest first
        self._refs: deque[tuple[float, np.ndarray, float, float]] = deque(
            maxlen=REFERENCE_HISTORY)
        self._omega: tuple[float, np.ndarray] | None = None        # stamp, wheel speeds
        # stamp, state, ident, accel of the state waiting to be answered
        self._pending: tuple[float, tuple[float, float, float], Any, Any] | None = None
        self._last_answered: float | None = None
        self.had_reference = False
        self.rate.reset()

    # -- inputs -------------------------------------------------------------
    def reference(self, stamp: float, ref: Sequence[float] | np.ndarray, now: float) -> None:
        """Take a reference sample [v_r, beta_r, r_r] stamped ``stamp``, received at now."""
        accel_ff = 0.0
        if self._refs:
            last = self._refs[-1]
            if stamp < last[0] - STAMP_EPS_S:
                self._refs.clear()           # its clock went back: no difference across
            elif stamp <= last[0] + STAMP_EPS_S:
                return                       # the same sample again
            else:
                accel_ff = (float(ref[0]) - float(last[1][0])) / (stamp - last[0])
        self._refs.append((stamp, np.array(ref, dtype=float), now, accel_ff))
        self.had_reference = True

    def wheels(self, stamp: float, omega: np.ndarray) -> None:
        """Take wheel speeds (rad/s, [FL, FR, RL, RR]) stamped ``stamp``."""
        self._omega = (stamp, np.array(omega, dtype=float))

    def odometry(self, stamp: float, state: tuple[float, float, float], now: float,
                 reference_present: bool = True, ident: Any = None,
                 accel: tuple[float, float] | None = None) -> list[Job]:
        """
        Take a state (vx, vy, yaw rate) stamped ``stamp``; return what to answer now.

        ``ident`` comes back in the state's :class:`Job` (e.g. the exact stamp message),
        and ``accel``, the body acceleration an accelerometer measured with it (m/s^2).
        """
        if stamp <= self.answered_until + STAMP_EPS_S or (
                self._pending is not None and stamp <= self._pending[0] + STAMP_EPS_S):
            return []                        # already seen: a re-announced state
        jobs: list[Job] = []
        if self._pending is not None:
            # a newer state before the old one could be matched: answer the old
            # one with what is there (the simulator did not wait)
            job = self._job(self._pending, now, force=True, reference_present=True)
            if job is not None:
                jobs.append(job)
        self._pending = (stamp, state, ident, accel)
        jobs += self.poll(now, reference_present)
        return jobs

    def poll(self, now: float, reference_present: bool = True) -> list[Job]:
        """Answer the pending state if it can be answered now (call after any input)."""
        if self._pending is None:
            return []
        job = self._job(self._pending, now, force=not self.sim_time,
                        reference_present=reference_present)
        return [] if job is None else [job]

    @property
    def waiting(self) -> bool:
        """Tell whether a state waits for its reference or wheel speeds."""
        return self._pending is not None

    # -- decisions ----------------------------------------------------------
    def _job(self, pending: tuple[float, tuple[float, float, float], Any, Any], now: float,
             force: bool, reference_present: bool) -> Job | None:
        stamp, state, ident, accel = pending
        if self.sim_time and not force:
            matched = (bool(self._refs) and self._refs[-1][0] >= stamp - STAMP_EPS_S
                       and self._omega is not None and self._omega[0] >= stamp - STAMP_EPS_S)
            gone = self.had_reference and not reference_present
            if not (matched or gone):
                return None                  # wait for them (no wall-clock limit)
        self._pending = None
        self.answered_until = stamp
        if not self.rate.allow(stamp):
            self.capped += 1
            return None
        dt = (min(stamp - self._last_answered, MAX_LAW_DT_S) if self._last_answered is not None
              else self.period_s)
        self._last_answered = stamp
        # fresh enough: on sim time by the stamps, on the wall clock by its age
        ref, omega = self._reference_for(stamp), self._omega
        if ref is None or omega is None or (
                stamp - ref[0] if self.sim_time else now - ref[2]) > self.reference_timeout_s:
            return Job(stamp, False, state, None, None, 0.0, dt, ident, accel)
        return Job(stamp, True, state, omega[1], ref[1], ref[3], dt, ident, accel)

    def _reference_for(self, stamp: float) -> tuple[float, np.ndarray, float, float] | None:
        """Return the reference to answer a state at ``stamp`` with (wall clock: the newest)."""
        if not self._refs:
            return None
        if not self.sim_time:
            return self._refs[-1]
        for ref in reversed(self._refs):
            if ref[0] <= stamp + STAMP_EPS_S:
                return ref
        return self._refs[0]                 # every one is newer: the closest
