"""The IMU and the wheel encoders against the model's own state (no ROS)."""
from __future__ import annotations

import math

from fourwd_sim.core.loop.sensors import DelayLine, Encoders, every_nth, Imu
from fourwd_sim.core.model.vehicle import (f, free_rolling_state, NU, STEERING, TAU_FL, VX, VY,
                                           YAW_RATE)
from fourwd_sim.core.solver.integrator import Integrator
from fourwd_sim.errors import InputError
from fourwd_sim.params.sensor_settings import ImuConfig
import numpy as np
from numpy.testing import assert_allclose, assert_array_equal
import pytest


def test_imu_at_rest_reads_gravity_up_and_nothing_else(car) -> None:
    x = free_rolling_state(car, 0.0)
    imu = Imu(ImuConfig(100.0), car.vehicle.gravity, np.random.default_rng(1))
    s = imu.measure(0.0, x, f(0.0, x, np.zeros(NU), car))
    assert s.linear_acceleration == (0.0, 0.0, car.vehicle.gravity)   # REP 145: +g on z
    assert s.angular_velocity == (0.0, 0.0, 0.0)


def test_imu_in_a_steady_circle_reads_a_y_equal_v_r(car) -> None:
    u = np.zeros(NU)
    u[STEERING] = 0.08
    u[TAU_FL:TAU_FL + 4] = 0.012           # about what rolling resistance takes at 3 m/s
    integ = Integrator(car, free_rolling_state(car, 3.0))
    integ.set_input(u)
    integ.advance(8000)                    # 8 s: settled
    x = integ.x.copy()
    imu = Imu(ImuConfig(100.0), car.vehicle.gravity, np.random.default_rng(1))
    s = imu.measure(8.0, x, f(0.0, x, u, car))
    v = math.hypot(x[VX], x[VY])
    assert s.angular_velocity[2] == x[YAW_RATE] and x[YAW_RATE] > 0.4
    assert s.linear_acceleration[1] == pytest.approx(v * x[YAW_RATE], rel=0.02)
    assert abs(s.linear_acceleration[0]) < 0.05 * s.linear_acceleration[1]


def test_the_same_seed_gives_the_same_noise_and_another_seed_other_noise(car) -> None:
    cfg = ImuConfig(100.0, gyro_noise=0.01, accel_noise=0.1, gyro_bias_walk=0.002)
    x = free_rolling_state(car, 2.0)
    xdot = f(0.0, x, np.zeros(NU), car)

    def readings(seed: int) -> np.ndarray:
        imu = Imu(cfg, car.vehicle.gravity, np.random.default_rng([seed, 0]))
        return np.array([imu.measure(0.01 * k, x, xdot).angular_velocity
                         + imu.measure(0.01 * k, x, xdot).linear_acceleration
                         for k in range(400)])
    a, b, c = readings(7), readings(7), readings(8)
    assert_array_equal(a, b)
    assert not np.allclose(a, c)
    # the noise has the asked-for spread (400 samples: within 15 %) around the truth
    assert np.std(a[:, 3] - xdot[VX] + x[YAW_RATE] * x[VY]) == pytest.approx(0.1, rel=0.15)


def test_encoders_quantise_angles_and_measure_speed_from_ticks() -> None:
    enc = Encoders(ticks_per_rev=100)
    tick = 2 * math.pi / 100
    omega = np.array([10.0, 10.0, -5.0, 0.0])
    out = []
    for k in range(60):                    # turned angles, not wrapped (wheel_travel)
        out.append(enc.measure(0.01 * k, omega * 0.01 * k + 0.001))
    ang = np.array([o.angles for o in out])
    assert_allclose(np.mod(ang / tick + 1e-9, 1.0), 0.0, atol=1e-6)   # whole ticks
    speeds = np.array([o.speeds for o in out[1:]])
    # each speed is within one tick per sample of the truth, the mean equals it
    assert np.all(np.abs(speeds - omega) <= tick / 0.01 + 1e-9)
    assert_allclose(np.mean(speeds, axis=0), omega, atol=tick / 0.01 / 10)


def test_dead_time_and_rates_are_checked() -> None:
    line = DelayLine(0.02)
    for k in range(5):
        line.push(0.01 * k, k)
    assert line.due(0.025) == [0] and line.due(0.05) == [1, 2, 3] and line.due(0.05) == []
    assert every_nth(50.0, 100, 'sensors.imu.rate_hz') == 2
    with pytest.raises(InputError, match='sensors.imu.rate_hz: 30 Hz must divide'):
        every_nth(30.0, 100, 'sensors.imu.rate_hz')
    with pytest.raises(InputError, match='sensors.imu.gyro_noise'):
        ImuConfig(100.0, gyro_noise=-1.0)


def test_dead_reckoning_follows_a_steady_turn_from_encoders_and_gyro() -> None:
    from fourwd_sim.core.loop.sensors import DeadReckoning

    dr = DeadReckoning(0.05, (1.0, 2.0, 0.0))
    v, r = 2.0, 0.5
    for k in range(401):                   # 4 s at 100 Hz: a quarter of a circle and more
        dr.update(0.01 * k, (v / 0.05,) * 4, r)
    radius = v / r
    assert dr.yaw == pytest.approx(r * 4.0)
    # on the circle of radius v / r around (1, 2 + R)
    assert math.hypot(dr.x - 1.0, dr.y - (2.0 + radius)) == pytest.approx(radius, rel=1e-6)
    assert dr.x == pytest.approx(1.0 + radius * math.sin(2.0), rel=1e-6)
    with pytest.raises(InputError, match='radius_m'):
        DeadReckoning(0.0, (0.0, 0.0, 0.0))
