"""Burckhardt tyre: the vector form is the printed Eq. 2.17-2.25, bounded."""
from __future__ import annotations

import math

from fourwd_sim.core.model.tyre import mu_over_slip, wheel_force
from fourwd_sim.params.surfaces import SURFACES
import numpy as np
from numpy.testing import assert_allclose
import pytest


def printed_forces(vw, alpha, lam, fz, c1, c2, c3):
    """Eq. 2.18-2.25 exactly as printed (forward motion)."""
    den = max(1.0, lam * math.cos(alpha))
    s_res = math.sqrt(1 + lam ** 2 - 2 * lam * math.cos(alpha)) / den     # Eq. 2.21
    mu = c1 * (1 - math.exp(-c2 * s_res)) - c3 * s_res                   # Eq. 2.23
    fx = fz * mu / s_res * (lam - math.cos(alpha)) / den                 # Eq. 2.24
    fy = fz * mu / s_res * math.sin(alpha) / den                         # Eq. 2.25
    return fx, fy, s_res


@pytest.mark.parametrize('surface', sorted(SURFACES))
def test_vector_form_equals_printed_equations(surface, rng) -> None:
    t = SURFACES[surface]
    r_stat, fz = 0.0495, 8.8
    checked = 0
    for _ in range(200):
        vw = rng.uniform(0.5, 20.0)          # above the regularisation speed
        alpha = rng.uniform(-0.3, 0.3)
        lam = rng.uniform(0.7, 1.3)
        fx_p, fy_p, s_p = printed_forces(vw, alpha, lam, fz, t.c1, t.c2, t.c3)
        if s_p > 1.0 or s_p < 1e-6:
            continue  # printed law is unbounded there (tested below)
        # wheel frame: alpha = -atan2(vyw, vxw)
        vxw, vyw = vw * math.cos(alpha), -vw * math.sin(alpha)
        omega = lam * vw / r_stat            # Eq. 2.17 with Eq. 2.11
        fx, fy, s, _ = wheel_force(vxw, vyw, omega, r_stat, fz, t.c1, t.c2, t.c3, 0.5)
        assert_allclose([fx, fy, s], [fx_p, fy_p, s_p], rtol=1e-9, atol=1e-12)
        checked += 1
    assert checked >= 100      # most samples are inside the printed law's range


def test_friction_is_bounded_and_never_pushes_along_sliding() -> None:
    t = SURFACES['dry_asphalt']
    s = np.linspace(0.0, 10.0, 2001)
    mu = np.array([mu_over_slip(x, t.c1, t.c2, t.c3) * x for x in s])
    assert np.all(mu >= 0.0)
    # printed law is negative beyond ~2.46; bounded law holds mu(1) there
    assert t.c1 * (1 - math.exp(-t.c2 * 3.0)) - t.c3 * 3.0 < 0.0
    assert_allclose(mu[s >= 1.0], t.mu(1.0))
    assert_allclose(mu_over_slip(0.0, t.c1, t.c2, t.c3), t.initial_slope)
    assert_allclose(mu_over_slip(1e-7, t.c1, t.c2, t.c3), t.initial_slope, rtol=1e-5)


def test_force_opposes_sliding_velocity_everywhere(rng) -> None:
    t = SURFACES['wet_asphalt']
    for _ in range(2000):
        vxw, vyw = rng.uniform(-3, 3), rng.uniform(-3, 3)
        omega = rng.uniform(-80, 80)
        fx, fy, s, mu = wheel_force(vxw, vyw, omega, 0.05, 8.0, t.c1, t.c2, t.c3, 0.5)
        slide_x, slide_y = vxw - omega * 0.05, vyw
        assert fx * slide_x + fy * slide_y <= 1e-12
        assert math.hypot(fx, fy) <= 8.0 * t.peak_mu * (1 + 1e-9)
        assert math.isfinite(fx) and math.isfinite(fy)


def test_standstill_is_force_free_and_reverse_mirrors_forward() -> None:
    t = SURFACES['dry_asphalt']
    assert wheel_force(0.0, 0.0, 0.0, 0.05, 8.0, t.c1, t.c2, t.c3, 0.5)[:2] == (-0.0, -0.0)
    fwd = wheel_force(2.0, 0.1, 41.0, 0.05, 8.0, t.c1, t.c2, t.c3, 0.5)
    rev = wheel_force(-2.0, -0.1, -41.0, 0.05, 8.0, t.c1, t.c2, t.c3, 0.5)
    assert_allclose(rev[:2], [-fwd[0], -fwd[1]], rtol=1e-12)
    assert_allclose(rev[2:], fwd[2:], rtol=1e-12)
