"""
The report's Figure 1 loop on the core, without ROS.

Driver -> reference -> controller -> nonlinear car, with the ROS loop's
one-period command delay.
"""
from __future__ import annotations

from dataclasses import dataclass, replace
import math
from typing import Callable

import numpy as np

from .sensors import DelayLine, Encoders, Imu, noise_generator
from .stepping import SteppingSession
from ..control.observer import SideSlipObserver
from ..control.reference import ReferenceGenerator
from ..control.tracking import TrackingController
from ..model.vehicle import (D_SLIP, diagnostics, free_rolling_state, NU, OMEGA_FL,
                             speed_and_side_slip, STEERING, TAU_FL, VX, VY, X, Y, YAW_RATE)
from ..solver.actuators import is_ideal
from ...params.controller_gains import ControllerConfig
from ...params.model_params import ModelParams
from ...params.sensor_settings import SensorSuite
from ...params.surfaces import surface


def step_input(t0_s: float, value: float) -> Callable[[float], float]:
    """Driver input: 0 before t0_s, ``value`` from then on."""
    return lambda t: value if t >= t0_s else 0.0


def constant_input(value: float) -> Callable[[float], float]:
    """Driver input held at ``value``."""
    return lambda t: value


@dataclass(frozen=True)
class Manoeuvre:
    """Driver inputs as functions of time, and an optional surface jump of the road."""

    duration_s: float
    initial_speed: float
    steering: Callable[[float], float]
    accel: Callable[[float], float]
    surface_switch: tuple[float, str] | None = None   # (t, surface) for the plant only


@dataclass
class LoopResult:
    """Per control period samples."""

    t: np.ndarray
    v: np.ndarray
    beta: np.ndarray
    yaw_rate: np.ndarray
    x: np.ndarray
    y: np.ndarray
    ref: np.ndarray          # (n, 3) v_r, beta_r, r_r
    steering: np.ndarray
    torques: np.ndarray      # (n, 4)
    slip: np.ndarray         # (n, 4) resultant slip
    peak_slip: np.ndarray    # (n,) the road's peak slip at that time
    seen: np.ndarray         # (n, 3) v, beta, r as the controller saw them (sensors: estimated)


def run(params: ModelParams, man: Manoeuvre, mode: str = 'closed',
        config: ControllerConfig | None = None, delay_periods: int = 1,
        physics_dt_s: float = 1e-3, sensors: SensorSuite | None = None) -> LoopResult:
    """
    Simulate a manoeuvre in closed or open loop.

    ``mode`` is 'closed' (the controller) or 'open' (driver steering passed
    through, equal torques m a_x r / 4, as an uncontrolled car would get).
    The car is a :class:`~fourwd_sim.core.loop.stepping.SteppingSession`: its actuators and load
    transfer, if the parameters have them, act as in the simulator node. With
    ``sensors`` the controller reads an IMU and encoders (sampled every control period,
    with their noise and dead time) through a :class:`SideSlipObserver`, not the state.
    """
    config = config or ControllerConfig()
    period = config.control_period_s
    n_sub = int(round(period / physics_dt_s))
    ctrl = TrackingController(params, config)
    refgen = ReferenceGenerator(params, man.initial_speed)
    plant_params = params
    car = SteppingSession(params, physics_dt_s, man.initial_speed, command_timeout_s=1e9)
    ideal = is_ideal(params)
    feedback = _SensorFeedback(params, sensors, man.initial_speed) if sensors else None
    n = int(math.floor(man.duration_s / period + 1e-9)) + 1
    out = {k: np.zeros(n) for k in ('t', 'v', 'beta', 'r', 'x', 'y', 'steer', 'pk')}
    ref = np.zeros((n, 3))
    tq = np.zeros((n, 4))
    slip = np.zeros((n, 4))
    seen = np.zeros((n, 3))
    pending = [np.zeros(NU) for _ in range(delay_periods)]
    radius = 0.5 * (params.front_static_radius + params.rear_static_radius)
    switched = False
    applied = np.zeros(NU)
    for k in range(n):
        t = k * period
        if man.surface_switch and not switched and t >= man.surface_switch[0]:
            plant_params = replace(plant_params, tyre=surface(man.surface_switch[1]))
            car.set_params(plant_params)
            switched = True
        x = car.state(0)
        steer_d, acc_d = man.steering(t), man.accel(t)
        r_state = refgen.step(period, steer_d, acc_d) if k else refgen.state.copy()
        u = np.zeros(NU)
        if mode == 'open':
            u[STEERING] = min(max(steer_d, -params.vehicle.max_steering_angle),
                              params.vehicle.max_steering_angle)
            u[TAU_FL:TAU_FL + 4] = np.clip(params.vehicle.mass * acc_d * radius / 4.0,
                                           -params.vehicle.max_wheel_torque,
                                           params.vehicle.max_wheel_torque)
        else:
            if feedback is None:
                vx, vy, r, omega = (float(x[VX]), float(x[VY]), float(x[YAW_RATE]),
                                    x[OMEGA_FL:OMEGA_FL + 4])
            else:
                vx, vy, r, omega = feedback.measure(car, t, period, applied)
            seen[k, :2] = speed_and_side_slip(vx, vy)
            seen[k, 2] = r
            cmd = ctrl.update(r_state, acc_d, vx, vy, r, omega)
            u[STEERING] = cmd.steering_rad
            u[TAU_FL:TAU_FL + 4] = cmd.torques_nm
        out['t'][k] = t
        out['v'][k], out['beta'][k] = speed_and_side_slip(x[VX], x[VY])
        out['r'][k], out['x'][k], out['y'][k] = x[YAW_RATE], x[X], x[Y]
        if mode == 'open' or feedback is None:
            seen[k] = out['v'][k], out['beta'][k], out['r'][k]
        out['pk'][k] = plant_params.tyre.peak_slip
        ref[k] = r_state
        pending.append(u)
        applied = pending.pop(0) if delay_periods else u
        out['steer'][k] = applied[STEERING]
        tq[k] = applied[TAU_FL:TAU_FL + 4]
        car.set_steering(0, float(applied[STEERING]))
        car.set_torques(0, applied[TAU_FL:TAU_FL + 4], car.time_s)
        acting = applied if ideal else car.achieved_input(0)
        slip[k] = diagnostics(x, acting, plant_params)[:, D_SLIP]
        car.advance_to(car.time_s + n_sub * physics_dt_s)
    return LoopResult(out['t'], out['v'], out['beta'], out['r'], out['x'], out['y'], ref,
                      out['steer'], tq, slip, out['pk'], seen)


class _SensorFeedback:
    """The IMU, the encoders and the observer between the car and the controller."""

    def __init__(self, params: ModelParams, sensors: SensorSuite, v0: float) -> None:
        self.imu = Imu(sensors.imu, params.vehicle.gravity, noise_generator(sensors.seed, 0))
        self.encoders = Encoders(sensors.ticks_per_rev)
        self.imu_line = DelayLine(sensors.imu.dead_time_s)
        self.observer = SideSlipObserver(params, vx0_m_s=v0)
        self.gyro = 0.0
        self.acc = (0.0, 0.0)
        self.omega = free_rolling_state(params, v0)[OMEGA_FL:OMEGA_FL + 4]

    def measure(self, car: SteppingSession, t: float, period: float,
                command: np.ndarray) -> tuple[float, float, float, np.ndarray]:
        """
        Sample the sensors at t; return the estimate (vx, vy, r, wheel speeds).

        ``command``: the steering and torques the controller sent last (what it knows).
        """
        self.imu_line.push(t, self.imu.measure(t, car.state(0), car.derivative(0)))
        for sample in self.imu_line.due(t):
            self.gyro = sample.angular_velocity[2]
            self.acc = sample.linear_acceleration[:2]
        if t > 0.0:
            self.omega = np.array(self.encoders.measure(t, car.wheel_travel[0]).speeds)
        else:
            self.encoders.measure(t, car.wheel_travel[0])
        vx, vy = self.observer.update(period if t > 0.0 else 0.0, self.gyro, self.acc[0],
                                      self.acc[1], self.omega, float(command[STEERING]),
                                      command[TAU_FL:TAU_FL + 4])
        return vx, vy, self.gyro, self.omega
