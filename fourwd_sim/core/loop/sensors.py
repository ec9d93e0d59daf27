"""
What the real car measures: an IMU and wheel encoders (no ROS), off unless configured.

The IMU (REP 145 conventions) measures in ``imu_link`` (at the CoG, axes of base_link):
angular velocity (rad/s) = the yaw rate plus a bias random walk and white noise; linear
acceleration (m/s^2) = the CoG's acceleration in the body frame, a_x = dvx/dt - r vy,
a_y = dvy/dt + r vx, plus +g on z (an accelerometer at rest reads +9.81 up), plus white
noise; orientation = the yaw on flat ground. Encoders quantise each wheel angle to
``ticks_per_rev`` and give speeds from tick differences. A sample taken at t is delivered
``dead_time`` later, stamped t. The same seed gives the same noise, bit for bit.
"""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass
import math

import numpy as np

from ..model.vehicle import OMEGA_FL, VX, VY, X, Y, YAW, YAW_RATE
from ...errors import InputError
from ...params.model_params import ModelParams
from ...params.sensor_settings import ImuConfig, SensorSuite


@dataclass(frozen=True)
class ImuSample:
    """One IMU reading taken at ``t`` (s)."""

    t: float
    yaw: float                # rad
    angular_velocity: tuple[float, float, float]      # rad/s, imu_link
    linear_acceleration: tuple[float, float, float]   # m/s^2, imu_link, +g on z


def noise_generator(seed: int, car: int) -> np.random.Generator:
    """Return car ``car``'s noise stream of ``sensors.seed``: the same seed, the same noise."""
    return np.random.default_rng([seed, car])


class Imu:
    """Samples the IMU from the state and its derivative; noise from its own generator."""

    def __init__(self, config: ImuConfig, gravity_m_s2: float, rng: np.random.Generator) -> None:
        self.config = config
        self.gravity = gravity_m_s2
        self._rng = rng
        self.bias = 0.0
        self._last_t: float | None = None

    def measure(self, t: float, x: np.ndarray, xdot: np.ndarray) -> ImuSample:
        """Return the reading at t of the state x with derivative xdot."""
        c = self.config
        if self._last_t is not None and c.gyro_bias_walk > 0.0 and t > self._last_t:
            self.bias += c.gyro_bias_walk * math.sqrt(t - self._last_t) * self._rng.normal()
        self._last_t = t
        r = float(x[YAW_RATE])
        ax = float(xdot[VX]) - r * float(x[VY])
        ay = float(xdot[VY]) + r * float(x[VX])
        gyro = (0.0, 0.0, r + self.bias)
        acc = (ax, ay, self.gravity)
        if c.gyro_noise > 0.0:
            gyro = tuple(g + c.gyro_noise * float(n) for g, n in
                         zip(gyro, self._rng.normal(size=3)))   # type: ignore[assignment]
        if c.accel_noise > 0.0:
            acc = tuple(a + c.accel_noise * float(n) for a, n in
                        zip(acc, self._rng.normal(size=3)))     # type: ignore[assignment]
        return ImuSample(t, float(x[YAW]), gyro, acc)


@dataclass(frozen=True)
class EncoderSample:
    """Quantised wheel angles (rad, accumulated, [FL, FR, RL, RR]) and speeds (rad/s) at t."""

    t: float
    angles: tuple[float, ...]
    speeds: tuple[float, ...]


class Encoders:
    """Wheel encoders: angles to whole ticks, speeds from the tick difference per sample."""

    def __init__(self, ticks_per_rev: int) -> None:
        if not (isinstance(ticks_per_rev, int) and ticks_per_rev >= 1):
            raise InputError(f'sensors.encoder.ticks_per_rev: must be >= 1, got '
                             f'{ticks_per_rev!r}')
        self.rad_per_tick = 2.0 * math.pi / ticks_per_rev
        self._last: tuple[float, np.ndarray] | None = None

    def prime(self, t: float, wheel_travel: np.ndarray) -> None:
        """Count from wheel angles at t, before the first reading (its speed needs them)."""
        self._last = (t, np.floor(np.asarray(wheel_travel, dtype=float) / self.rad_per_tick))

    def measure(self, t: float, wheel_travel: np.ndarray) -> EncoderSample:
        """Return the reading at t of the wheels' turned angles (rad, not wrapped)."""
        ticks = np.floor(np.asarray(wheel_travel, dtype=float) / self.rad_per_tick)
        if self._last is not None and t > self._last[0]:
            speeds = (ticks - self._last[1]) * self.rad_per_tick / (t - self._last[0])
        else:
            speeds = np.zeros(4)
        self._last = (t, ticks)
        angles = ticks * self.rad_per_tick          # accumulated, as joint_states' angles
        return EncoderSample(t, tuple(float(a) for a in angles),
                             tuple(float(s) for s in speeds))


class DelayLine:
    """Holds samples for ``dead_time_s``: what is due at a time comes out in order."""

    def __init__(self, dead_time_s: float) -> None:
        self.dead_time_s = dead_time_s
        self._queue: deque = deque()

    def push(self, t: float, sample: object) -> None:
        """Take a sample taken at t."""
        self._queue.append((t, sample))

    def due(self, now: float) -> list:
        """Return the samples taken at or before now - dead_time (1 us tolerance)."""
        out = []
        while self._queue and self._queue[0][0] + self.dead_time_s <= now + 1e-6:
            out.append(self._queue.popleft()[1])
        return out


def every_nth(rate_hz: float, publish_rate_hz: float, what: str) -> int:
    """Return n such that a sensor at rate_hz samples every n-th state publish."""
    n = publish_rate_hz / rate_hz
    if rate_hz > publish_rate_hz or abs(n - round(n)) > 1e-9:
        raise InputError(f'{what}: {rate_hz:g} Hz must divide publish_rate_hz '
                         f'{publish_rate_hz:g} (a sensor samples the published states)')
    return int(round(n))


class DeadReckoning:
    """
    What an on-board estimator gets from encoders and the IMU: pose and twist in its own frame.

    Speed = the mean wheel speed from the encoders times the static radius (spin and slip
    corrupt it, as on the car); yaw rate = the IMU's gyro; the pose integrates both with no
    side slip (the estimator cannot see it). Kept apart from the ground-truth odometry.
    """

    def __init__(self, radius_m: float, pose: tuple[float, float, float]) -> None:
        if not (math.isfinite(radius_m) and radius_m > 0.0):
            raise InputError(f'radius_m: must be > 0, got {radius_m!r}')
        self.radius_m = radius_m
        self.x, self.y, self.yaw = (float(c) for c in pose)
        self.speed = 0.0
        self.yaw_rate = 0.0
        self._t: float | None = None

    def update(self, t: float, wheel_speeds: tuple[float, ...],
               yaw_rate: float | None) -> None:
        """
        Advance to t with the newest encoder speeds and gyro reading (None: none yet).

        The speeds from tick differences are the mean over the interval just ended, so
        that interval is integrated with them.
        """
        self.speed = self.radius_m * float(np.mean(wheel_speeds))
        if self._t is not None and t > self._t:
            dt = t - self._t
            # the chord of the arc at the held speed and rate: exact for a steady turn
            half = 0.5 * self.yaw_rate * dt
            chord = self.speed * dt * (math.sin(half) / half if abs(half) > 1e-12 else 1.0)
            mid = self.yaw + half
            self.x += chord * math.cos(mid)
            self.y += chord * math.sin(mid)
            self.yaw += self.yaw_rate * dt
        self._t = t
        if yaw_rate is not None:
            self.yaw_rate = float(yaw_rate)


@dataclass(frozen=True)
class SensorReadings:
    """What one car's sensors give at one published state."""

    imu: list                             #: [(ImuSample, what it was taken with)] due now
    encoder: EncoderSample | None         #: taken now (every n-th state), or None
    estimate: DeadReckoning | None        #: updated with this encoder sample (IMU and encoders)


class CarSensors:
    """
    One car's IMU and encoders, sampled at its published states: the one sensor pipeline.

    The simulator node publishes what :meth:`sample` returns; the one-process loop
    (:mod:`.manoeuvres`, ``closed_loop``) feeds it to the controller's
    :class:`~.observer_feed.ObserverFeed`. The IMU
    samples every ``imu_every``-th state and delivers each sample ``dead_time`` later;
    the encoders every ``encoder_every``-th state; with both, dead reckoning follows each
    encoder sample (started at the car's pose).
    """

    def __init__(self, imu: Imu | None, imu_every: int, encoders: Encoders | None,
                 encoder_every: int, radius_m: float, period_s: float) -> None:
        self.imu, self.imu_every = imu, imu_every
        self.encoders, self.encoder_every = encoders, encoder_every
        self.radius_m = radius_m
        self.period_s = period_s                #: between two published states, s
        self._delay = DelayLine(imu.config.dead_time_s if imu is not None else 0.0)
        self.estimator: DeadReckoning | None = None
        self.gyro: float | None = None          #: the newest delivered yaw rate, rad/s
        self.samples = 0

    def reset_estimate(self) -> None:
        """Forget the estimate (the car was reset or placed): it restarts at the new pose."""
        self.estimator = None

    def sample(self, session, car: int, t_s: float, taken: object = None) -> SensorReadings:
        """Sample at the published state of car ``car`` at t_s (``taken``: its stamp)."""
        n = self.samples
        self.samples += 1
        imu: list = []
        if self.imu is not None:
            if n % self.imu_every == 0:
                x = session.state(car)
                self._delay.push(t_s, (self.imu.measure(t_s, x, session.derivative(car)),
                                       taken))
            imu = self._delay.due(t_s)
            if imu:
                self.gyro = imu[-1][0].angular_velocity[2]
        encoder = None
        estimate = None
        if self.encoders is not None and n % self.encoder_every == 0:
            travel = session.wheel_travel[car]
            if n == 0:
                # counting before the start, the car in its initial state: the first
                # reading has a speed (a rolling car's encoders do not read 0)
                dt = self.encoder_every * self.period_s
                omega = session.state(car)[OMEGA_FL:OMEGA_FL + 4]
                self.encoders.prime(t_s - dt, travel - omega * dt)
            encoder = self.encoders.measure(t_s, travel)
            if self.imu is not None:
                if self.estimator is None:
                    x0 = session.state(car)
                    self.estimator = DeadReckoning(
                        self.radius_m, (float(x0[X]), float(x0[Y]), float(x0[YAW])))
                self.estimator.update(t_s, encoder.speeds, self.gyro)
                estimate = self.estimator
        return SensorReadings(imu, encoder, estimate)


def car_sensors(params: ModelParams, suite: SensorSuite, car: int, imu_every: int,
                encoder_every: int, period_s: float) -> CarSensors:
    """Return car ``car``'s IMU and encoders of ``suite``, sampled every n-th state."""
    return CarSensors(
        Imu(suite.imu, params.vehicle.gravity, noise_generator(suite.seed, car)), imu_every,
        Encoders(suite.ticks_per_rev), encoder_every,
        0.5 * (params.front_static_radius + params.rear_static_radius), period_s)
