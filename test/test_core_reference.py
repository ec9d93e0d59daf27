"""Chapter 3 linear model: linearisation of chapter 2, Tables 3-5, neutral steer."""
from __future__ import annotations

import math

from fourwd_sim.analysis.report_tables import ALL_TABLES
from fourwd_sim.core.control.reference import LinearModel, U_DELTA
from fourwd_sim.core.model.vehicle import (diagnostics, f, free_rolling_state, NU, OMEGA_FL,
                                           STEERING, VX, VY, YAW_RATE)
from fourwd_sim.errors import InputError
from fourwd_sim.params.files import load_params
import numpy as np
from numpy.testing import assert_allclose
import pytest


def lateral_rates(params, v, beta, r, delta):
    """
    beta-dot and r-dot of the nonlinear model at (v, beta, r).

    Chapter 3 takes the longitudinal forces as inputs (Eq. 3.4), so here
    every wheel is free-rolling in its own frame (Fx = 0): the fast wheel
    modes are eliminated quasi-statically, as the linear model assumes.
    """
    x = free_rolling_state(params, v)
    x[VX], x[VY], x[YAW_RATE] = v * math.cos(beta), v * math.sin(beta), r
    for i, (px, py) in enumerate(params.vehicle.wheel_positions()):
        vbx, vby = x[VX] - r * py, x[VY] + r * px
        dl = delta if i < 2 else 0.0
        vxw = vbx * math.cos(dl) + vby * math.sin(dl)
        radius = params.front_static_radius if i < 2 else params.rear_static_radius
        x[OMEGA_FL + i] = vxw / radius
    u = np.zeros(NU)
    u[STEERING] = delta
    xd = f(0.0, x, u, params)
    beta_dot = (x[VX] * xd[VY] - x[VY] * xd[VX]) / v ** 2
    return np.array([beta_dot, xd[YAW_RATE]])


@pytest.mark.parametrize('v', [2.0, 5.0, 10.0])
def test_linearisation_of_nonlinear_model_matches_eq_3_31(chapter2_car, v) -> None:
    p = chapter2_car
    lin = LinearModel.from_params(p)
    a, b = lin.lateral_matrices(v)
    eps = 1e-6
    jac = np.column_stack([
        (lateral_rates(p, v, eps, 0, 0) - lateral_rates(p, v, -eps, 0, 0)) / (2 * eps),
        (lateral_rates(p, v, 0, eps, 0) - lateral_rates(p, v, 0, -eps, 0)) / (2 * eps),
        (lateral_rates(p, v, 0, 0, eps) - lateral_rates(p, v, 0, 0, -eps)) / (2 * eps),
    ])
    assert_allclose(jac[:, :2], a, rtol=2e-3, atol=1e-6)
    assert_allclose(jac[:, 2], b[:, U_DELTA], rtol=2e-3)


def test_force_inputs_match_nonlinear_yaw_moment(chapter2_car) -> None:
    """B's Fx columns: a longitudinal force on wheel i gives -/+ (l_w/2) Fx / J_z."""
    p = chapter2_car
    b = LinearModel.from_params(p).lateral_matrices(5.0)[1]
    x = free_rolling_state(p, 5.0)
    for i in range(4):
        xp = x.copy()
        xp[OMEGA_FL + i] *= 1.001       # small drive slip on wheel i
        fx = diagnostics(xp, np.zeros(NU), p)[i, 3]
        rdot = f(0.0, xp, np.zeros(NU), p)[YAW_RATE]
        assert_allclose(rdot / fx, b[1, 1 + i], rtol=1e-9)
        assert b[0, 1 + i] == 0.0


def test_printed_reference_is_exactly_neutral_steer(car) -> None:
    for name in ('dry_asphalt', 'snow'):
        lin = LinearModel.from_params(car.with_surface(name))
        assert abs(lin.understeer_gradient) < 1e-15
        ss = lin.steady_state(4.0, 0.05)
        assert_allclose(ss.yaw_rate_rad_s, 4.0 * 0.05 / car.vehicle.wheelbase, rtol=1e-12)


def test_tables_3_to_5_reproduced(config_dir) -> None:
    lin = LinearModel.from_params(load_params(config_dir / 'seed_tables.yaml'))
    for v, d, beta_deg, r, _, _ in ALL_TABLES:
        ss = lin.steady_state(v, math.radians(d))
        if d == 0:
            assert ss.beta_rad == 0.0 and ss.yaw_rate_rad_s == 0.0
            continue
        assert_allclose(math.degrees(ss.beta_rad), beta_deg, rtol=5e-3)
        assert_allclose(ss.yaw_rate_rad_s, r, rtol=5e-3)


def test_full_matrices_and_bad_speed(car) -> None:
    lin = LinearModel.from_params(car)
    a, b = lin.matrices(3.0)
    assert a.shape == (3, 3) and b.shape == (3, 5)
    assert_allclose(b[0, 1:], 1 / car.vehicle.mass)     # Eq. 3.30
    assert_allclose(a[2, 2], -(lin.rear_axle_cornering_stiffness * 0.17 ** 2
                               + lin.front_axle_cornering_stiffness * 0.16 ** 2)
                    / (car.vehicle.yaw_inertia * 3.0))   # A22 with its 1/v
    with pytest.raises(InputError, match='speed_m_s'):
        lin.lateral_matrices(0.0)
    with pytest.raises(InputError, match='steering_angle_rad'):
        lin.steady_state(3.0, float('nan'))


def test_closed_form_zero_order_hold_equals_expm(car, rng) -> None:
    """zoh_2x2 (the reference's step) against scipy's expm of the augmented matrix."""
    from scipy.linalg import expm

    from fourwd_sim.core.control.reference import LinearModel, zoh_2x2

    lin = LinearModel.from_params(car)
    cases = [(*lin.lateral_matrices(v), dt) for v in np.linspace(0.5, 25.0, 25)
             for dt in (1e-3, 1e-2, 0.1, 1.0)]
    cases = [(a, b[:, 0], dt) for a, b, dt in cases]
    cases += [(rng.normal(size=(2, 2)) * rng.uniform(0.01, 30.0), rng.normal(size=2),
               rng.uniform(1e-3, 0.1)) for _ in range(300)]          # complex, unstable too
    for a, b, dt in cases:
        phi, gamma = zoh_2x2(a, b, dt)
        aug = np.zeros((3, 3))
        aug[:2, :2], aug[:2, 2] = a * dt, b * dt
        full = expm(aug)
        scale = max(1.0, float(np.max(np.abs(full))))
        np.testing.assert_allclose(phi, full[:2, :2], rtol=0, atol=1e-12 * scale)
        np.testing.assert_allclose(gamma, full[:2, 2], rtol=1e-10, atol=1e-14 * scale)
