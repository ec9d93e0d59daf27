"""
The report's Figure 1 loop in one process, with the lockstep timing of the nodes (no ROS).

Driver -> reference model -> controller -> nonlinear car, per period k (t_k = k T):

1. the driver's demand for t_k (stamped, holding from its stamp on) goes to each car's
   :class:`~.reference_loop.ReferenceRunner`, which advances to t_k;
2. the car's state at t_k, the reference sample of t_k (as the ``reference`` message
   carries it: v cos(beta), v sin(beta), r) and the wheel speeds go to the car's
   :class:`~.control_loop.ControlScheduler`, which answers the state with the tracking law
   (or the safe command) and its feed-forward, the reference's own dv_r/dt;
3. the command for t_k acts from t_k: the session integrates to t_{k+1}.

That is what ``simulator`` + ``reference_model`` + ``controller`` do in lockstep on sim
time, so this loop, the ``closed_loop`` node (a shell on it) and the three nodes give the
same states bit for bit. ``fourwd_sim.core.loop.manoeuvres`` (the acceptance manoeuvres)
runs on it too.
"""
from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Any, Callable

import numpy as np

from .control_loop import ControlScheduler, Job
from .driver_script import DriverScript
from .observer_feed import Estimate, ObserverFeed
from .reference_loop import ReferenceRunner, ReferenceSample
from .sensors import car_sensors, every_nth, SensorReadings
from .stepping import SteppingSession
from ..control.observer import SideSlipObserver
from ..control.reference import ReferenceGenerator
from ..control.tracking import TrackingController
from ..model.vehicle import OMEGA_FL, speed_and_side_slip, VX, VY, YAW_RATE
from ...params.controller_gains import ControllerConfig
from ...params.model_params import ModelParams
from ...params.node_settings import NODE_SPECS
from ...params.sensor_settings import SensorSuite

#: (vx m/s, vy m/s, yaw rate rad/s, wheel speeds (4,) rad/s) the law reads for a car
Feedback = Callable[[SteppingSession, int, float], tuple[float, float, float, np.ndarray]]


def stamp_seconds(t_s: float) -> float:
    """Return t_s as a ROS stamp carries it: whole nanoseconds, as sec + nanosec 1e-9."""
    sec, nanosec = divmod(int(round(t_s * 1e9)), 1_000_000_000)
    return sec + nanosec * 1e-9


def as_transmitted(sample: ReferenceSample) -> tuple[float, float, float]:
    """[v_r, beta_r, r_r] as the controller reads them from the ``reference`` message."""
    vx = sample.v_r * math.cos(sample.beta_r)
    vy = sample.v_r * math.sin(sample.beta_r)
    v_r, beta_r = speed_and_side_slip(vx, vy)
    return v_r, beta_r, sample.r_r


def ground_truth(session: SteppingSession, car: int,
                 t_s: float) -> tuple[float, float, float, np.ndarray]:
    """Return the state itself: what the controller reads from odom and joint_states."""
    x = session.state(car)
    return (float(x[VX]), float(x[VY]), float(x[YAW_RATE]),
            np.array([float(w) for w in x[OMEGA_FL:OMEGA_FL + 4]]))


@dataclass(frozen=True)
class Answer:
    """The controller's answer to one state: the command and the error it answered."""

    t: float                       #: the state's stamp, s
    steering_rad: float
    torques_nm: tuple[float, ...]  #: FL, FR, RL, RR
    error: tuple[float, float, float]   #: v_r - v, beta_r - beta, r_r - r
    ident: Any = None              #: what the caller gave with the state


class LoopCar:
    """One car's reference model, scheduler and controller in the one-process loop."""

    def __init__(self, params: ModelParams, config: ControllerConfig, index: int,
                 initial_speed_m_s: float, period_s: float, driver_timeout_s: float,
                 driver_timeout_deceleration: float, max_acceleration: float,
                 control_rate_hz: float, reference_timeout_s: float,
                 sensors: bool = False) -> None:
        self.index = index
        self.runner = ReferenceRunner(ReferenceGenerator(params, initial_speed_m_s), period_s,
                                      driver_timeout_s, driver_timeout_deceleration,
                                      max_acceleration)
        self.law = TrackingController(params, config)
        self.sched = ControlScheduler(True, control_rate_hz, reference_timeout_s)
        #: with ``sensors``: the controller's feed (``feedback: sensors``), else ground truth
        self.feed = ObserverFeed(SideSlipObserver(params), True) if sensors else None
        self.estimates: list[Estimate] = []    #: what the law was given on sensors, in order
        self.steering = 0.0                    #: the last command sent, rad
        self.torques: tuple[float, ...] = (0.0,) * 4   #: and torques, N m

    def reference(self, t_s: float, stamped_source: bool) -> ReferenceSample | None:
        """Step 1: advance the reference to t_s; return its sample (None: nothing yet)."""
        return self.runner.advance(t_s, stamped_source)

    def close(self, session: SteppingSession, sample: ReferenceSample | None, t_s: float,
              feedback: Feedback = ground_truth, ident: Any = None) -> list[Answer]:
        """Step 2: answer the state at t_s, and apply each answer to the session."""
        vx, vy, r, omega = feedback(session, self.index, t_s)
        if sample is not None:
            self.sched.reference(sample.t, as_transmitted(sample), t_s)
        self.sched.wheels(t_s, omega)
        return [self._answer(session, job)
                for job in self.sched.odometry(t_s, (vx, vy, r), t_s, True, ident)]

    def close_on_sensors(self, session: SteppingSession, sample: ReferenceSample | None,
                         t_s: float, readings: SensorReadings) -> list[Answer]:
        """
        Step 2 on sensors: the readings of the state at t_s through the observer feed.

        As the ``controller`` node with ``feedback: sensors`` on sim time: every IMU sample
        taken is answered (:mod:`.observer_feed`), nothing else; a state without one steps
        on with the held command, as the lockstep simulator lets it. Both topics' samples
        of one state are handed over encoders first; the feed's answer does not depend on
        that order.
        """
        assert self.feed is not None, 'a LoopCar made with sensors=True'
        if sample is not None:
            self.sched.reference(sample.t, as_transmitted(sample), t_s)
        answers: list[Answer] = []
        estimates: list[Estimate] = []
        if readings.encoder is not None:
            estimates += self.feed.encoders(t_s, readings.encoder.speeds)
        for imu, taken in readings.imu:
            g, a = imu.angular_velocity, imu.linear_acceleration
            estimates += self.feed.imu(imu.t, g[2], a[0], a[1], taken)
        for e in estimates:
            self.estimates.append(e)
            self.sched.wheels(e.t, e.omega)
            answers += [self._answer(session, job)
                        for job in self.sched.odometry(e.t, e.state, t_s, True, e.ident,
                                                       e.accel)]
        return answers

    def _answer(self, session: SteppingSession, job: Job) -> Answer:
        if job.track:
            assert job.ref is not None and job.omega is not None    # a tracking job has both
            vx, vy, r = job.state
            out = self.law.update(job.ref, job.accel_ff, vx, vy, r, job.omega, job.dt,
                                  job.accel)
            steering, torques = float(out.steering_rad), tuple(float(q) for q in out.torques_nm)
            e = out.error
            err = (float(e[0]), float(e[1]), float(e[2]))
        else:
            self.law.reset()
            steering, torques, err = self.steering, (0.0,) * 4, (0.0, 0.0, 0.0)
        self.steering, self.torques = steering, torques
        if self.feed is not None:
            self.feed.commanded(steering, torques)
        session.set_steering(self.index, steering)
        session.set_torques(self.index, list(torques), session.time_s)
        return Answer(job.t, steering, torques, err, job.ident)


class Figure1Loop:
    """Every car's loop on one session, one period at a time (``closed_loop`` steps it)."""

    def __init__(self, session: SteppingSession, cars: list[LoopCar], period_s: float,
                 script: DriverScript | None = None) -> None:
        self.session, self.cars, self.period_s, self.script = session, cars, period_s, script
        self.k = 0

    @property
    def t(self) -> float:
        """Return the time of the current period, k T (s)."""
        return self.k * self.period_s

    def references(self) -> tuple[float, list[ReferenceSample | None]]:
        """Step 1 at t_k: the script's demand to every car; return (t_k as stamped, samples)."""
        t_s = stamp_seconds(self.t)          # the stamp's time, as the separate nodes see it
        samples = []
        for car in self.cars:
            if self.script is not None:
                steering, accel = self.script.at(t_s)
                car.runner.demand_stamped(t_s, steering, accel)
            samples.append(car.reference(t_s, self.script is not None))
        return t_s, samples

    def advance(self) -> None:
        """Step 3: every car on to t_{k+1} with the commands of t_k."""
        self.session.advance_to((self.k + 1) * self.period_s)
        self.k += 1


def run_script(params: ModelParams, script: DriverScript, end_s: float,
               config: ControllerConfig | None = None, period_s: float = 0.01,
               physics_dt_s: float = 1e-3, initial_speed_m_s: float = 0.0,
               sensors: SensorSuite | None = None) -> np.ndarray:
    """
    Drive one car by a driver script to ``end_s`` (s), with the nodes' default settings.

    Return the state at every period, (n, NX): what ``closed_loop`` with that script
    publishes as odometry, and the three nodes in lockstep with ``driver``. With
    ``sensors`` the controller reads them (``feedback: sensors``), sampled at their rates.
    """
    d = {s.key: s.default for s in NODE_SPECS['closed_loop']}   # the node's defaults
    session = SteppingSession(params, physics_dt_s, initial_speed_m_s, d['command_timeout_s'])
    car = LoopCar(params, config or ControllerConfig(), 0, initial_speed_m_s, period_s,
                  d['driver_timeout_s'], d['driver_timeout_deceleration'],
                  d['max_acceleration'], 1.0 / period_s, d['reference_timeout_s'],
                  sensors=sensors is not None)
    pipeline = None if sensors is None else car_sensors(
        params, sensors, 0, every_nth(sensors.imu.rate_hz, 1.0 / period_s, 'sensors.imu.rate_hz'),
        every_nth(sensors.encoder_rate_hz, 1.0 / period_s, 'sensors.encoder.rate_hz'),
        period_s)
    loop = Figure1Loop(session, [car], period_s, script)
    states = []
    while True:
        t_s, (sample,) = loop.references()
        states.append(session.state(0).copy())
        if pipeline is None:
            car.close(session, sample, t_s)
        else:
            car.close_on_sensors(session, sample, t_s, pipeline.sample(session, 0, t_s, t_s))
        if loop.t >= end_s - 1e-9:
            return np.array(states)
        loop.advance()
