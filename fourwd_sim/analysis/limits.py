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

from ..core.model.vehicle import free_rolling_state, TAU_FL, VX, VY
from ..core.solver.integrator import BatchIntegrator
from ..core.solver.steady import branch_limit, SteadySolver, torque_resolution
from ..params.model_params import ModelParams
from ..params.surfaces import SURFACES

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
