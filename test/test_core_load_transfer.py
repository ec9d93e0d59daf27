"""Quasi-static load transfer: the loads sum to m g, move by m a h / L, lift off at >= 0."""
from __future__ import annotations

from dataclasses import replace

from fourwd_sim.core.model.vehicle import (D_FX, D_FY, D_FZ, diagnostics, f, free_rolling_state,
                                           NX, OMEGA_FL, STEERING, VX, VY, YAW_RATE)
from fourwd_sim.core.solver.integrator import Integrator
from fourwd_sim.errors import ParameterError
import numpy as np
from numpy.testing import assert_allclose
import pytest

H = 0.06    # m, CoG height of a 1:10 touring car


def lifted(car, h: float = H, share: float = 0.5):
    return replace(car, vehicle=replace(car.vehicle, cog_height=h,
                                        roll_stiffness_front_share=share))


def body_forces(d: np.ndarray, steering: float) -> tuple[float, float]:
    """Sum of the tyre forces in the body frame (front wheels turned by the steering)."""
    c, s = np.cos(steering), np.sin(steering)
    fx = d[:, D_FX].copy()
    fy = d[:, D_FY].copy()
    fx[:2], fy[:2] = d[:2, D_FX] * c - d[:2, D_FY] * s, d[:2, D_FX] * s + d[:2, D_FY] * c
    return float(fx.sum()), float(fy.sum())


def test_loads_sum_to_the_weight_and_agree_with_the_forces_they_make(car, rng) -> None:
    p = lifted(car)
    v = p.vehicle
    m, weight = v.mass, v.mass * v.gravity
    for _ in range(300):
        x = np.zeros(NX)
        x[VX], x[VY], x[YAW_RATE] = rng.uniform(0.2, 8.0), rng.uniform(-1, 1), rng.uniform(-4, 4)
        x[OMEGA_FL:OMEGA_FL + 4] = x[VX] / p.front_static_radius * rng.uniform(0.5, 1.6, 4)
        u = np.concatenate([[rng.uniform(-0.4, 0.4)], rng.uniform(-0.6, 0.6, 4)])
        d = diagnostics(x, u, p)
        fz = d[:, D_FZ]
        assert np.all(fz >= 0.0)
        assert_allclose(fz.sum(), weight, rtol=1e-12)
        # consistent, no lag: the loads are those of the accelerations these very loads give
        fx, fy = body_forces(d, u[STEERING])
        ax, ay = fx / m, fy / m
        front = np.clip(2 * p.front_wheel_load - m * ax * H / v.wheelbase, 0.0, weight)
        assert_allclose(fz[0] + fz[1], front, atol=1e-9 * weight)
        lat = m * ay * H / v.track_width
        if abs(0.5 * lat) < 0.5 * front and abs(0.5 * lat) < 0.5 * (weight - front):
            assert_allclose([fz[1] - fz[0], fz[3] - fz[2]], [lat, lat], atol=1e-9 * weight)


def test_steady_acceleration_moves_m_ax_h_over_l_to_the_rear(car) -> None:
    p = lifted(car)
    v = p.vehicle
    integ = Integrator(p, free_rolling_state(p, 2.0))
    u = np.array([0.0, 0.2, 0.2, 0.2, 0.2])
    integ.set_input(u)
    integ.advance(400)
    x = integ.x
    ax = f(0.0, x, u, p)[VX]
    d = diagnostics(x, u, p)
    assert ax > 3.0
    assert_allclose(2 * p.front_wheel_load - (d[0, D_FZ] + d[1, D_FZ]),
                    v.mass * ax * H / v.wheelbase, rtol=1e-9)
    assert_allclose(d[:, D_FZ].sum(), v.mass * v.gravity, rtol=1e-12)


def test_steady_circle_moves_m_ay_h_over_track_to_the_outer_wheels(car) -> None:
    for share in (0.5, 0.7):
        p = lifted(car, share=share)
        v = p.vehicle
        integ = Integrator(p, free_rolling_state(p, 3.0))
        u = np.array([0.15, 0.0, 0.0, 0.0, 0.0])
        for _ in range(400):            # hold 3 m/s on a constant steering angle: a circle
            u[1:] = 0.5 * (3.0 - integ.x[VX])
            integ.set_input(u)
            integ.advance(10)
        x = integ.x
        xd = f(0.0, x, u, p)
        assert np.max(np.abs(xd[:3])) < 1e-3                         # steady
        ay = xd[VY] + x[YAW_RATE] * x[VX]       # specific force from the model's derivative
        d = diagnostics(x, u, p)
        total = v.mass * ay * H / v.track_width
        assert ay > 3.0
        # a left turn: each front wheel moves share * m a_y h / track to the right, each
        # rear one the rest; the roll moment of the loads is m a_y h
        assert_allclose(d[1, D_FZ] - d[0, D_FZ], 2 * share * total, rtol=1e-9)
        assert_allclose(d[3, D_FZ] - d[2, D_FZ], 2 * (1 - share) * total, rtol=1e-9)
        moment = (d[1, D_FZ] - d[0, D_FZ] + d[3, D_FZ] - d[2, D_FZ]) * v.half_track
        assert_allclose(moment, v.mass * ay * H, rtol=1e-9)


def test_an_inner_wheel_lifts_off_at_zero_load_and_never_below(car) -> None:
    p = lifted(car, share=1.0)      # all the roll on the front axle, a grippy tyre
    p = replace(p, tyre=replace(p.tyre, c1=1.9, surface='custom'))
    x = free_rolling_state(p, 4.0)
    x[YAW_RATE] = 3.0
    x[VY] = -1.0        # sliding sideways: large lateral force to the left
    d = diagnostics(x, np.array([0.3, 0.0, 0.0, 0.0, 0.0]), p)
    assert d[0, D_FZ] == 0.0 and d[1, D_FZ] > 0.0          # front inner wheel lifted
    assert np.all(d[:, D_FZ] >= 0.0)
    assert_allclose(d[:, D_FZ].sum(), p.vehicle.mass * p.vehicle.gravity, rtol=1e-12)
    assert d[0, D_FX] == 0.0 and d[0, D_FY] == 0.0          # no load, no force


def test_a_car_that_would_tip_over_is_refused(car) -> None:
    with pytest.raises(ParameterError, match=r'vehicle\.cog_height: 0\.07 m is above 0\.25 x'):
        lifted(car, 0.07)


def test_zero_height_keeps_the_static_loads_bit_for_bit(car, rng) -> None:
    p = lifted(car, 0.0)
    x = free_rolling_state(car, 3.0)
    x[YAW_RATE] = 1.0
    u = np.array([0.1, 0.3, -0.2, 0.1, 0.4])
    assert np.array_equal(f(0.0, x, u, p), f(0.0, x, u, car))
    d = diagnostics(x, u, p)
    assert_allclose(d[:, D_FZ], [p.front_wheel_load] * 2 + [p.rear_wheel_load] * 2, rtol=0)


def test_the_roll_moment_of_a_lifted_axle_goes_to_the_other_one(car) -> None:
    # 90 % of the roll stiffness at the front: its inner wheel lifts first; what the front
    # cannot carry then moves to the rear (before: lost, the transfer fell short of m a_y h/T)
    from fourwd_sim.core.model.kernel_layout import param_array
    from fourwd_sim.core.model.vehicle import _loads_at, param_tuple

    p = lifted(car, share=0.9)
    pt = param_tuple(param_array(p))
    m, g, track = p.vehicle.mass, p.vehicle.gravity, p.vehicle.track_width
    seen_lift = False
    for ay in np.linspace(0.0, 16.0, 33):
        fl, fr, rl, rr = _loads_at(0.0, float(ay), pt)[:4]
        seen_lift |= fl == 0.0
        assert min(fl, fr, rl, rr) >= 0.0
        assert_allclose(fl + fr + rl + rr, m * g, rtol=1e-12)
        if rl > 0.0:           # the rear inner wheel still down: the whole moment carried
            assert_allclose(0.5 * (fr + rr - fl - rl), m * ay * H / track, rtol=1e-12,
                            atol=1e-12)
    assert seen_lift
