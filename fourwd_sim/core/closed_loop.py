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

from .controller import ControllerConfig, TrackingController
from .integrator import Integrator
from .params import ModelParams
from .reference import ReferenceGenerator
from .surfaces import surface
from .vehicle import (diagnostics, free_rolling_state, NU, OMEGA_FL, speed_and_side_slip,
                      STEERING, TAU_FL, VX, VY, X, Y, YAW_RATE)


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


def run(params: ModelParams, man: Manoeuvre, mode: str = 'closed',
        config: ControllerConfig | None = None, delay_periods: int = 1,
        physics_dt_s: float = 1e-3) -> LoopResult:
    """
    Simulate a manoeuvre in closed or open loop.

    ``mode`` is 'closed' (the controller) or 'open' (driver steering passed
    through, equal torques m a_x r / 4, as an uncontrolled car would get).
    """
    config = config or ControllerConfig()
    period = config.control_period_s
    n_sub = int(round(period / physics_dt_s))
    ctrl = TrackingController(params, config)
    refgen = ReferenceGenerator(params, man.initial_speed)
    plant_params = params
    integ = Integrator(plant_params, free_rolling_state(params, man.initial_speed), physics_dt_s)
    n = int(math.floor(man.duration_s / period + 1e-9)) + 1
    out = {k: np.zeros(n) for k in ('t', 'v', 'beta', 'r', 'x', 'y', 'steer', 'pk')}
    ref = np.zeros((n, 3))
    tq = np.zeros((n, 4))
    slip = np.zeros((n, 4))
    pending = [np.zeros(NU) for _ in range(delay_periods)]
    radius = 0.5 * (params.front_static_radius + params.rear_static_radius)
    switched = False
    for k in range(n):
        t = k * period
        if man.surface_switch and not switched and t >= man.surface_switch[0]:
            plant_params = replace(plant_params, tyre=surface(man.surface_switch[1]))
            integ.set_params(plant_params)
            switched = True
        x = integ.x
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
            cmd = ctrl.update(r_state, acc_d, float(x[VX]), float(x[VY]), float(x[YAW_RATE]),
                              x[OMEGA_FL:OMEGA_FL + 4])
            u[STEERING] = cmd.steering_rad
            u[TAU_FL:TAU_FL + 4] = cmd.torques_nm
        out['t'][k] = t
        out['v'][k], out['beta'][k] = speed_and_side_slip(x[VX], x[VY])
        out['r'][k], out['x'][k], out['y'][k] = x[YAW_RATE], x[X], x[Y]
        out['pk'][k] = plant_params.tyre.peak_slip
        ref[k] = r_state
        pending.append(u)
        applied = pending.pop(0) if delay_periods else u
        out['steer'][k] = applied[STEERING]
        tq[k] = applied[TAU_FL:TAU_FL + 4]
        slip[k] = diagnostics(x, applied, plant_params)[:, 0]
        integ.set_input(applied)
        integ.advance(n_sub)
    return LoopResult(out['t'], out['v'], out['beta'], out['r'], out['x'], out['y'], ref,
                      out['steer'], tq, slip, out['pk'])
