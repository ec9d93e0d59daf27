"""
Cornering limits against an independent steady-state solution (written here).

The reference: steady states at held speed by Newton's method on the public
model contract ``f(t, x, u, params)`` with its own unknowns (vy, not beta) and
finite differences, followed in small steps from straight driving; stability
from the eigenvalues of the lateral and wheel modes. ``fourwd-sim limits``
must agree on where the main branch ends, to its stated resolution.
"""
from __future__ import annotations

import math

from cli_run import run_cli
from fourwd_sim.analysis.limits import compute_limits, longitudinal_limits
from fourwd_sim.core.model.vehicle import f, free_rolling_state, VX, VY
import numpy as np
import pytest

B = math.radians(5.0)          # the side-slip bound of these tests
SIDE = np.array([-1.0, 1.0, -1.0, 1.0])


class Reference:
    """Held-speed steady states: unknowns y = [vy, r, omega x 4, tau0]."""

    def __init__(self, params, v: float) -> None:
        self.params, self.v = params, v
        veh = params.vehicle
        self.w = np.array([1 / veh.mass] * 2 + [1 / veh.yaw_inertia] + [1 / veh.wheel_inertia] * 4)

    def state(self, y: np.ndarray) -> np.ndarray:
        x = free_rolling_state(self.params, 0.0)
        x[VX] = math.sqrt(max(self.v ** 2 - y[0] ** 2, 0.0))
        x[VY], x[2], x[3:7] = y[0], y[1], y[2:6]
        return x

    def inputs(self, y: np.ndarray, delta: float, diff: float) -> np.ndarray:
        return np.concatenate([[delta], y[6] + SIDE * diff])

    def g(self, y: np.ndarray, delta: float, diff: float) -> np.ndarray:
        return f(0.0, self.state(y), self.inputs(y, delta, diff), self.params)[:7] / self.w

    def newton(self, y: np.ndarray, delta: float, diff: float = 0.0):
        y = y.copy()
        for _ in range(40):
            r = self.g(y, delta, diff)
            if np.max(np.abs(r)) < 1e-9:
                return y
            jac = np.empty((7, 7))
            for j in range(7):
                h = 1e-6 * (1.0 + abs(y[j]))
                e = np.zeros(7)
                e[j] = h
                jac[:, j] = (self.g(y + e, delta, diff) - r) / h
            try:
                step = np.linalg.solve(jac, -r)
            except np.linalg.LinAlgError:
                return None
            y += step * min(1.0, 0.5 / max(abs(step[0]), abs(step[1]), 1e-12))
        return None

    def stable(self, y: np.ndarray, delta: float, diff: float = 0.0) -> bool:
        x, u = self.state(y), self.inputs(y, delta, diff)
        idx = [1, 2, 3, 4, 5, 6]
        jac = np.empty((6, 6))
        base = f(0.0, x, u, self.params)[idx]
        for j, k in enumerate(idx):
            h = 1e-7 * (1.0 + abs(x[k]))
            xp = x.copy()
            xp[k] += h
            jac[:, j] = (f(0.0, xp, u, self.params)[idx] - base) / h
        return bool(np.max(np.linalg.eigvals(jac).real) < 0.0)

    def start(self) -> np.ndarray:
        x = free_rolling_state(self.params, self.v)
        return np.concatenate([[0.0, 0.0], x[3:7], [0.0]])

    def admissible(self, y, delta: float, diff: float = 0.0) -> bool:
        tau = self.inputs(y, delta, diff)[1:] if y is not None else None
        return (y is not None and self.stable(y, delta, diff)
                and abs(math.atan2(y[0], self.state(y)[VX])) <= B
                and np.max(np.abs(tau)) <= self.params.vehicle.max_wheel_torque)

    def march(self, vary: str, upper: float, step: float):
        """Small steps from 0 until the first inadmissible value: (last good, path, r_max)."""
        y, q, r_max = self.newton(self.start(), 0.0), 0.0, 0.0
        path = [(0.0, y)]
        while q + step <= upper + 1e-12:
            d, t = (q + step, 0.0) if vary == 'delta' else (0.0, q + step)
            y_new = self.newton(y, d, t)
            if not self.admissible(y_new, d, t):
                break
            q, y = q + step, y_new
            path.append((q, y))
            r_max = max(r_max, abs(y[1]))
        return q, path, r_max


CASES = [('dry_asphalt', 3.95), ('dry_asphalt', 6.55), ('dry_asphalt', 10.0),
         ('ice', 2.23), ('ice', 3.95), ('ice', 6.55)]


@pytest.fixture(scope='module')
def limits(car):
    out = {}
    for surf in ('dry_asphalt', 'ice'):
        speeds = np.array([v for s, v in CASES if s == surf])
        out[surf] = compute_limits(car.with_surface(surf), B, speeds, show_progress=False)
    return out


@pytest.mark.parametrize('surface, speed', CASES)
def test_the_steering_limit_is_where_the_main_branch_ends(car, limits, surface, speed) -> None:
    p = car.with_surface(surface)
    lim = limits[surface]
    i = int(np.nonzero(lim.speed == speed)[0][0])
    d_star = lim.max_steering[i]
    ref = Reference(p, speed)
    step = 0.0005 if surface == 'ice' else 0.001
    d_ref, path, _ = ref.march('delta', p.vehicle.max_steering_angle, step)
    resolution = max(0.005 * d_ref, 0.001)
    print(f'{surface} {speed} m/s: limits {d_star:.4f} rad ({lim.steering_limited_by[i]}), '
          f'reference {d_ref:.4f} rad')
    assert d_star == pytest.approx(d_ref, abs=resolution + step)
    assert np.isfinite(d_star) and d_star > 0.0                   # never NaN where one exists
    # inside the resolution the reference agrees that it is admissible (at the fold
    # itself an eigenvalue crosses 0 and the two verdicts may differ by round-off)
    # (from below along its own path: near a fold Newton from above can land on the
    # other, unstable solution)
    inside = max(d_star - resolution, 0.0)
    below = lambda d: max((q, y) for q, y in path if q <= d + 1e-12)[1]  # noqa: E731
    y_in = ref.newton(below(inside), inside)
    assert ref.admissible(y_in, inside)
    # and the state at delta* is the steady state the reference finds there
    y = ref.newton(below(d_star), d_star)
    assert y is not None
    beta = math.atan2(y[0], ref.state(y)[VX])
    if lim.steering_limited_by[i] == 'fold':
        # at a fold the state is ill-conditioned in the steering (dr/ddelta is unbounded):
        # limits follows the branch in r to the fold, past where steps in delta stop
        assert lim.lateral_accel_at_max_steering[i] >= speed * y[1] - 1e-6
        np.testing.assert_allclose(lim.lateral_accel_at_max_steering[i], speed * y[1],
                                   rtol=0.02)
    else:
        np.testing.assert_allclose([lim.beta_at_max[i], lim.lateral_accel_at_max_steering[i]],
                                   [beta, speed * y[1]], rtol=1e-5, atol=1e-7)
    # and the angle where it departs is not (spin-out, instability or the bound)
    dep = lim.departure_steering[i]
    if np.isfinite(dep):
        assert dep - d_star <= max(0.005 * d_star, 0.001) + 1e-12
        y_dep = ref.newton(y, dep)
        assert not ref.admissible(y_dep, dep)


def test_the_dry_limit_is_far_below_the_second_branch_the_grid_reported(limits) -> None:
    """The old grid said 0.40 rad from 3.95 m/s up; the car departs near 0.15 / 0.08 / 0.034."""
    lim = limits['dry_asphalt']
    np.testing.assert_allclose(lim.max_steering, [0.2375, 0.0806, 0.0338], atol=0.003)
    assert all(by == 'fold' for by in lim.steering_limited_by)
    assert np.all(np.abs(lim.max_lateral_accel) <= 1.17 * 9.81)


def test_torque_only_yaw_rate_limit_matches_the_reference(car) -> None:
    from fourwd_sim.core.solver.steady import branch_limit, SteadySolver, torque_resolution

    p = car.with_surface('snow')
    lim = compute_limits(p, B, np.array([3.0]), show_progress=False)
    q, st, _, _, _ = branch_limit(SteadySolver(p, 3.0), 'diff', p.vehicle.max_wheel_torque, B,
                                  tol=torque_resolution)
    ref = Reference(p, 3.0)
    step = 0.0005
    q_ref, path, r_ref = ref.march('diff', p.vehicle.max_wheel_torque, step)
    assert q == pytest.approx(q_ref, abs=max(0.001 * q_ref, 1e-5) + step)
    # r rises steeply toward the fold: compare the states at the same difference
    y = ref.newton(max((d, y) for d, y in path if d <= q + 1e-12)[1], 0.0, q)
    assert y is not None and st.yaw_rate == pytest.approx(y[1], rel=1e-5)
    assert lim.max_torque_only_yaw_rate[0] == pytest.approx(abs(st.yaw_rate), rel=1e-9)
    # at least what the reference's small steps reached (they stop short of the fold)
    assert lim.max_torque_only_yaw_rate[0] >= r_ref - 1e-9 and r_ref > 0.05


def _slope_at(p, v_start: float, taus: np.ndarray, speed: float, after_s: float = 0.3):
    """dv/dt where runs with equal torques from v_start pass ``speed`` after ``after_s``."""
    from fourwd_sim.core.solver.integrator import BatchIntegrator

    b = BatchIntegrator(p, np.stack([free_rolling_state(p, v_start)] * taus.size))
    b.u[:, 1:] = taus[:, None]
    v = []
    for _ in range(2000):
        v.append(np.hypot(b.x[:, VX], b.x[:, VY]))
        b.advance(1)
    v = np.array(v).T                                   # (n, 2000), 1 ms apart
    t = np.arange(v.shape[1]) * 1e-3
    out = np.full(taus.size, -np.inf)
    for i in range(taus.size):
        k = np.nonzero((v[i] >= speed) & (t >= after_s))[0]
        if k.size and v[i, int(after_s * 1000)] < speed:
            k = int(k[0])
            out[i] = np.polyfit(t[k - 50:k + 51], v[i, k - 50:k + 51], 1)[0]
    return out


def test_the_longitudinal_limit_is_the_best_torque_not_a_grid_point(car) -> None:
    """Snow, 5 m/s: a brute-force scan of 400 torques, dv/dt as the car passes 5 m/s."""
    p = car.with_surface('snow')
    equal, split, tf, tr = longitudinal_limits(p, np.array([0.5, 5.0]))
    brute = np.max(_slope_at(p, 4.0, np.linspace(0.0, p.vehicle.max_wheel_torque, 400), 5.0))
    assert equal[1] >= brute - 2e-3 * abs(brute)
    assert np.all(split >= equal - 1e-9)                            # a split can only help
    mu_g = p.tyre.peak_mu * p.vehicle.gravity
    assert np.all(split <= 1.01 * mu_g) and np.all(split >= 0.9 * mu_g)
    assert np.all((tf > 0) & (tr > 0))


def test_the_longitudinal_limit_is_measured_at_the_rows_speed(config_dir) -> None:
    # a mean over 0.3-0.6 s from the row's speed was the motor-limited car's value some
    # 2.7 m/s faster: 5.49 m/s^2 "at 3 m/s" where it has 9.0
    from fourwd_sim.params.files import load_params

    p = load_params(config_dir / 'model_car_realistic.yaml')
    equal, _, _, _ = longitudinal_limits(p, np.array([3.0, 5.5]))
    taus = np.array([p.vehicle.max_wheel_torque])
    for i, (v, start) in enumerate(((3.0, 0.0), (5.5, 3.0))):
        truth = _slope_at(p, start, taus, v, after_s=0.15)[0]
        assert equal[i] == pytest.approx(truth, rel=0.01), (v, equal[i], truth)
    assert equal[0] > 8.0


def test_max_lateral_accel_is_the_largest_on_the_branch(config_dir) -> None:
    """The realistic car ploughs: a_y at the largest steering is not its largest."""
    from fourwd_sim.params.files import load_params

    p = load_params(config_dir / 'model_car_realistic.yaml')
    lim = compute_limits(p, B, np.array([5.5]), show_progress=False)
    ref = Reference(p, 5.5)
    _, path, _ = ref.march('delta', p.vehicle.max_steering_angle, 0.005)
    ay_ref = max(5.5 * y[1] for _, y in path)
    # to the branch's resolution: the largest of its states, not of a curve through them
    assert lim.max_lateral_accel[0] == pytest.approx(ay_ref, rel=0.005)
    assert lim.lateral_accel_at_max_steering[0] < 0.95 * lim.max_lateral_accel[0]
    assert lim.max_steering_uncertain[0] == 0


def _fold_by_yaw_rate(ref: Reference, vary: str, y: np.ndarray, q: float, dr: float):
    """Past the input's fold in small yaw-rate steps (the input an unknown): last stable."""
    def g(w, r):   # w = [vy, q, omega x 4, tau0]
        yy = np.concatenate([[w[0], r], w[2:]])
        d, t = (w[1], 0.0) if vary == 'delta' else (0.0, w[1])
        return ref.g(yy, d, t)

    w, r = np.concatenate([[y[0], q], y[2:]]), y[1]
    while True:
        r_new, w_new = r + dr, w.copy()
        for _ in range(40):
            res = g(w_new, r_new)
            if np.max(np.abs(res)) < 1e-9:
                break
            jac = np.empty((7, 7))
            for j in range(7):
                e = np.zeros(7)
                e[j] = 1e-7 * (1.0 + abs(w_new[j]))
                jac[:, j] = (g(w_new + e, r_new) - res) / e[j]
            w_new = w_new - np.linalg.solve(jac, res)
        yy = np.concatenate([[w_new[0], r_new], w_new[2:]])
        d, t = (w_new[1], 0.0) if vary == 'delta' else (0.0, w_new[1])
        if not ref.admissible(yy, d, t):
            return r
        w, r = w_new, r_new


@pytest.mark.parametrize('surface, speed, vary', [('dry_asphalt', 8.0, 'delta'),
                                                  ('ice', 8.0, 'delta'),
                                                  ('dry_asphalt', 3.0, 'diff')])
def test_values_at_a_fold_are_resolved_to_half_a_percent(car, surface, speed, vary) -> None:
    # the input's own resolution left them low: a_y 0.4-1.9 % on dry, 20 % on ice at
    # 8 m/s (0.388 against 0.48), the torque-only yaw rate 0.4-2.8 %
    p = car.with_surface(surface)
    lim = compute_limits(p, B, np.array([speed]), show_progress=False)
    ref = Reference(p, speed)
    upper = p.vehicle.max_steering_angle if vary == 'delta' else p.vehicle.max_wheel_torque
    step = 0.0005 if vary == 'delta' else 0.002
    q, path, _ = ref.march(vary, upper, step)
    r_fold = _fold_by_yaw_rate(ref, vary, path[-1][1], q, 1e-4 * abs(path[-1][1][1]))
    got = lim.max_lateral_accel[0] / speed if vary == 'delta' else \
        lim.max_torque_only_yaw_rate[0]
    assert got == pytest.approx(r_fold, rel=0.005), (got, r_fold)


def test_a_plateau_of_lateral_acceleration_marks_the_steering_uncertain(car) -> None:
    """Ice with the CoG rearwards: a_y = mu g over a range of steering, the end unsure."""
    from dataclasses import replace

    p = replace(car, vehicle=replace(car.vehicle, cog_to_front_axle=0.19,
                                     cog_to_rear_axle=0.14)).with_surface('ice')
    lim = compute_limits(p, B, np.array([3.0, 8.0]), show_progress=False)
    np.testing.assert_array_equal(lim.max_steering_uncertain, [1, 1])
    mu_g = p.tyre.peak_mu * p.vehicle.gravity
    np.testing.assert_allclose(lim.max_lateral_accel, mu_g, rtol=0.005)
    dry = compute_limits(car, B, np.array([3.0, 8.0]), show_progress=False)
    np.testing.assert_array_equal(dry.max_steering_uncertain, [0, 0])


def test_limits_cli(tmp_path) -> None:
    res = run_cli('limits', '--surface', 'ice', '--speeds', '3', '--max-speed', '4', '--out',
                  str(tmp_path), timeout=300, process=True)
    assert res.returncode == 0, res.stderr
    lines = (tmp_path / 'limits_ice.csv').read_text().splitlines()
    header = lines[0].split(',')
    assert header == ['speed', 'max_steering_rad', 'max_lateral_accel', 'beta_at_max_deg',
                      'max_longitudinal_accel', 'max_torque_only_yaw_rate',
                      'departure_steering_rad', 'steering_limited_by',
                      'max_longitudinal_accel_split', 'best_front_torque', 'best_rear_torque',
                      'torque_only_limited_by', 'lateral_accel_at_max_steering',
                      'max_steering_uncertain']
    rows = [dict(zip(header, ln.split(','))) for ln in lines[1:]]
    assert len(rows) == 3 and all(r['steering_limited_by'] for r in rows)
    assert all(r['max_steering_uncertain'] in ('0', '1') for r in rows)
    assert all(float(r['max_lateral_accel']) >= float(r['lateral_accel_at_max_steering'])
               for r in rows)
    assert all(math.isfinite(float(r['max_steering_rad'])) for r in rows)
    assert (tmp_path / 'limits_ice.png').stat().st_size > 5000
    assert '100%' in res.stderr
    bad = run_cli('limits', '--surface', 'lava', '--out', str(tmp_path), timeout=60)
    assert bad.returncode == 2 and 'unknown surface' in bad.stderr


def test_limits_of_a_custom_tyre_is_that_tyre_only(tmp_path, config_dir) -> None:
    # it computed the seven Table 2 surfaces, ignoring the file's own curve
    text = (config_dir / 'model_car.yaml').read_text()
    assert 'surface: dry_asphalt' in text
    car = tmp_path / 'car.yaml'
    car.write_text(text.replace('surface: dry_asphalt', 'c1: 1.0\n      c2: 20.0\n'
                                '      c3: 0.4', 1))
    res = run_cli('limits', '--params', str(car), '--speeds', '2', '--max-speed', '3', '--out',
                  str(tmp_path / 'o'), timeout=300)
    assert res.returncode == 0, res.stderr
    written = sorted(p.name for p in (tmp_path / 'o').iterdir())
    assert written == ['limits_custom.csv', 'limits_custom.png']
