"""
A running simulation with held commands, timeout and wheel angles (no ROS).

The simulator node is a shell around this: message callbacks call
``set_steering`` / ``set_torques``, its timer calls ``advance_to`` once.
"""
from __future__ import annotations

import math

import numpy as np

from .commands import check_steering, check_torques
from .errors import InputError
from .integrator import Integrator
from .params import ModelParams
from .vehicle import dynamics, free_rolling_state, ND, NU, NX, OMEGA_FL, STEERING, TAU_FL


class Session:
    """
    Fixed-step simulation driven by commands that arrive at arbitrary times.

    Times are seconds on the session's own time line (0 at start/reset).
    """

    def __init__(self, params: ModelParams, dt_s: float = 1e-3, initial_speed_m_s: float = 0.0,
                 command_timeout_s: float = 0.5) -> None:
        if not (math.isfinite(command_timeout_s) and command_timeout_s > 0.0):
            raise InputError(f'command_timeout_s: must be > 0, got {command_timeout_s!r}')
        self.params = params
        self.dt_s = dt_s
        self.initial_speed_m_s = initial_speed_m_s
        self.command_timeout_s = command_timeout_s
        self.reset()

    def reset(self) -> None:
        """Back to the initial state, commands cleared."""
        self.integ = Integrator(self.params, free_rolling_state(self.params,
                                                                self.initial_speed_m_s),
                                self.dt_s)
        self.wheel_angle = np.zeros(4)
        self.steering = 0.0
        self.torques = np.zeros(4)
        self.last_torque_time = -math.inf
        self.timed_out = True
        self._u = np.zeros(NU)
        self._xdot = np.zeros(NX)
        self._diag = np.zeros((4, ND))

    @property
    def time_s(self) -> float:
        """Return the simulated time, s."""
        return self.integ.t

    @property
    def state(self) -> np.ndarray:
        """Return the current state vector (``vehicle`` indices); do not modify."""
        return self.integ.x

    def set_params(self, params: ModelParams) -> None:
        """Change parameters (e.g. surface) from the next step on."""
        self.params = params
        self.integ.set_params(params)

    def set_steering(self, value: float) -> float:
        """Accept a steering command (rad); returns the clamped value."""
        self.steering = check_steering(float(value), self.params.vehicle.max_steering_angle)
        return self.steering

    def set_torques(self, values, now_s: float) -> np.ndarray:
        """Accept [FL, FR, RL, RR] torques (N m) at session time now_s."""
        self.torques = check_torques(values, self.params.vehicle.max_wheel_torque)
        self.last_torque_time = now_s
        return self.torques

    def applied_input(self, now_s: float) -> np.ndarray:
        """Input the car sees now: zero torque once the command is stale."""
        self.timed_out = now_s - self.last_torque_time > self.command_timeout_s
        self._u[STEERING] = self.steering
        self._u[TAU_FL:TAU_FL + 4] = 0.0 if self.timed_out else self.torques
        return self._u

    def steps_due(self, target_time_s: float) -> int:
        """Whole steps needed to reach target_time_s (never negative)."""
        due = int(math.floor(target_time_s / self.dt_s + 1e-9)) - self.integ.steps
        return max(due, 0)

    def advance_to(self, target_time_s: float) -> int:
        """Advance in whole steps up to target_time_s with the held input."""
        n = self.steps_due(target_time_s)
        if n:
            self.integ.set_input(self.applied_input(self.integ.t))
            omega0 = self.integ.x[OMEGA_FL:OMEGA_FL + 4].copy()
            self.integ.advance(n)
            omega1 = self.integ.x[OMEGA_FL:OMEGA_FL + 4]
            # wheel angle by the trapezoid rule over the chunk (outputs only)
            self.wheel_angle = np.mod(self.wheel_angle + 0.5 * (omega0 + omega1) * n * self.dt_s
                                      + math.pi, 2 * math.pi) - math.pi
        return n

    def tyre_diagnostics(self) -> np.ndarray:
        """(4, ND) slip, slip angle, mu, Fx, Fy, Fz per wheel at the current state."""
        # the kernel directly, on the integrator's parameter vector: no per-call
        # validation or parameter packing at the publish rate
        dynamics(self.integ.x, self._u, self.integ.p, self._xdot, self._diag, True)
        return self._diag
