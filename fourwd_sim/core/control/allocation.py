"""
Total force and yaw moment to the four wheels, with traction control.

Left/right difference for M_z, front/rear split by static load; each wheel capped by the
torque limit and by the friction its lateral force leaves (friction circle, a_y = v r).
Traction control lowers a wheel's cap while its longitudinal slip is beyond
``slip_margin`` of the friction peak and lets it recover afterwards.
"""
from __future__ import annotations

from dataclasses import dataclass
import math

import numpy as np

from .reference import longitudinal_share_left
from ...params.controller_gains import ControllerConfig
from ...params.model_params import ModelParams


@dataclass(frozen=True)
class Allocation:
    """One period's wheel torques and which limits they hit."""

    torques_nm: np.ndarray      #: (4,) FL, FR, RL, RR
    force_saturated: bool       #: a wheel was capped
    moment_saturated: bool      #: a wheel was capped on the side the yaw moment pushes


def _sign(x: float) -> float:
    """Return numpy's sign of a float: -1, 0 or 1."""
    return (x > 0.0) - (x < 0.0)


class TractionAllocator:
    """Allocation to the wheels; holds each wheel's traction-control scale."""

    def __init__(self, params: ModelParams, config: ControllerConfig) -> None:
        self.set_params(params)
        self.config = config
        self.reset()

    def set_params(self, params: ModelParams) -> None:
        """Take the car's loads, radii and wheel positions."""
        self.params = params
        self.radius = np.array(params.static_radii)
        self.fz = np.array(params.wheel_loads)
        self.front_share = params.front_wheel_load / (params.front_wheel_load
                                                      + params.rear_wheel_load)
        self.wheel_xy = params.vehicle.wheel_positions()

    def reset(self) -> None:
        """Full traction on every wheel."""
        self.traction_scale = np.ones(4)
        self.slip_over_peak = np.zeros(4, dtype=bool)   # |slip| beyond the peak, last period

    def allocate(self, force: float, m_z: float, v: float, yaw_rate: float, vx: float,
                 vy: float, omega: np.ndarray, delta: float, dt: float) -> Allocation:
        """
        Split force (N) and yaw moment (N m) to wheel torques.

        v, vx, vy in m/s, yaw_rate in rad/s, omega (4,) wheel speeds in rad/s, delta the
        steering angle (rad), dt the control period (s).
        """
        # per wheel in plain floats: numpy on 4-vectors costs more in call overhead than the
        # arithmetic (the same IEEE operations in the same order, so the same numbers)
        c, p = self.config, self.params
        half_w = p.vehicle.half_track
        fs = self.front_share
        mu = p.tyre.peak_mu
        # friction left after the lateral force each wheel needs (a_y = v r)
        cap_scale = c.friction_margin * mu
        root = longitudinal_share_left(abs(v * yaw_rate) / (mu * p.vehicle.gravity))
        # traction control: longitudinal slip of each wheel vs the peak
        s_peak = p.tyre.peak_slip
        slip_limit = c.slip_margin * s_peak
        slip_floor = p.vehicle.low_speed_regularisation
        cd, sd = math.cos(delta), math.sin(delta)
        lower, gain = c.min_traction_scale, c.traction_gain * dt
        recovery = c.traction_recovery * dt
        torque_cap = p.vehicle.max_wheel_torque
        torques = np.empty(4)
        force_sat = moment_sat = False
        for k in range(4):
            side = -1.0 if k % 2 == 0 else 1.0               # FL, FR, RL, RR: left -, right +
            share = fs if k < 2 else 1 - fs
            f = (0.5 * force + side * m_z / (2.0 * half_w)) * share   # per side: F/2 -+ M/w
            f_cap = cap_scale * float(self.fz[k]) * root
            px, py = float(self.wheel_xy[k, 0]), float(self.wheel_xy[k, 1])
            vbx = vx - yaw_rate * py
            vby = vy + yaw_rate * px
            vxw = vbx * cd + vby * sd if k < 2 else vbx
            radius = float(self.radius[k])
            v_roll = float(omega[k]) * radius
            denom = max(max(abs(vxw), abs(v_roll)), slip_floor)
            slip = (v_roll - vxw) / denom                     # > 0 driving, < 0 braking
            excess = abs(slip) - slip_limit
            over = excess > 0.0 and _sign(slip) == _sign(f)
            self.slip_over_peak[k] = abs(slip) > s_peak
            ts = float(self.traction_scale[k])
            ts = max(ts - gain * excess / s_peak, lower) if over else min(ts + recovery, 1.0)
            self.traction_scale[k] = ts
            cap = min(torque_cap / radius, f_cap) * ts
            clipped = abs(f) > cap + 1e-12
            force_sat = force_sat or clipped
            moment_sat = moment_sat or (clipped and _sign(f) == _sign(side * m_z))
            torques[k] = min(max(f, -cap), cap) * radius
        return Allocation(torques, force_sat, moment_sat)
