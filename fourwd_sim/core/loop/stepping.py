"""
Running simulation of one or several cars on one time line, with held commands (no ROS).

The simulator node is a shell around this: message callbacks call
``set_steering`` / ``set_torques`` for a car, its time keeping calls
``advance_to`` once per tick. All cars share one clock and are stepped by one
:class:`~fourwd_sim.core.solver.integrator.BatchIntegrator`.
"""
from __future__ import annotations

import math
import re
from typing import Sequence

import numpy as np

from ..model.commands import check_steering, check_torques
from ..model.vehicle import (D_FZ, dynamics, free_rolling_state, motor_limit, ND, NU, NX,
                             OMEGA_FL, STEERING, TAU_FL, X, Y, YAW)
from ..solver.actuators import A_STEER, A_STEER_RATE, Actuators, is_ideal, run_actuated
from ..solver.integrator import BatchIntegrator, S_FAILURES
from ...errors import InputError
from ...params.model_params import ModelParams

#: (x m, y m, yaw rad) of a car at rest and after reset.
Pose = tuple[float, float, float]


def default_poses(n_cars: int, spacing_m: float = 1.0) -> list[Pose]:
    """Return cars side by side along +y, ``spacing_m`` apart, all facing +x."""
    return [(0.0, k * spacing_m, 0.0) for k in range(n_cars)]


def check_pose(pose: Sequence[float]) -> Pose:
    """Return (x, y, yaw) as floats; raise :class:`InputError` unless three finite numbers."""
    vals = tuple(float(v) for v in pose)
    if len(vals) != 3 or not all(math.isfinite(v) for v in vals):
        raise InputError(f'pose: expected finite (x, y, yaw), got {tuple(pose)!r}')
    return vals


def poses_from_flat(values: Sequence[float], n_cars: int) -> list[Pose]:
    """Return poses from a flat [x, y, yaw, x, y, yaw, ...] list (empty: the default)."""
    vals = [float(v) for v in values]
    if not vals:
        return default_poses(n_cars)
    if len(vals) != 3 * n_cars:
        raise InputError(f'initial_poses: expected 3 values (x, y, yaw) per car, '
                         f'{3 * n_cars} for {n_cars} car(s), got {len(vals)}')
    if not all(math.isfinite(v) for v in vals):
        raise InputError(f'initial_poses: values must be finite, got {vals!r}')
    return [(vals[3 * k], vals[3 * k + 1], vals[3 * k + 2]) for k in range(n_cars)]


#: A car name: a ROS name token (it prefixes topics, services and frames).
_CAR_NAME = re.compile(r'[A-Za-z][A-Za-z0-9_]*')


def check_car_names(cars: Sequence[str]) -> list[str]:
    """Validate car names (unique ROS name tokens); returns them."""
    for car in cars:
        if not _CAR_NAME.fullmatch(car):
            raise InputError(f'cars: {car!r} is not a valid car name (a letter, then letters, '
                             'digits or _)')
    dup = sorted({c for c in cars if list(cars).count(c) > 1})
    if dup:
        raise InputError(f'cars: {dup[0]!r} is given twice')
    return list(cars)


class SteppingSession:
    """
    Fixed-step simulation of N cars driven by commands that arrive at arbitrary times.

    Times are seconds since the session started; a reset puts one car (or
    every car) back to its initial state without moving time back, so
    everything stamped with session time stays strictly increasing.
    """

    def __init__(self, params: ModelParams, dt_s: float = 1e-3, initial_speed_m_s: float = 0.0,
                 command_timeout_s: float = 0.5, poses: Sequence[Pose] | None = None) -> None:
        self.command_timeout_s = command_timeout_s   # checked by the property setter
        self.params = params
        self.initial_speed_m_s = initial_speed_m_s
        self.poses = list(poses) if poses is not None else default_poses(1)
        n = len(self.poses)
        if n < 1:
            raise InputError('poses: at least one car')
        self.n_cars = n
        self.batch = BatchIntegrator(params, np.stack([self.initial_state(k) for k in range(n)]),
                                     dt_s, parallel=False)
        self.dt_s = self.batch.dt_s
        self.steps = 0
        #: wheel angles (rad since the start, not wrapped: continuous joints), what
        #: joint_states reports and an encoder counts; a reset does not move the wheels
        self.wheel_travel = np.zeros((n, 4))
        self.steering = np.zeros(n)
        self.torques = np.zeros((n, 4))
        self.last_torque_time = np.full(n, -math.inf)
        self._u = self.batch.u                 # (n, NU), the input the car sees
        self._cmd = np.zeros((n, NU))          # (n, NU), the commands (held, timed out)
        self._xdot = np.zeros(NX)
        self._diag = np.zeros((4, ND))
        self.actuators = Actuators(params, self.dt_s, n)
        self._ideal = is_ideal(params)
        self._u[:, STEERING] = self.actuators.act[:, A_STEER]     # a servo starts at its bias

    def warm_up(self) -> None:
        """
        Run the stepping kernels once, on a throw-away session of one car.

        numba loads a cached kernel at its first call (0.4 s here): a caller that paces
        by the clock warms up before it anchors time, so its first tick is not late.
        This session's state is not touched.
        """
        spare = SteppingSession(self.params, self.dt_s, self.initial_speed_m_s,
                                self.command_timeout_s, self.poses[:1])
        spare.set_torques(0, np.zeros(4), 0.0)
        spare.advance_to(spare.dt_s)

    # -- configuration ------------------------------------------------------
    @property
    def command_timeout_s(self) -> float:
        """Zero torque for a car whose last torque command is older than this, s."""
        return self._command_timeout_s

    @command_timeout_s.setter
    def command_timeout_s(self, value: float) -> None:
        if not (math.isfinite(value) and value > 0.0):
            raise InputError(f'command_timeout_s: must be > 0, got {value!r}')
        self._command_timeout_s = float(value)

    def set_params(self, params: ModelParams) -> None:
        """Change parameters (e.g. surface) of every car from the next step on."""
        self.params = params
        self.batch.set_params(params)
        self.actuators.reconfigure(params, self.dt_s)
        self._ideal = is_ideal(params)

    def initial_state(self, car: int, pose: Pose | None = None,
                      speed_m_s: float | None = None) -> np.ndarray:
        """
        Return the state of car ``car`` at start and after reset (free rolling at its pose).

        ``pose`` (x, y, yaw; m, m, rad) and ``speed_m_s`` replace the car's initial pose and
        ``initial_speed_m_s`` (e.g. a pose an operator placed the car at).
        """
        speed = self.initial_speed_m_s if speed_m_s is None else speed_m_s
        x = free_rolling_state(self.params, speed)
        x[X], x[Y], x[YAW] = self.poses[car] if pose is None else check_pose(pose)
        return x

    def reset(self, car: int | None = None, pose: Pose | None = None,
              speed_m_s: float | None = None) -> None:
        """
        Put one car (None: every car) back to its initial state; commands cleared.

        With ``pose`` / ``speed_m_s`` the car restarts there instead (see
        :meth:`initial_state`).
        """
        for k in range(self.n_cars) if car is None else (self._car(car),):
            self.batch.set_state(k, self.initial_state(k, pose, speed_m_s))
            self.steering[k] = 0.0
            self.torques[k] = 0.0
            self.last_torque_time[k] = -math.inf
            self.actuators.reset(k)
            self._cmd[k] = 0.0
            self._u[k] = 0.0
            self._u[k, STEERING] = self.actuators.act[k, A_STEER]

    # -- state --------------------------------------------------------------
    @property
    def time_s(self) -> float:
        """Return the simulated time, s."""
        return self.steps * self.dt_s

    def state(self, car: int = 0) -> np.ndarray:
        """Return the state vector of a car (``vehicle`` indices); do not modify."""
        return self.batch.x[self._car(car)]

    @property
    def failures(self) -> int:
        """Count the steps (summed over cars) whose Newton iteration did not converge."""
        return int(self.batch.stats[:, S_FAILURES].sum())

    def _car(self, car: int) -> int:
        if not 0 <= car < self.n_cars:
            raise InputError(f'car: index {car!r} not in [0, {self.n_cars})')
        return car

    # -- commands -----------------------------------------------------------
    def set_steering(self, car: int, value: float) -> float:
        """Accept a steering command (rad) for a car; returns the clamped value."""
        self.steering[self._car(car)] = check_steering(
            float(value), self.params.vehicle.max_steering_angle)
        return float(self.steering[car])

    def set_torques(self, car: int, values: Sequence[float] | np.ndarray,
                    now_s: float) -> np.ndarray:
        """Accept [FL, FR, RL, RR] torques (N m) for a car at session time now_s."""
        self.torques[self._car(car)] = check_torques(values, self.params.vehicle.max_wheel_torque)
        self.last_torque_time[car] = now_s
        return self.torques[car]

    def hold_commands(self, car: int, steering: float, torques: Sequence[float] | np.ndarray,
                      steering_angle: float | None = None) -> None:
        """
        Give a car commands as if they had held long: its actuators settled on them.

        ``steering`` (rad) and ``torques`` (N m) as :meth:`set_steering` and
        :meth:`set_torques` take them, at the session's time; the servo stands at
        ``steering_angle`` (rad; None: the command plus the servo's bias), the motors at
        the torques. A replay started mid-run from a measured state starts so.
        """
        self.set_steering(car, steering)
        self.set_torques(car, torques, self.time_s)
        u = self.applied_input(car, self.time_s).copy()
        angle = float(u[STEERING]) + self.params.steering_servo.bias \
            if steering_angle is None else float(steering_angle)
        if not self._ideal:
            self.actuators.hold(car, u, angle)
            u[STEERING] = angle
        self._u[car] = u

    def timed_out(self, car: int, now_s: float) -> bool:
        """Tell whether a car's torque command is stale at now_s (zero torque then)."""
        return bool(now_s - self.last_torque_time[car] > self._command_timeout_s)

    def applied_input(self, car: int, now_s: float) -> np.ndarray:
        """Command [steering, torques] car ``car`` is given at now_s; a view, do not keep."""
        u = self._cmd[car]
        u[STEERING] = self.steering[car]
        u[TAU_FL:TAU_FL + 4] = 0.0 if self.timed_out(car, now_s) else self.torques[car]
        return u

    def achieved_input(self, car: int) -> np.ndarray:
        """Input [steering, torques] the car sees now (after the actuators); do not modify."""
        return self._u[car]

    def achieved_steering_rate(self, car: int) -> float:
        """Return the servo's angular rate now, rad/s (0 with an ideal servo)."""
        return 0.0 if self._ideal else float(self.actuators.act[car, A_STEER_RATE])

    def achieved_torques(self, car: int) -> np.ndarray:
        """Return the wheel torques the motors deliver now (their envelope applied), N m."""
        m = self.params.motor
        torques = self._u[car, TAU_FL:TAU_FL + 4]
        if m.stall_torque == math.inf and m.max_power == math.inf:
            return torques          # the report's motor: what it is told (a view)
        x = self.batch.x[car]
        return np.array([motor_limit(float(t), float(w), m.stall_torque, m.no_load_speed,
                                     m.max_power)
                         for t, w in zip(torques, x[OMEGA_FL:OMEGA_FL + 4])])

    # -- time ---------------------------------------------------------------
    def steps_due(self, target_time_s: float) -> int:
        """Whole steps needed to reach target_time_s (never negative)."""
        return max(int(math.floor(target_time_s / self.dt_s + 1e-9)) - self.steps, 0)

    def _steps_with_torque(self, car: int) -> int:
        """Count the steps from now whose start is not timed out for this car (int max: all)."""
        if self.timed_out(car, self.time_s):
            return np.iinfo(np.int64).max
        deadline = self.last_torque_time[car] + self._command_timeout_s
        j = max(int(math.ceil((deadline - self.time_s) / self.dt_s)), 1)
        # the same test as applied_input, at each step's start time
        while j > 1 and (self.steps + j - 1) * self.dt_s - self.last_torque_time[car] \
                > self._command_timeout_s:
            j -= 1
        while (self.steps + j) * self.dt_s - self.last_torque_time[car] \
                <= self._command_timeout_s:
            j += 1
        return j

    def advance_to(self, target_time_s: float) -> int:
        """
        Advance every car in whole steps up to target_time_s with its held input.

        A catch-up after a stall applies a held torque only until its command
        times out, then zero, however long the tick: the chunk is split at
        every car's timeout.
        """
        n = self.steps_due(target_time_s)
        left = n
        while left:
            chunk = min([left] + [self._steps_with_torque(k) for k in range(self.n_cars)])
            for k in range(self.n_cars):
                self.applied_input(k, self.time_s)
            omega0 = self.batch.x[:, OMEGA_FL:OMEGA_FL + 4].copy()
            self._advance(chunk)
            self.steps += chunk
            left -= chunk
            omega1 = self.batch.x[:, OMEGA_FL:OMEGA_FL + 4]
            # wheel angle by the trapezoid rule over the chunk (outputs only)
            turned = 0.5 * (omega0 + omega1) * chunk * self.dt_s
            self.wheel_travel += turned
        for k in range(self.n_cars):
            self.applied_input(k, self.time_s)   # what the outputs report from now on
            if self._ideal:
                self._u[k] = self._cmd[k]
        return n

    def _advance(self, n_steps: int) -> None:
        """Step every car n_steps with its held command (through its actuators)."""
        if self._ideal:
            self._u[:] = self._cmd
            self.batch.advance(n_steps)
            return
        b, w, a = self.batch, self.batch._work, self.actuators
        for k in range(self.n_cars):
            run_actuated(b.x[k], self._cmd[k], b.p[k], a.settings, a.act[k], a.buf[k],
                         self.dt_s, n_steps, w.ws[k], w.jac[k], w.m[k], w.piv[k], w.stats[k],
                         self._u[k])

    def derivative(self, car: int = 0) -> np.ndarray:
        """dx/dt (NX) of a car at its current state and applied input (an IMU reads it)."""
        self.tyre_diagnostics(car)      # the same kernel call fills the derivative
        return self._xdot

    def lifted(self, car: int = 0) -> tuple[bool, ...]:
        """Tell which wheels (FL, FR, RL, RR) of a car carry no load now (off the ground)."""
        if self.params.vehicle.cog_height <= 0.0:
            return (False,) * 4             # static loads: every wheel on the ground
        fz = self.tyre_diagnostics(car)[:, D_FZ]
        return tuple(bool(f <= 0.0) for f in fz)

    def tyre_diagnostics(self, car: int = 0) -> np.ndarray:
        """(4, ND) slip, slip angle, mu, Fx, Fy, Fz per wheel of a car at its current state."""
        # the kernel directly, on the integrator's parameter rows: no per-call
        # validation or parameter packing at the publish rate
        dynamics(self.batch.x[car], self._u[car], self.batch.p[car], self._xdot, self._diag,
                 True)
        return self._diag
