"""Tracking control law (no ROS): commands steering and four wheel torques."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .errors import InputError
from .params import ModelParams


@dataclass(frozen=True)
class ControllerGains:
    """Speed loop gains (the lateral law arrives with the tracking controller)."""

    speed_kp: float = 8.0      # N per m/s
    speed_ki: float = 10.0     # N per m
    integrator_limit_n: float = 10.0

    def __post_init__(self) -> None:
        for name in ("speed_kp", "speed_ki", "integrator_limit_n"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise InputError(f"{name}: must be finite and >= 0, got {v!r}")


class SpeedController:
    """Feed-forward steering and equal torques: m a_x + PI on the speed error."""

    def __init__(self, params: ModelParams, gains: ControllerGains | None = None) -> None:
        self.params = params
        self.gains = gains or ControllerGains()
        self.integral = 0.0

    def reset(self) -> None:
        """Clear the integrator."""
        self.integral = 0.0

    def command(self, dt_s: float, v_ref: float, v: float, accel_demand: float,
                steering_demand: float) -> tuple[float, np.ndarray]:
        """(steering rad, [FL, FR, RL, RR] torques N m) for this control period."""
        p, g = self.params, self.gains
        err = v_ref - v
        force = p.vehicle.mass * accel_demand + g.speed_kp * err + self.integral
        radius = 0.5 * (p.front_static_radius + p.rear_static_radius)
        tau = force * radius / 4.0
        limit = p.vehicle.max_wheel_torque
        saturated = abs(tau) >= limit and math.copysign(1.0, tau) == math.copysign(1.0, err)
        if not saturated:   # anti-windup: no integration into the limit
            self.integral = min(max(self.integral + g.speed_ki * err * dt_s,
                                    -g.integrator_limit_n), g.integrator_limit_n)
        tau = min(max(tau, -limit), limit)
        steer = min(max(steering_demand, -p.vehicle.max_steering_angle),
                    p.vehicle.max_steering_angle)
        return steer, np.full(4, tau)
