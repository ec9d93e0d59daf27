"""
``fourwd-sim limits``: the report's research questions on the nonlinear model.

Per surface and speed (speed held):

* **steering**: the largest angle delta* such that *every* angle from 0 to
  delta* has a stable steady state with |beta| <= the side-slip bound: the
  answer for a driver steering in from straight driving. Found by
  continuation of the steady state along the main branch from delta = 0
  (root finding on the model, stability from the eigenvalues of the lateral
  and wheel modes at held speed) and bisection of where it ends: a fold (no
  steady state: the car spins out), an unstable state, the beta bound or the
  steering limit. States on other branches (e.g. front-saturated ones at
  large angles, which a car steering in never reaches) are not counted.
  Resolution max(0.5 %, 0.001 rad).
* **longitudinal**: the largest acceleration over constant wheel torques, for
  equal torques and for the best front/rear split, by a zooming search (mean
  over 0.3-0.6 s from free rolling at the speed, batch simulation).
* **torque only** (question 2): the largest steady yaw rate at delta = 0 from a
  left/right torque difference, by the same continuation in the difference,
  within the torque limits.
"""
from __future__ import annotations

from dataclasses import dataclass
import math
from pathlib import Path
import sys

import numpy as np

from ..core.model.kernel_layout import param_array
from ..core.model.vehicle import (dynamics, free_rolling_state, ND, NX, NX_DYN, OMEGA_FL, STEERING,
                                  TAU_FL, VX, VY, YAW_RATE)
from ..core.solver.integrator import BatchIntegrator
from ..params.model_params import ModelParams
from ..params.surfaces import SURFACES

#: Left/right sign of each wheel (FL, FR, RL, RR) for a torque difference: right
#: wheels get +diff, left wheels -diff, so a positive difference turns left.
SIDE = np.array([-1.0, 1.0, -1.0, 1.0])
#: Where a branch ends (CSV column ``limited_by``).
FOLD, UNSTABLE, SIDE_SLIP, COMMAND_LIMIT, TORQUE_LIMIT = (
    'fold', 'unstable', 'side_slip', 'steering_limit', 'torque_limit')
#: Scaled residual below which a state counts as steady (N, N m).
RESIDUAL_TOL = 1e-7
#: Largest real part of an eigenvalue of a stable state (1/s): a margin for round-off.
STABLE_EIG = -1e-6
LONG_WINDOW = (0.3, 0.6)          # s: mean acceleration from free rolling


class Progress:
    """A one-line text progress bar on stderr."""

    def __init__(self, total: int, label: str, stream=sys.stderr) -> None:
        self.total, self.label, self.stream, self.done = total, label, stream, 0
        self._shown = -1
        self._tty = hasattr(stream, 'isatty') and stream.isatty()

    def step(self, n: int = 1) -> None:
        self.done = min(self.done + n, self.total)
        pct = int(100 * self.done / self.total)
        finished = self.done >= self.total
        # redraw in 2 % steps on a terminal; in a log, one line per surface
        if (self._tty and pct >= self._shown + 2) or finished:
            self._shown = pct
            bar = '#' * (30 * pct // 100)
            end = '\n' if finished else ''
            self.stream.write(f'\r{self.label:20s} [{bar:30s}] {pct:3d}%{end}')
            self.stream.flush()


@dataclass
class Limits:
    """Per speed, the limits (NaN where no steady state meets the constraints)."""

    surface: str
    speed: np.ndarray
    max_steering: np.ndarray            # rad, delta*
    max_lateral_accel: np.ndarray       # m/s^2 at delta*
    beta_at_max: np.ndarray             # rad at delta*
    departure_steering: np.ndarray      # rad: the first angle past delta* (NaN: none)
    steering_limited_by: list[str]
    max_longitudinal_accel: np.ndarray  # m/s^2, equal torques
    max_longitudinal_accel_split: np.ndarray  # m/s^2, best front/rear torques
    best_front_torque: np.ndarray       # N m per front wheel at the split optimum
    best_rear_torque: np.ndarray        # N m per rear wheel
    max_torque_only_yaw_rate: np.ndarray  # rad/s
    torque_only_limited_by: list[str]


@dataclass(frozen=True)
class SteadyState:
    """A steady state at held speed, and whether it is admissible."""

    z: np.ndarray          # [beta, r, omega x 4, tau0]
    stable: bool
    max_eig: float         # 1/s, largest real part (lateral and wheel modes)
    torques: np.ndarray    # N m per wheel

    @property
    def beta(self) -> float:
        return float(self.z[0])

    @property
    def yaw_rate(self) -> float:
        return float(self.z[1])


class SteadySolver:
    """
    Steady cornering at held speed V: root finding on the model itself.

    Unknowns z = [beta, r, omega_FL..RR, tau0]; the wheels get tau0 + SIDE *
    diff. Equations: the seven force-state derivatives vanish (residuals
    scaled to forces and torques). Stability: eigenvalues of the Jacobian of
    (vy, r, omega) at fixed vx and inputs.
    """

    def __init__(self, params: ModelParams, speed_m_s: float) -> None:
        self.params = params
        self.p = param_array(params)
        self.v = float(speed_m_s)
        veh = params.vehicle
        self.scale = np.array([veh.mass, veh.mass, veh.yaw_inertia] + [veh.wheel_inertia] * 4)
        self.tau_max = veh.max_wheel_torque
        self._x = np.zeros(NX)
        self._u = np.zeros(5)
        self._xd = np.zeros(NX)
        self._diag = np.zeros((4, ND))

    def initial(self) -> np.ndarray:
        """Straight driving: free rolling, the torque that holds the speed."""
        x = free_rolling_state(self.params, self.v)
        veh = self.params.vehicle
        tau0 = veh.rolling_resistance * veh.mass * veh.gravity * self.params.front_static_radius
        return np.concatenate([[0.0, 0.0], x[OMEGA_FL:OMEGA_FL + 4], [tau0 / 4.0]])

    def _set(self, z: np.ndarray, delta: float, diff: float) -> None:
        self._x[VX] = self.v * math.cos(z[0])
        self._x[VY] = self.v * math.sin(z[0])
        self._x[YAW_RATE] = z[1]
        self._x[OMEGA_FL:OMEGA_FL + 4] = z[2:6]
        self._u[STEERING] = delta
        self._u[TAU_FL:TAU_FL + 4] = z[6] + SIDE * diff

    def residual(self, z: np.ndarray, delta: float, diff: float) -> np.ndarray:
        """Scaled derivatives of the force states (zero at a steady state)."""
        self._set(z, delta, diff)
        dynamics(self._x, self._u, self.p, self._xd, self._diag, False)
        return self._xd[:NX_DYN] * self.scale

    def jacobian(self, z: np.ndarray, delta: float, diff: float) -> np.ndarray:
        """
        Return the residual's Jacobian by central differences.

        The steps have absolute floors: MINPACK's relative steps vanish for a
        side slip of 1e-25 rad and stall the solver.
        """
        jac = np.zeros((NX_DYN, z.size))
        for j in range(z.size):
            h = 1e-7 * max(1.0, abs(z[j]))
            zp, zm = z.copy(), z.copy()
            zp[j] += h
            zm[j] -= h
            jac[:, j] = (self.residual(zp, delta, diff) - self.residual(zm, delta, diff)) / (2 * h)
        return jac

    def max_eig(self, z: np.ndarray, delta: float, diff: float) -> float:
        """Largest real part of the lateral and wheel modes at held speed, 1/s."""
        self._set(z, delta, diff)
        x0 = self._x.copy()
        idx = [VY, YAW_RATE, OMEGA_FL, OMEGA_FL + 1, OMEGA_FL + 2, OMEGA_FL + 3]
        jac = np.zeros((6, 6))
        for j, k in enumerate(idx):
            h = 1e-6 * max(1.0, abs(x0[k]))
            cols = []
            for sgn in (1.0, -1.0):
                x = x0.copy()
                x[k] += sgn * h
                dynamics(x, self._u, self.p, self._xd, self._diag, False)
                cols.append(self._xd[idx].copy())
            jac[:, j] = (cols[0] - cols[1]) / (2 * h)
        return float(np.max(np.linalg.eigvals(jac).real))

    def solve(self, delta: float, diff: float, guess: np.ndarray) -> SteadyState | None:
        """Return the steady state nearest the guess, or None when none converges."""
        from scipy.optimize import root

        sol = root(self.residual, np.array(guess, dtype=float), args=(delta, diff),
                   method='hybr', jac=self.jacobian, options={'xtol': 1e-12, 'maxfev': 200})
        z = sol.x
        if not np.all(np.isfinite(z)) or np.max(np.abs(self.residual(z, delta, diff))) \
                > RESIDUAL_TOL:
            return None
        if abs(z[0]) >= math.pi / 2 or np.any(z[2:6] < 0.0):
            return None     # not driving forwards: not a cornering state
        eig = self.max_eig(z, delta, diff)
        return SteadyState(z, eig < STABLE_EIG, eig, z[6] + SIDE * diff)


def steering_resolution(value: float) -> float:
    """Steering resolution (rad): 0.5 % or 0.001 rad, whichever is larger."""
    return max(0.005 * abs(value), 0.001)


def torque_resolution(value: float) -> float:
    """Torque-difference resolution (N m): 0.1 % or 1e-5 N m."""
    return max(0.001 * abs(value), 1e-5)


def branch_limit(solver: SteadySolver, vary: str, upper: float, max_side_slip: float,
                 tol=steering_resolution) -> tuple[float, SteadyState, float, str, list]:
    """
    Follow the main branch from 0 in ``vary`` ('delta' or 'diff') up to ``upper``.

    Returns (last admissible value, its state, first inadmissible value (NaN:
    none), why it is not admissible, every admissible (value, state) on the way).
    """
    def at(q: float, guess: np.ndarray) -> SteadyState | None:
        return solver.solve(q, 0.0, guess) if vary == 'delta' else solver.solve(0.0, q, guess)

    def why_not(st: SteadyState | None) -> str | None:
        if st is None:
            return FOLD
        if not st.stable:
            return UNSTABLE
        if abs(st.beta) > max_side_slip:
            return SIDE_SLIP
        if math.isfinite(solver.tau_max) and np.max(np.abs(st.torques)) > solver.tau_max:
            return TORQUE_LIMIT
        return None

    good_q, good = 0.0, at(0.0, solver.initial())
    if good is None or why_not(good) is not None:
        return math.nan, good, 0.0, why_not(good) or FOLD, []
    path = [(0.0, good)]
    prev_q, prev = None, None
    h = min(0.002, upper / 20)
    bad_q, reason = math.nan, COMMAND_LIMIT if vary == 'delta' else TORQUE_LIMIT

    def predict(q: float) -> np.ndarray:
        if prev is None:
            return good.z
        return good.z + (good.z - prev.z) * (q - good_q) / (good_q - prev_q)

    def continuous(st: SteadyState, guess: np.ndarray, q: float) -> bool:
        # the corrector stays near the predictor: no jump to another branch
        step = abs(q - good_q)
        return (abs(st.beta - guess[0]) <= 0.02 + 2.0 * step
                and abs(st.yaw_rate - guess[1]) <= 0.1 + 10.0 * step)

    while good_q < upper:
        q = min(good_q + h, upper)
        guess = predict(q)
        st = at(q, guess)
        w = why_not(st)
        if w is None and not continuous(st, guess, q):
            w = FOLD
        if w is None:
            prev_q, prev, good_q, good = good_q, good, q, st
            path.append((q, st))
            h = min(2.0 * h, 0.02)
            continue
        if h > tol(good_q):
            h *= 0.5          # refine: bisection toward where it ends
            continue
        bad_q, reason = q, w
        break
    return good_q, good, bad_q, reason, path


def _zoom_max(evaluate, lo: np.ndarray, hi: np.ndarray, n: int, levels: int) -> tuple:
    """
    Maximise evaluate(points) over a box by zooming grids (all speeds at once).

    evaluate(g) takes points g (n_speeds, n_points, dim) and returns
    (n_speeds, n_points) values. Returns (best values, best points).
    """
    dim = lo.shape[1]
    for _ in range(levels):
        axes = [np.linspace(lo[:, d], hi[:, d], n, axis=1) for d in range(dim)]
        mesh = np.stack(np.meshgrid(*[np.arange(n)] * dim, indexing='ij'), -1).reshape(-1, dim)
        pts = np.stack([axes[d][:, mesh[:, d]] for d in range(dim)], axis=-1)
        val = evaluate(pts)
        best = np.argmax(val, axis=1)
        best_pt = pts[np.arange(pts.shape[0]), best]
        cell = (hi - lo) / (n - 1)
        lo = np.maximum(best_pt - cell, lo)
        hi = np.minimum(best_pt + cell, hi)
    return val[np.arange(pts.shape[0]), best], best_pt


def longitudinal_limits(params: ModelParams, speeds: np.ndarray) -> tuple:
    """Largest mean acceleration over constant torques: equal, and best front/rear."""
    veh = params.vehicle
    tau_max = veh.max_wheel_torque if math.isfinite(veh.max_wheel_torque) else \
        2.0 * params.tyre.peak_mu * max(params.front_wheel_load, params.rear_wheel_load) \
        * params.front_static_radius
    nv = speeds.size
    t0, t1 = LONG_WINDOW

    def evaluate(pts: np.ndarray) -> np.ndarray:
        n_pts = pts.shape[1]
        v = np.repeat(speeds, n_pts)
        x0 = np.stack([free_rolling_state(params, float(s)) for s in v])
        b = BatchIntegrator(params, x0)
        flat = pts.reshape(-1, pts.shape[2])
        if flat.shape[1] == 1:
            b.u[:, TAU_FL:TAU_FL + 4] = flat[:, :1]
        else:
            b.u[:, TAU_FL:TAU_FL + 2] = flat[:, :1]
            b.u[:, TAU_FL + 2:TAU_FL + 4] = flat[:, 1:2]
        b.advance(int(round(t0 / b.dt_s)))
        v0 = np.hypot(b.x[:, VX], b.x[:, VY])
        b.advance(int(round((t1 - t0) / b.dt_s)))
        v1 = np.hypot(b.x[:, VX], b.x[:, VY])
        acc = (v1 - v0) / (t1 - t0)
        acc[~np.all(np.isfinite(b.x), axis=1)] = -np.inf
        return acc.reshape(nv, n_pts)

    lo1, hi1 = np.zeros((nv, 1)), np.full((nv, 1), tau_max)
    equal, _ = _zoom_max(evaluate, lo1, hi1, 16, 4)
    lo2, hi2 = np.zeros((nv, 2)), np.full((nv, 2), tau_max)
    split, best = _zoom_max(evaluate, lo2, hi2, 7, 5)
    return equal, split, best[:, 0], best[:, 1]


def compute_limits(params: ModelParams, max_side_slip_rad: float, speeds: np.ndarray,
                   show_progress: bool = True) -> Limits:
    """All limits for one surface (params carries the surface)."""
    veh = params.vehicle
    nv = speeds.size
    d_max = veh.max_steering_angle if math.isfinite(veh.max_steering_angle) else 0.6
    tau_max = veh.max_wheel_torque if math.isfinite(veh.max_wheel_torque) else 1.0
    label = params.tyre.surface
    prog = Progress(2 * nv + 1, label) if show_progress else None
    out = {k: np.full(nv, np.nan) for k in ('steer', 'ay', 'beta', 'depart', 'r_tv')}
    steer_by, tv_by = [], []
    for i, v in enumerate(speeds):
        solver = SteadySolver(params, float(v))
        q, st, bad, why, _ = branch_limit(solver, 'delta', d_max, max_side_slip_rad)
        steer_by.append(why)
        if math.isfinite(q):
            out['steer'][i], out['beta'][i] = q, st.beta
            out['ay'][i] = v * st.yaw_rate          # steady: a_y = v r
            out['depart'][i] = bad
        if prog is not None:
            prog.step()
        # the yaw rate rises steeply toward the fold: resolve the torque difference finely
        q, st, bad, why, path = branch_limit(solver, 'diff', tau_max, max_side_slip_rad,
                                             tol=torque_resolution)
        tv_by.append(why)
        if path:
            out['r_tv'][i] = max(abs(s.yaw_rate) for _, s in path)
        if prog is not None:
            prog.step()
    equal, split, tf, tr = longitudinal_limits(params, speeds)
    if prog is not None:
        prog.step()
    return Limits(label, speeds, out['steer'], out['ay'], out['beta'], out['depart'], steer_by,
                  equal, split, tf, tr, out['r_tv'], tv_by)


def write_limits(lim: Limits, out: Path) -> tuple[Path, Path]:
    """CSV and PNG of one surface's limits."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    csv = out / f'limits_{lim.surface}.csv'
    header = ('speed,max_steering_rad,max_lateral_accel,beta_at_max_deg,'
              'max_longitudinal_accel,max_torque_only_yaw_rate,departure_steering_rad,'
              'steering_limited_by,max_longitudinal_accel_split,best_front_torque,'
              'best_rear_torque,torque_only_limited_by')
    with open(csv, 'w') as fh:
        fh.write(header + '\n')
        for i in range(lim.speed.size):
            row = [lim.speed[i], lim.max_steering[i], lim.max_lateral_accel[i],
                   math.degrees(lim.beta_at_max[i]), lim.max_longitudinal_accel[i],
                   lim.max_torque_only_yaw_rate[i], lim.departure_steering[i],
                   lim.steering_limited_by[i], lim.max_longitudinal_accel_split[i],
                   lim.best_front_torque[i], lim.best_rear_torque[i],
                   lim.torque_only_limited_by[i]]
            fh.write(','.join(x if isinstance(x, str) else f'{x:.6g}' for x in row) + '\n')
    fig, ax = plt.subplots(2, 2, figsize=(10, 7), sharex=True)
    ax[0, 0].plot(lim.speed, np.degrees(lim.max_steering), 'o-')
    ax[0, 0].set_ylabel('max steady steering (deg)')
    ax[0, 1].plot(lim.speed, lim.max_lateral_accel, 'o-')
    ax[0, 1].set_ylabel('max lateral acceleration (m/s^2)')
    ax[1, 0].plot(lim.speed, lim.max_longitudinal_accel, 'o-')
    ax[1, 0].set_ylabel('max longitudinal acceleration (m/s^2)')
    ax[1, 1].plot(lim.speed, lim.max_torque_only_yaw_rate, 'o-')
    ax[1, 1].set_ylabel('max yaw rate, delta = 0 (rad/s)')
    for a in ax.ravel():
        a.grid(True)
    for a in ax[1]:
        a.set_xlabel('speed (m/s)')
    fig.suptitle(f'Cornering limits on {lim.surface}')
    png = out / f'limits_{lim.surface}.png'
    fig.savefig(png, dpi=80)
    plt.close(fig)
    return csv, png


def run_limits(params: ModelParams, out: Path, surfaces: list[str] | None,
               max_side_slip_deg: float, max_speed: float, n_speeds: int) -> list[Path]:
    """All requested surfaces; returns the files written."""
    from ..errors import FourWDError

    if not (0.0 < max_side_slip_deg < 45.0):
        raise FourWDError(f'--max-side-slip-deg: must be in (0, 45), got {max_side_slip_deg!r}')
    if not (0.5 < max_speed <= 50.0):
        raise FourWDError(f'--max-speed: must be in (0.5, 50] m/s, got {max_speed!r}')
    out.mkdir(parents=True, exist_ok=True)
    files = []
    speeds = np.linspace(0.5, max_speed, n_speeds)
    for name in surfaces or list(SURFACES):
        lim = compute_limits(params.with_surface(name), math.radians(max_side_slip_deg), speeds)
        files.extend(write_limits(lim, out))
    return files
