"""
Actuator leads: commands ahead of what lagging actuators should deliver.

A dead time d plus a first-order lag T delay an actuator by about d + T at the
frequencies the car steers and drives at; a lead of that much, u + (d + T) du/dt, cancels
it to first order. With the ideal actuators of the report (d = T = 0) the command is what
the law asks for.
"""
from __future__ import annotations

import numpy as np

from ...params.controller_gains import ControllerConfig
from ...params.model_params import ModelParams


class ActuatorLeads:
    """The servo's and the motors' lead, with the previous period's values."""

    def __init__(self, params: ModelParams, config: ControllerConfig) -> None:
        self.params, self.config = params, config
        self.reset()

    def reset(self) -> None:
        """Forget the previous period."""
        self._prev_delta = 0.0
        self._prev_torques = np.zeros(4)

    def servo(self, delta_rad: float, dt_s: float) -> float:
        """Return the command that makes a lagging servo reach ``delta_rad`` on time (rad)."""
        servo = self.params.steering_servo
        lead = self.config.servo_lead * (servo.dead_time + servo.time_constant)
        prev, self._prev_delta = self._prev_delta, delta_rad
        if lead <= 0.0 or dt_s <= 0.0:
            return delta_rad
        lim = self.params.vehicle.max_steering_angle
        return min(max(delta_rad + lead * (delta_rad - prev) / dt_s, -lim), lim)

    def motors(self, torques_nm: np.ndarray, dt_s: float) -> np.ndarray:
        """Return torque commands (4,) that make lagging motors deliver ``torques_nm`` on time."""
        m = self.params.motor
        lead = self.config.motor_lead * (m.dead_time + m.time_constant)
        if lead <= 0.0 or dt_s <= 0.0:
            self._prev_torques[:] = torques_nm
            return torques_nm
        out = torques_nm + lead * (torques_nm - self._prev_torques) / dt_s
        self._prev_torques[:] = torques_nm
        lim = self.params.vehicle.max_wheel_torque
        return np.clip(out, -lim, lim)
