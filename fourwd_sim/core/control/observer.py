"""
What a controller on the real car knows: v_x, v_y and the yaw rate estimated from sensors.

The car measures its yaw rate (gyro), its body accelerations a_x, a_y (accelerometer) and
its wheel speeds (encoders); it does not measure its side slip. :class:`SideSlipObserver`
estimates it with the chapter-3 single-track model as the predictor:

* v_x: the kinematic equation dv_x/dt = a_x + r v_y, pulled towards the speed the wheels
  say (the median wheel: one spinning or locked wheel does not move it) at
  ``speed_gain`` (1/s);
* v_y: dv_y/dt = a_y - r v_x with a_y blended from the accelerometer and from the model:
  the chapter-2 car itself (:func:`~fourwd_sim.core.model.vehicle.dynamics`) at the estimated
  state, the measured yaw rate and wheel speeds and the commanded steering and torques. The
  model's error dynamics are d(a_y)/d(v_y), fast and stable, so v_y follows the model where
  it explains what the accelerometer measures; where it does not (ice under a dry-asphalt
  model: little force where it expects much) the accelerometer takes over (pure
  kinematics, which drifts slowly instead). The model part is integrated implicitly:
  stable at any sample rate.
"""
from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Sequence

import numpy as np

from ..model.kernel_layout import param_array
from ..model.vehicle import (dynamics, ND, NU, NX, OMEGA_FL, SIDE_SLIP_MIN_SPEED_M_S, STEERING,
                             TAU_FL, VX, VY, YAW_RATE)
from ...errors import InputError
from ...params.model_params import ModelParams


@dataclass(frozen=True)
class ObserverConfig:
    """Settings of :class:`SideSlipObserver`."""

    speed_gain: float = 8.0             # 1/s, pull of the wheel speed on v_x
    mismatch_start: float = 0.2         # |a_y - a_y,model| / max(|a_y|, |a_y,model|) ...
    mismatch_end: float = 0.5           # ... where the model starts / stops to count
    residual_floor: float = 0.5         # m/s^2, added to that divisor (noise, standstill)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.speed_gain) and self.speed_gain > 0.0):
            raise InputError(f'speed_gain: must be > 0, got {self.speed_gain!r}')
        if not 0.0 <= self.mismatch_start < self.mismatch_end:
            raise InputError(f'mismatch_start, mismatch_end: need 0 <= start < end, got '
                             f'{self.mismatch_start!r}, {self.mismatch_end!r}')


class SideSlipObserver:
    """Estimates (v_x, v_y) in base_link from IMU, encoder and steering samples."""

    def __init__(self, params: ModelParams, config: ObserverConfig | None = None,
                 vx0_m_s: float = 0.0) -> None:
        self.config = config or ObserverConfig()
        self.set_params(params)
        self.reset(vx0_m_s)
        # the model kernel loaded now, not at the first sample fast enough to use it: there
        # numba's import and cache load stopped the controller node 0.4 s on the wall clock
        # while the simulator held its last, full-throttle command (the car spun)
        self._model_ay(0.0)

    def set_params(self, params: ModelParams) -> None:
        """Take the car (its model predicts the lateral acceleration)."""
        self.params = params
        self._p = param_array(params)
        self._radius = np.array([params.front_static_radius] * 2
                                + [params.rear_static_radius] * 2)
        self._x = np.zeros(NX)
        self._u = np.zeros(NU)
        self._xdot = np.zeros(NX)
        self._diag = np.zeros((4, ND))

    def reset(self, vx0_m_s: float = 0.0) -> None:
        """Start again from straight driving at ``vx0_m_s``."""
        self.vx = float(vx0_m_s)
        self.vy = 0.0
        self.model_weight = 1.0

    def wheel_speed(self, omega: Sequence[float] | np.ndarray) -> float:
        """Return the car's speed the wheels say, m/s: the median of the four."""
        return float(np.median(np.asarray(omega, dtype=float) * self._radius))

    def _model_ay(self, vy: float) -> float:
        """Lateral specific force the model gives at the estimate with v_y = vy, m/s^2."""
        self._x[VY] = vy
        dynamics(self._x, self._u, self._p, self._xdot, self._diag, False)
        return float(self._xdot[VY] + self._x[YAW_RATE] * self._x[VX])

    def update(self, dt_s: float, yaw_rate: float, a_x: float, a_y: float,
               omega: Sequence[float] | np.ndarray, steering_rad: float,
               torques_nm: Sequence[float] | np.ndarray | None = None) -> tuple[float, float]:
        """Advance by ``dt_s`` with the newest samples and commands; return (v_x, v_y), m/s."""
        if not (math.isfinite(dt_s) and dt_s >= 0.0):
            raise InputError(f'dt_s: must be finite and >= 0, got {dt_s!r}')
        c = self.config
        r = float(yaw_rate)
        # v_x: kinematics plus the wheels' speed, implicit in the pull
        v_wheels = self.wheel_speed(omega)
        self.vx = (self.vx + dt_s * (a_x + r * self.vy + c.speed_gain * v_wheels)) / (
            1.0 + dt_s * c.speed_gain)
        vx = self.vx
        if vx < SIDE_SLIP_MIN_SPEED_M_S:
            # slow or reversing: no side slip to speak of
            self.vy = 0.0
            return self.vx, self.vy
        x, u = self._x, self._u
        x[VX], x[YAW_RATE] = vx, r
        x[OMEGA_FL:OMEGA_FL + 4] = omega
        u[STEERING] = steering_rad
        u[TAU_FL:TAU_FL + 4] = 0.0 if torques_nm is None else torques_nm
        # a_y,model(v_y) ~ model - k (v_y - v_y,hat): k from a difference (> 0: stable)
        model = self._model_ay(self.vy)
        eps = 1e-4 * max(1.0, abs(vx))
        k = max((model - self._model_ay(self.vy + eps)) / eps, 0.0)
        # trust in the model: 1 while it explains what the accelerometer measures
        mismatch = abs(a_y - model) / (max(abs(a_y), abs(model)) + c.residual_floor)
        w = min(max((c.mismatch_end - mismatch) / (c.mismatch_end - c.mismatch_start), 0.0),
                1.0)
        self.model_weight = w
        # dv_y/dt = (1 - w) a_y + w (model - k (v_y - v_y,hat)) - r v_x, implicit in v_y
        self.vy += dt_s * ((1.0 - w) * a_y + w * model - r * vx) / (1.0 + dt_s * w * k)
        return self.vx, self.vy
