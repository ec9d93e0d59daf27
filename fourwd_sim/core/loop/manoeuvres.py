"""
The acceptance manoeuvres on the report's Figure 1 loop, without ROS.

Driver -> reference -> controller -> nonlinear car, on :mod:`.figure1`: the loop the
nodes run in lockstep, bit for bit.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace
import math
from typing import Callable

import numpy as np

from .figure1 import LoopCar, stamp_seconds
from .sensors import car_sensors
from .stepping import SteppingSession
from ..model.vehicle import (D_SLIP, diagnostics, speed_and_side_slip, STEERING, TAU_FL, VX,
                             VY, X, Y, YAW, YAW_RATE)
from ..solver.actuators import is_ideal
from ...errors import InputError
from ...params.controller_gains import ControllerConfig
from ...params.model_params import ModelParams
from ...params.sensor_settings import SensorSuite
from ...params.surfaces import surface


def lane_change(params: ModelParams, fraction: float, speed_m_s: float = 4.0) -> Manoeuvre:
    """
    Return a sine-steer lane change at ``speed_m_s``, the driver's acceleration demand 0.

    Steering A sin(2 pi (t - 0.5) / 1 s) for 0.5 <= t < 1.5 s, 0 until 2.1 s, then
    -A sin(2 pi (t - 2.1) / 1 s) until 3.1 s, run to 4.5 s. A = f mu_peak g (L + K v^2) /
    v^2 with K the reference's understeer gradient: the reference's steady a_y is
    f mu_peak g (f = ``fraction`` of the road's grip). Not ISO 3888-2: one test of the
    loop at the limit.
    """
    v = speed_m_s
    amp = (fraction * params.tyre.peak_mu * params.vehicle.gravity
           * (params.vehicle.wheelbase + params.reference.understeer_gradient * v * v) / (v * v))

    def steering(t: float) -> float:
        if 0.5 <= t < 1.5:
            return amp * math.sin(2.0 * math.pi * (t - 0.5))
        if 2.1 <= t < 3.1:
            return -amp * math.sin(2.0 * math.pi * (t - 2.1))
        return 0.0

    return Manoeuvre(4.5, v, steering, constant_input(0.0))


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
    yaw: np.ndarray = field(default_factory=lambda: np.zeros(0))   # (n,) heading, rad


def run(params: ModelParams, man: Manoeuvre, mode: str = 'closed',
        config: ControllerConfig | None = None, physics_dt_s: float = 1e-3,
        sensors: SensorSuite | None = None) -> LoopResult:
    """
    Simulate a manoeuvre in closed or open loop, on the loop the nodes run.

    ``mode`` 'closed': the driver's inputs, stamped every control period, drive the
    reference model, and the controller answers each state with the reference of the same
    stamp and its dv_r/dt as feed-forward, the command acting from that stamp on
    (:mod:`.figure1`: the three nodes in lockstep, bit for bit). ``mode`` 'open': no
    reference model and no controller: the driver's steering goes straight to the car and
    each wheel gets m a_x r / 4, as an uncontrolled car would, from the same stamp on.
    The car is a :class:`~fourwd_sim.core.loop.stepping.SteppingSession` (its actuators and
    load transfer, if the parameters have them, act as in the simulator node). With
    ``sensors`` the controller reads an IMU and encoders (sampled every control period,
    with their noise and dead time) through the controller node's
    :class:`~.observer_feed.ObserverFeed`, not the state: each IMU sample is answered
    when it is delivered, as the ``controller`` node with ``feedback: sensors`` does.
    """
    if mode not in ('closed', 'open'):
        raise InputError(f"mode: 'closed' or 'open', got {mode!r}")
    config = config or ControllerConfig()
    period = config.control_period_s
    car = SteppingSession(params, physics_dt_s, man.initial_speed, command_timeout_s=1e9)
    loop = LoopCar(params, config, 0, man.initial_speed, period, math.inf, 2.0, 20.0,
                   1.0 / period, 0.3, sensors=sensors is not None)
    ideal = is_ideal(params)
    # the simulator node's pipeline, sampled every period (its rates are the loop's)
    sensed = car_sensors(params, sensors, 0, 1, 1, period) if sensors is not None else None
    n = int(math.floor(man.duration_s / period + 1e-9)) + 1
    out = {k: np.zeros(n) for k in ('t', 'v', 'beta', 'r', 'x', 'y', 'yaw', 'steer', 'pk')}
    ref = np.zeros((n, 3))
    tq = np.zeros((n, 4))
    slip = np.zeros((n, 4))
    seen = np.zeros((n, 3))
    radius = 0.5 * (params.front_static_radius + params.rear_static_radius)
    plant_params = params
    switched = False
    for k in range(n):
        t = stamp_seconds(k * period)      # the stamp's time, as the nodes see it
        if man.surface_switch and not switched and t >= man.surface_switch[0]:
            plant_params = replace(plant_params, tyre=surface(man.surface_switch[1]))
            car.set_params(plant_params)
            switched = True
        x = car.state(0)
        steer_d, acc_d = man.steering(t), man.accel(t)
        loop.runner.demand_stamped(t, steer_d, acc_d)
        sample = loop.reference(t, True)
        assert sample is not None
        out['t'][k] = t
        out['v'][k], out['beta'][k] = speed_and_side_slip(x[VX], x[VY])
        out['r'][k], out['x'][k], out['y'][k], out['yaw'][k] = x[YAW_RATE], x[X], x[Y], x[YAW]
        seen[k] = out['v'][k], out['beta'][k], out['r'][k]
        if mode == 'open':
            car.set_steering(0, min(max(steer_d, -params.vehicle.max_steering_angle),
                                    params.vehicle.max_steering_angle))
            car.set_torques(0, np.clip(params.vehicle.mass * acc_d * radius / 4.0,
                                       -params.vehicle.max_wheel_torque,
                                       params.vehicle.max_wheel_torque) * np.ones(4), t)
        elif sensed is None:
            loop.close(car, sample, t)
        else:
            loop.close_on_sensors(car, sample, t, sensed.sample(car, 0, t))
            if loop.estimates:
                vx, vy, r = loop.estimates[-1].state
                seen[k] = (*speed_and_side_slip(vx, vy), r)
        out['pk'][k] = plant_params.tyre.peak_slip
        ref[k] = sample.v_r, sample.beta_r, sample.r_r
        u = car.applied_input(0, car.time_s)
        out['steer'][k] = u[STEERING]
        tq[k] = u[TAU_FL:TAU_FL + 4]
        acting = u if ideal else car.achieved_input(0)
        slip[k] = diagnostics(x, acting, plant_params)[:, D_SLIP]
        car.advance_to((k + 1) * period)
    return LoopResult(out['t'], out['v'], out['beta'], out['r'], out['x'], out['y'], ref,
                      out['steer'], tq, slip, out['pk'], seen, out['yaw'])
