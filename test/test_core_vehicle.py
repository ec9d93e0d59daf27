"""Nonlinear model physics: symmetry, signs, energy, standstill, reverse."""
from __future__ import annotations

from dataclasses import replace
import math

from fourwd_sim.core.model.vehicle import (diagnostics, f, free_rolling_state, kinetic_energy, NU,
                                           NX, OMEGA_FL, OMEGA_RR, speed_and_side_slip, STEERING,
                                           TAU_FL, TAU_FR, TAU_RL, TAU_RR, VX, VY, X, Y, YAW,
                                           YAW_RATE)
from fourwd_sim.core.solver.integrator import Integrator
from fourwd_sim.errors import InputError
import numpy as np
from numpy.testing import assert_allclose
import pytest


def drive(params, x0, u, seconds, dt=1e-3):
    integ = Integrator(params, x0, dt)
    integ.set_input(u)
    integ.advance(int(round(seconds / dt)))
    return integ


def u_of(steer=0.0, fl=0.0, fr=0.0, rl=0.0, rr=0.0):
    u = np.zeros(NU)
    u[STEERING], u[TAU_FL], u[TAU_FR], u[TAU_RL], u[TAU_RR] = steer, fl, fr, rl, rr
    return u


def test_contract_validates_inputs(car) -> None:
    with pytest.raises(InputError, match='state: expected shape'):
        f(0.0, np.zeros(3), np.zeros(NU), car)
    with pytest.raises(InputError, match='input: contains non-finite'):
        f(0.0, np.zeros(NX), np.array([0, np.nan, 0, 0, 0]), car)


def test_straight_symmetric_driving_stays_straight(chapter2_car) -> None:
    x0 = free_rolling_state(chapter2_car, 3.0)
    integ = drive(chapter2_car, x0, u_of(fl=0.05, fr=0.05, rl=0.05, rr=0.05), 3.0)
    x = integ.x
    assert x[VX] > 3.5   # equal torques accelerate
    assert abs(x[VY]) < 1e-12 and abs(x[YAW_RATE]) < 1e-12
    assert abs(x[Y]) < 1e-12 and abs(x[YAW]) < 1e-12
    assert_allclose(x[OMEGA_FL], x[OMEGA_FL + 1], rtol=1e-12)


def test_mirror_symmetry(chapter2_car) -> None:
    x0 = free_rolling_state(chapter2_car, 3.0)
    a = drive(chapter2_car, x0, u_of(0.12, 0.02, 0.05, 0.03, 0.06), 2.0).x
    b = drive(chapter2_car, x0, u_of(-0.12, 0.05, 0.02, 0.06, 0.03), 2.0).x
    assert_allclose([b[X], b[VX]], [a[X], a[VX]], rtol=1e-9)
    assert_allclose([b[Y], b[VY], b[YAW_RATE], b[YAW]],
                    [-a[Y], -a[VY], -a[YAW_RATE], -a[YAW]], rtol=1e-8, atol=1e-12)
    assert_allclose(b[OMEGA_FL:OMEGA_RR + 1], a[[4, 3, 6, 5]], rtol=1e-9)


def test_left_steer_yaws_left_and_right_torque_yaws_left(chapter2_car) -> None:
    x0 = free_rolling_state(chapter2_car, 3.0)
    assert drive(chapter2_car, x0, u_of(0.1), 1.0).x[YAW_RATE] > 0.3
    tv = drive(chapter2_car, x0, u_of(0.0, -0.05, 0.05, -0.05, 0.05), 1.0).x
    assert tv[YAW_RATE] > 0.05 and tv[Y] > 0.0


def test_zero_torque_power_balance(chapter2_car, rng) -> None:
    """dE/dt = sum tau omega + sum F . v_slide <= 0 at any state."""
    p = chapter2_car
    pts = np.array([(p.vehicle.cog_to_front_axle, 0.12), (p.vehicle.cog_to_front_axle, -0.12),
                    (-p.vehicle.cog_to_rear_axle, 0.12), (-p.vehicle.cog_to_rear_axle, -0.12)])
    radii = [p.front_static_radius] * 2 + [p.rear_static_radius] * 2
    for _ in range(500):
        x = np.zeros(NX)
        x[VX], x[VY], x[YAW_RATE] = rng.uniform(-4, 4), rng.uniform(-1, 1), rng.uniform(-3, 3)
        x[OMEGA_FL:OMEGA_RR + 1] = rng.uniform(-90, 90, 4)
        u = u_of(rng.uniform(-0.4, 0.4))
        xd = f(0.0, x, u, p)
        m, jz, jw = p.vehicle.mass, p.vehicle.yaw_inertia, p.vehicle.wheel_inertia
        # translational kinetic energy rate uses the inertial acceleration
        ax, ay = xd[VX] - x[YAW_RATE] * x[VY], xd[VY] + x[YAW_RATE] * x[VX]
        de = (m * (x[VX] * ax + x[VY] * ay) + jz * x[YAW_RATE] * xd[YAW_RATE]
              + jw * np.dot(x[OMEGA_FL:OMEGA_RR + 1], xd[OMEGA_FL:OMEGA_RR + 1]))
        d = diagnostics(x, u, p)
        slide = 0.0
        for i, (px, py) in enumerate(pts):
            vbx, vby = x[VX] - x[YAW_RATE] * py, x[VY] + x[YAW_RATE] * px
            dl = u[STEERING] if i < 2 else 0.0
            vxw = vbx * math.cos(dl) + vby * math.sin(dl)
            vyw = -vbx * math.sin(dl) + vby * math.cos(dl)
            slide += d[i, 3] * (vxw - x[OMEGA_FL + i] * radii[i]) + d[i, 4] * vyw
        assert_allclose(de, slide, rtol=1e-8, atol=1e-9)
        assert de <= 1e-12


def test_coasting_never_gains_energy(chapter2_car) -> None:
    x = free_rolling_state(chapter2_car, 4.0)
    x[OMEGA_FL] *= 1.2   # start with some slip and a steer
    integ = Integrator(chapter2_car, x)
    integ.set_input(u_of(0.2))
    e = [kinetic_energy(integ.x, chapter2_car)]
    for _ in range(300):
        integ.advance(10)
        e.append(kinetic_energy(integ.x, chapter2_car))
    assert np.all(np.diff(e) <= 1e-12)


def test_standstill_with_zero_torque_is_exact_rest(car) -> None:
    integ = drive(car, np.zeros(NX), u_of(0.3), 5.0)
    assert np.all(integ.x == 0.0)


def test_start_brake_through_zero_reverse_and_back(car) -> None:
    """From rest: forward, brake into reverse, forward again; then coast to rest."""
    integ = Integrator(car, np.zeros(NX))
    log = []
    for seconds, tq in ((1.0, 0.15), (2.0, -0.15), (1.5, 0.15), (25.0, 0.0)):
        integ.set_input(u_of(0.0, tq, tq, tq, tq))
        for _ in range(int(seconds * 1000)):
            integ.advance(1)
            log.append(integ.x.copy())
    xs = np.array(log)
    assert np.all(np.isfinite(xs))
    vx = xs[:, VX]
    assert vx[999] > 0.5 and vx.min() < -0.5 and vx[4499] > -0.2
    # no chattering: the speed crosses zero a handful of times, not at every step
    crossings = np.count_nonzero(np.diff(np.sign(vx[np.abs(vx) > 1e-9])) != 0)
    assert crossings <= 3
    # wheel speeds follow smoothly: no step-to-step sign flipping
    dw = np.diff(xs[:, OMEGA_FL])
    assert np.count_nonzero(np.diff(np.sign(dw[np.abs(dw) > 1e-9])) != 0) <= 6
    # coasting (rolling resistance on) ends at rest and stays there, no drift
    assert abs(vx[-1]) < 1e-3
    assert abs(xs[-1, X] - xs[-1001, X]) < 1e-3
    assert np.all(np.abs(xs[:, VY]) < 1e-9)


def test_tiny_wheel_inertia_is_stable_at_every_speed(car) -> None:
    stiff = replace(car, vehicle=replace(car.vehicle, wheel_inertia=1e-5))
    for v0 in (0.0, 0.05, 0.5, 2.0, 8.0):
        integ = drive(stiff, free_rolling_state(stiff, v0), u_of(0.03, 0.1, 0.1, 0.1, 0.1), 1.0)
        assert np.all(np.isfinite(integ.x)), v0
        assert int(integ.stats[4]) == 0
        v, beta = speed_and_side_slip(integ.x[VX], integ.x[VY])
        assert v > v0 and abs(beta) < 0.3


def test_wheel_spin_is_limited_by_friction(car) -> None:
    """Full torque on ice from rest: wheels spin up, the car accelerates at <= mu g."""
    ice = car.with_surface('ice')
    integ = drive(ice, np.zeros(NX), u_of(0.0, 0.5, 0.5, 0.5, 0.5), 1.0)
    assert integ.x[OMEGA_FL] * ice.front_static_radius > 2 * integ.x[VX]   # spinning
    assert integ.x[VX] <= 0.05 * 9.81 * 1.0 * 1.001
    assert integ.x[VX] > 0.3


@pytest.mark.parametrize('v0', [0.0, 0.05, 0.3])
def test_launch_from_rest_converges_with_step_size(car, v0) -> None:
    """Hard launch, tiny wheel inertia: 1 ms agrees with 0.25 ms (no spurious solution)."""
    stiff = replace(car, vehicle=replace(car.vehicle, wheel_inertia=1e-5))
    u = u_of(0.03, 0.1, 0.1, 0.1, 0.1)
    coarse = drive(stiff, free_rolling_state(stiff, v0), u, 1.0, dt=1e-3)
    fine = drive(stiff, free_rolling_state(stiff, v0), u, 1.0, dt=2.5e-4)
    assert_allclose(coarse.x[[VX, YAW_RATE, X]], fine.x[[VX, YAW_RATE, X]], rtol=5e-3)
    # at most the torque-limited acceleration 4 tau / (r m)
    assert v0 + 1.5 < coarse.x[VX] <= v0 + 4 * 0.1 / stiff.front_static_radius / 3.5
