"""Cornering limits on the nonlinear model: bounded by friction, CLI outputs."""
from __future__ import annotations

import math
import subprocess
import sys

from fourwd_sim.analysis.limits import compute_limits
import numpy as np
import pytest


@pytest.mark.parametrize('surface', ['dry_asphalt', 'snow'])
def test_limits_respect_friction_and_side_slip(car, surface) -> None:
    p = car.with_surface(surface)
    lim = compute_limits(p, math.radians(5.0), np.array([1.0, 3.0, 6.0]), n_steer=10,
                         n_torque=6, show_progress=False)
    mu_g = p.tyre.peak_mu * 9.81
    assert np.all(lim.max_lateral_accel <= 1.05 * mu_g)
    assert np.nanmax(lim.max_lateral_accel) >= 0.6 * mu_g        # it does reach the limit
    assert np.all(lim.beta_at_max <= math.radians(5.0) + 1e-12)
    assert np.all(lim.max_longitudinal_accel <= 1.02 * mu_g)
    assert np.all(lim.max_longitudinal_accel >= 0.5 * min(mu_g, 4 * 0.6 / 0.05 / 3.5))
    assert np.all(lim.max_torque_only_yaw_rate > 0.0)
    # kinematic limit at low speed: beta = l_r delta / L must stay below 5 deg
    assert lim.max_steering[0] <= math.radians(5.0) * p.vehicle.wheelbase / 0.17 + 0.05


def test_limits_cli(tmp_path) -> None:
    res = subprocess.run([sys.executable, '-m', 'fourwd_sim.cli', 'limits', '--surface', 'ice',
                          '--speeds', '3', '--max-speed', '4', '--out', str(tmp_path)],
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    data = np.loadtxt(tmp_path / 'limits_ice.csv', delimiter=',', skiprows=1)
    assert data.shape == (3, 6)
    assert (tmp_path / 'limits_ice.png').stat().st_size > 5000
    assert '100%' in res.stderr
    bad = subprocess.run([sys.executable, '-m', 'fourwd_sim.cli', 'limits', '--surface', 'lava',
                          '--out', str(tmp_path)], capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and 'unknown surface' in bad.stderr
