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
from ..core.solver.steady import branch_limit, FOLD, SteadySolver, torque_resolution, UNSTABLE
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
    max_lateral_accel: np.ndarray       # m/s^2, the largest on the admissible branch
    beta_at_max: np.ndarray             # rad at delta*
    departure_steering: np.ndarray      # rad: the first angle past delta* (NaN: none)
    steering_limited_by: list[str]
    max_longitudinal_accel: np.ndarray  # m/s^2, equal torques
    max_longitudinal_accel_split: np.ndarray  # m/s^2, best front/rear torques
    best_front_torque: np.ndarray       # N m per front wheel at the split optimum
    best_rear_torque: np.ndarray        # N m per rear wheel
    max_torque_only_yaw_rate: np.ndarray  # rad/s
    torque_only_limited_by: list[str]
    lateral_accel_at_max_steering: np.ndarray  # m/s^2 at delta* (a ploughing branch: < max)
    max_steering_uncertain: np.ndarray   # 1: delta* ends a plateau of a_y (ill-conditioned)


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


#: Speed samples of a run for the acceleration at the row's speed: every RECORD_S from
#: LONG_WINDOW[0] (after the wheels' spin-up and the motors' lag) for RECORD_N samples.
RECORD_S, RECORD_N = 0.005, 240
#: Half-width (s) of the fit of v(t) at the crossing of the row's speed.
SLOPE_HALF_S = 0.05


def _accel_runs(params: ModelParams, v_start: np.ndarray, torques: np.ndarray,
                settle_s: float = LONG_WINDOW[0]) -> tuple:
    """
    Run every (start speed, torques) pair with constant torques.

    Returns (mean acceleration over LONG_WINDOW, m/s^2, (n,); speeds sampled every
    RECORD_S from settle_s on, m/s, (n, RECORD_N)); rows that blew up are -inf / NaN.
    """
    x0 = np.stack([free_rolling_state(params, float(s)) for s in v_start])
    b = BatchIntegrator(params, x0)
    if torques.shape[1] == 1:
        b.u[:, TAU_FL:TAU_FL + 4] = torques[:, :1]
    else:
        b.u[:, TAU_FL:TAU_FL + 2] = torques[:, :1]
        b.u[:, TAU_FL + 2:TAU_FL + 4] = torques[:, 1:2]
    t0, t1 = LONG_WINDOW
    b.advance(int(round(settle_s / b.dt_s)))
    every = int(round(RECORD_S / b.dt_s))
    rec = np.empty((x0.shape[0], RECORD_N))
    for k in range(RECORD_N):
        rec[:, k] = np.hypot(b.x[:, VX], b.x[:, VY])
        b.advance(every)
    k0, k1 = (int(round((t - settle_s) / RECORD_S)) for t in (t0, t1))
    mean = (rec[:, k1] - rec[:, k0]) / (t1 - t0)
    bad = ~np.all(np.isfinite(rec), axis=1)
    mean[bad] = -np.inf
    rec[bad] = np.nan
    return mean, rec


def _accel_at(rec: np.ndarray, speed: np.ndarray, early_ok: bool = False) -> np.ndarray:
    """
    Return dv/dt (m/s^2) where each run passes its speed after the spin-up (NaN: none).

    ``early_ok``: a run already past its speed at the first sample gives the slope there.
    """
    out = np.full(rec.shape[0], np.nan)
    half = int(round(SLOPE_HALF_S / RECORD_S))
    t = np.arange(RECORD_N) * RECORD_S
    for i in range(rec.shape[0]):
        above = np.nonzero(rec[i] >= speed[i])[0]
        if above.size == 0 or (above[0] == 0 and not early_ok):
            continue                  # never there, or there before the spin-up ended
        k = int(above[0])
        lo, hi = max(k - half, 0), min(k + half, RECORD_N - 1)
        out[i] = np.polyfit(t[lo:hi + 1], rec[i, lo:hi + 1], 1)[0]
    return out


def longitudinal_limits(params: ModelParams, speeds: np.ndarray) -> tuple:
    """
    Largest acceleration over constant torques at each speed: equal, and best front/rear.

    Measured at the row's speed: a run from a lower speed, chosen so that the car passes
    the row's speed after the wheels' spin-up and the motors' lag (LONG_WINDOW[0]),
    gives the slope of v(t) there. A mean over a window from the row's speed overstated
    the speed of a motor-limited car by 1.4-2.7 m/s (the realistic car's 5.49 m/s^2 at
    3 m/s was its value at 5.7 m/s). A car that passes the speed sooner than that even
    from rest (the lowest rows) is measured from rest as soon as its torques have built
    up (five motor time constants, at least 0.05 s): at the speed, or just above it.
    """
    settle_rest = min(max(0.05, 5.0 * params.motor.time_constant), LONG_WINDOW[0])
    veh = params.vehicle
    tau_max = veh.max_wheel_torque if math.isfinite(veh.max_wheel_torque) else \
        2.0 * params.tyre.peak_mu * max(params.front_wheel_load, params.rear_wheel_load) \
        * params.front_static_radius
    nv = speeds.size

    def evaluate(pts: np.ndarray) -> np.ndarray:
        n_pts = pts.shape[1]
        v = np.repeat(speeds, n_pts)
        flat = pts.reshape(-1, pts.shape[2])
        mean, _ = _accel_runs(params, v, flat)
        acc = np.full(v.size, np.nan)
        todo = np.isfinite(mean) & (mean > 0.0)
        for lead_s in (0.6, 1.2, 2.4):          # start earlier until the crossing is late
            if not np.any(todo):
                break
            idx = np.nonzero(todo)[0]
            start = np.maximum(v[idx] - lead_s * mean[idx], 0.0)
            _, rec = _accel_runs(params, start, flat[idx])
            got = _accel_at(rec, v[idx])
            acc[idx] = got
            done = np.isfinite(got) | (start == 0.0)
            todo[idx[done]] = False
        from_rest = ~np.isfinite(acc) & np.isfinite(mean) & (mean > 0.0)
        if np.any(from_rest):
            idx = np.nonzero(from_rest)[0]
            _, rec = _accel_runs(params, np.zeros(idx.size), flat[idx], settle_rest)
            acc[idx] = _accel_at(rec, v[idx], early_ok=True)
        acc[~np.isfinite(acc)] = mean[~np.isfinite(acc)]   # cannot accelerate: the mean
        acc[~np.isfinite(acc)] = -np.inf
        return acc.reshape(nv, n_pts)

    lo1, hi1 = np.zeros((nv, 1)), np.full((nv, 1), tau_max)
    equal, equal_torque = _zoom_max(evaluate, lo1, hi1, 16, 4)
    lo2, hi2 = np.zeros((nv, 2)), np.full((nv, 2), tau_max)
    split, best = _zoom_max(evaluate, lo2, hi2, 7, 5)
    # equal torques are one split: a grid that missed them must not report less
    worse = split < equal
    split = np.where(worse, equal, split)
    best = np.where(worse[:, None], equal_torque[:, [0, 0]], best)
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
    out = {k: np.full(nv, np.nan) for k in ('steer', 'ay', 'beta', 'depart', 'r_tv', 'ay_at')}
    uncertain = np.zeros(nv)
    steer_by, tv_by = [], []
    for i, v in enumerate(speeds):
        solver = SteadySolver(params, float(v))
        q, st, bad, why, path = branch_limit(solver, 'delta', d_max, max_side_slip_rad)
        steer_by.append(why)
        if math.isfinite(q):
            out['steer'][i], out['beta'][i] = q, st.beta
            out['ay_at'][i] = v * st.yaw_rate       # steady: a_y = v r
            out['ay'][i] = max(v * s.yaw_rate for _, s in path)
            out['depart'][i] = bad
            uncertain[i] = float(why in (FOLD, UNSTABLE) and on_a_plateau(path, v, q))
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
                  equal, split, tf, tr, out['r_tv'], tv_by, out['ay_at'], uncertain)


#: A branch whose a_y changes less than this (relative) over its last third of steering
#: ends on a plateau: there the end of the branch is decided by an eigenvalue within
#: round-off of 0 (ice with the CoG rearwards: 0.011 rad here against 0.0186 from a
#: steady-state continuation, both at a_y = mu g), and ``max_steering_uncertain`` says so.
PLATEAU = 0.005


def on_a_plateau(path: list, speed: float, q_end: float) -> bool:
    """Whether a_y is flat (within PLATEAU) over the steering [2/3 q_end, q_end]."""
    ay = [speed * s.yaw_rate for q, s in path if q >= 2.0 * q_end / 3.0]
    return len(ay) >= 2 and max(ay) - min(ay) <= PLATEAU * abs(max(ay))


#: The CSV's columns, in order (new ones are appended: scripts read them by position too).
LIMITS_COLUMNS = ('speed', 'max_steering_rad', 'max_lateral_accel', 'beta_at_max_deg',
                  'max_longitudinal_accel', 'max_torque_only_yaw_rate', 'departure_steering_rad',
                  'steering_limited_by', 'max_longitudinal_accel_split', 'best_front_torque',
                  'best_rear_torque', 'torque_only_limited_by', 'lateral_accel_at_max_steering',
                  'max_steering_uncertain')


def limits_rows(lim: Limits) -> list[dict]:
    """Return one row per speed, keyed by :data:`LIMITS_COLUMNS` (text, int or float)."""
    rows = []
    for i in range(lim.speed.size):
        values = [float(lim.speed[i]), float(lim.max_steering[i]),
                  float(lim.max_lateral_accel[i]), math.degrees(lim.beta_at_max[i]),
                  float(lim.max_longitudinal_accel[i]), float(lim.max_torque_only_yaw_rate[i]),
                  float(lim.departure_steering[i]), lim.steering_limited_by[i],
                  float(lim.max_longitudinal_accel_split[i]), float(lim.best_front_torque[i]),
                  float(lim.best_rear_torque[i]), lim.torque_only_limited_by[i],
                  float(lim.lateral_accel_at_max_steering[i]),
                  int(lim.max_steering_uncertain[i])]
        rows.append(dict(zip(LIMITS_COLUMNS, values)))
    return rows


def write_limits(lim: Limits, out: Path) -> tuple[Path, Path]:
    """CSV and PNG of one surface's limits."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    csv = out / f'limits_{lim.surface}.csv'
    with open(csv, 'w') as fh:
        fh.write(','.join(LIMITS_COLUMNS) + '\n')
        for row in limits_rows(lim):
            fh.write(','.join(x if isinstance(x, str) else str(x) if isinstance(x, int)
                              else f'{x:.6g}' for x in row.values()) + '\n')
    fig, ax = plt.subplots(2, 2, figsize=(10, 7), sharex=True)
    ax[0, 0].plot(lim.speed, np.degrees(lim.max_steering), 'o-')
    unsure = lim.max_steering_uncertain > 0
    if np.any(unsure):
        ax[0, 0].plot(lim.speed[unsure], np.degrees(lim.max_steering[unsure]), 'rx', ms=10,
                      label='uncertain (a_y plateau)')
        ax[0, 0].legend()
    ax[0, 0].set_ylabel('max steady steering (deg)')
    ax[0, 1].plot(lim.speed, lim.max_lateral_accel, 'o-', label='largest on the branch')
    ax[0, 1].plot(lim.speed, lim.lateral_accel_at_max_steering, 's--', mfc='none',
                  label='at the largest steering')
    ax[0, 1].legend()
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
    if surfaces is None and params.tyre.surface == 'custom':
        # the file's own tyre curve (tyre.c1..c3): that car, not the seven Table 2 roads
        lim = compute_limits(params, math.radians(max_side_slip_deg), speeds)
        return list(write_limits(lim, out))
    for name in surfaces or list(SURFACES):
        lim = compute_limits(params.with_surface(name), math.radians(max_side_slip_deg), speeds)
        files.extend(write_limits(lim, out))
    return files
