"""
What the controller on sensors answers: IMU and encoder samples through the observer (no ROS).

The ``controller`` node (``feedback: sensors``) and the one-process loop
(:class:`~.figure1.LoopCar`, its sensor mode) hand every sample to an :class:`ObserverFeed`
and answer every :class:`Estimate` it returns. The rules:

* the observer starts at the first encoder sample's wheel speed (the median wheel);
* each IMU sample stamped t is taken with the newest encoder speeds stamped at or before
  t. On sim time it waits until an encoder sample stamped t or later is in, so the speeds
  of t are final whatever order DDS delivers the two topics in (the estimate does not
  depend on it); on the wall clock it is taken at once;
* each IMU sample taken is one state to answer: its stamp, the observer's (v_x, v_y) and
  the gyro's yaw rate, the wheel speeds it was taken with and the accelerometer's
  (a_x, a_y), which the law takes as the car's acceleration (not differences of the
  estimate). A repeated or older IMU stamp is not taken again;
* the observer's model input is the last command sent (:meth:`commanded`): what the
  controller knows;
* before the first IMU sample is taken nothing can be estimated: :attr:`started` is False
  and the caller answers each encoder sample with the safe command, so that the IMU's dead
  time does not hold a lockstep simulator.
"""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from .reference_loop import STAMP_EPS_S
from ..control.observer import SideSlipObserver

#: Encoder samples kept to find the one an IMU sample goes with.
ENCODER_HISTORY = 64
#: Largest observer step (s): a gap in the IMU samples (a stall, a reset) is not integrated.
MAX_OBSERVER_DT_S = 0.1


@dataclass(frozen=True)
class Estimate:
    """One state to answer: stamp (s), (v_x m/s, v_y m/s, yaw rate rad/s), wheel speeds."""

    t: float
    state: tuple[float, float, float]
    omega: np.ndarray          # (4,) rad/s, [FL, FR, RL, RR], the encoder sample used
    ident: Any = None          # what the caller gave with the IMU sample (its stamp)
    accel: tuple[float, float] = (0.0, 0.0)   # the sample's (a_x, a_y), m/s^2


class ObserverFeed:
    """Turns IMU and encoder samples into states for the law; see the module docstring."""

    def __init__(self, observer: SideSlipObserver, sim_time: bool) -> None:
        self.observer = observer
        self.sim_time = sim_time
        self.reset()

    def reset(self) -> None:
        """Forget every sample and restart the observer (after a loop reset)."""
        self.observer.reset()
        self._encoders: deque[tuple[float, np.ndarray]] = deque(maxlen=ENCODER_HISTORY)
        self._imu: deque[tuple[float, float, float, float, Any]] = deque()
        self._taken_t: float | None = None       # stamp of the newest IMU sample taken
        self._steering = 0.0
        self._torques = np.zeros(4)

    @property
    def started(self) -> bool:
        """Tell whether an IMU sample was taken (the state can be estimated)."""
        return self._taken_t is not None

    def commanded(self, steering_rad: float, torques_nm: Sequence[float] | np.ndarray) -> None:
        """Take the command just sent (the observer's model input from now on)."""
        self._steering = float(steering_rad)
        self._torques = np.asarray(torques_nm, dtype=float)

    def encoders(self, t: float, speeds: Sequence[float] | np.ndarray) -> list[Estimate]:
        """Take an encoder sample at t (rad/s, [FL, FR, RL, RR]); return the states now due."""
        if self._encoders and t <= self._encoders[-1][0] + STAMP_EPS_S:
            return []                        # a repeated (re-announced) sample
        omega = np.array(speeds, dtype=float)
        if not self._encoders and not self.started:
            self.observer.reset(self.observer.wheel_speed(omega))   # start at their speed
        self._encoders.append((t, omega))
        return self._take()

    def imu(self, t: float, yaw_rate: float, a_x: float, a_y: float,
            ident: Any = None) -> list[Estimate]:
        """
        Take an IMU sample at t (rad/s, m/s^2 in imu_link); return the states now due.

        ``ident`` comes back in the sample's :class:`Estimate` (e.g. the exact stamp).
        """
        newest = self._imu[-1][0] if self._imu else self._taken_t
        if newest is not None and t <= newest + STAMP_EPS_S:
            return []                        # repeated, or older than one taken
        self._imu.append((t, float(yaw_rate), float(a_x), float(a_y), ident))
        return self._take()

    def _take(self) -> list[Estimate]:
        out: list[Estimate] = []
        while self._imu and self._encoders:
            t = self._imu[0][0]
            if self.sim_time and not (self._encoders
                                      and self._encoders[-1][0] >= t - STAMP_EPS_S):
                break                        # the speeds of t may still be on their way
            _, r, a_x, a_y, ident = self._imu.popleft()
            omega = self._speeds_at(t)
            dt = 0.0 if self._taken_t is None else min(max(t - self._taken_t, 0.0),
                                                       MAX_OBSERVER_DT_S)
            self._taken_t = t
            vx, vy = self.observer.update(dt, r, a_x, a_y, omega, self._steering,
                                          self._torques)
            out.append(Estimate(t, (vx, vy, r), omega, ident, (a_x, a_y)))
        return out

    def _speeds_at(self, t: float) -> np.ndarray:
        for stamp, omega in reversed(self._encoders):
            if stamp <= t + STAMP_EPS_S:
                return omega
        # taken before the first encoder sample this node received (it joined late): the
        # nearest one, so that the sample is answered (a lockstep simulator waits for it)
        return self._encoders[0][1]
