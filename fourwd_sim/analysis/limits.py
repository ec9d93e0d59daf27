"""
``fourwd-sim limits``: the report's research questions on the nonlinear model.

For each surface and speed (batch simulator, steady states reached from a
step input with the speed held by a simple torque law):

* the largest steady steering angle, and its lateral acceleration, with
  |beta| <= the side-slip limit (question 1);
* the largest longitudinal acceleration (equal torques, traction-limited);
* the largest yaw rate with delta = 0 from left/right torque differences under
  the torque limits (question 2).
"""
from __future__ import annotations

from dataclasses import dataclass
import math
from pathlib import Path
import sys

import numpy as np

from ..core.integrator import BatchIntegrator
from ..core.params import ModelParams, SURFACES
from ..core.vehicle import f, free_rolling_state, STEERING, TAU_FL, VX, VY, YAW_RATE

CHUNK_STEPS = 10        # torque law update every 10 ms
SETTLE_S = 3.0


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
    """Per speed, the three limits (NaN where nothing met the constraints)."""

    surface: str
    speed: np.ndarray
    max_steering: np.ndarray          # rad
    max_lateral_accel: np.ndarray     # m/s^2
    beta_at_max: np.ndarray           # rad
    max_longitudinal_accel: np.ndarray  # m/s^2
    max_torque_only_yaw_rate: np.ndarray  # rad/s


def _hold_speed(b: BatchIntegrator, v_target: np.ndarray, base: np.ndarray, tau_max: float,
                radius: float, mass: float) -> np.ndarray:
    """Equal drive torque that holds each car's speed (P law on the force)."""
    v = np.hypot(b.x[:, VX], b.x[:, VY])
    force = base + 20.0 * mass * (v_target - v)
    return np.clip(force * radius / 4.0, -tau_max, tau_max)


def _run_steady(params: ModelParams, v: np.ndarray, steer: np.ndarray, diff: np.ndarray,
                progress: Progress | None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """
    Run cars held at speed v with a steering angle and a torque difference.

    Returns the late max |beta|, the final acceleration normal to the path
    and a steady flag per car.
    """
    x0 = np.stack([free_rolling_state(params, float(s)) for s in v])
    b = BatchIntegrator(params, x0)
    b.u[:, STEERING] = steer
    veh = params.vehicle
    tau_max = veh.max_wheel_torque if math.isfinite(veh.max_wheel_torque) else 1e3
    radius = 0.5 * (params.front_static_radius + params.rear_static_radius)
    roll = veh.rolling_resistance * veh.mass * veh.gravity
    n_chunks = int(SETTLE_S / (CHUNK_STEPS * b.dt_s))
    beta_hist = np.zeros((n_chunks, v.size))
    r_hist = np.zeros((n_chunks, v.size))
    side = np.array([-1.0, 1.0, -1.0, 1.0])
    for k in range(n_chunks):
        tau0 = _hold_speed(b, v, roll, tau_max, radius, veh.mass)
        b.u[:, TAU_FL:TAU_FL + 4] = np.clip(tau0[:, None] + diff[:, None] * side, -tau_max,
                                            tau_max)
        b.advance(CHUNK_STEPS)
        beta_hist[k] = np.arctan2(b.x[:, VY], b.x[:, VX])
        r_hist[k] = b.x[:, YAW_RATE]
        if progress is not None and k % 10 == 0:
            progress.step(10 if k + 10 <= n_chunks else n_chunks - k)
    last = slice(int(0.66 * n_chunks), None)
    r_end = r_hist[-1]
    r_mid = r_hist[int(0.66 * n_chunks)]
    finite = np.all(np.isfinite(b.x), axis=1)
    steady = finite & (np.abs(r_end - r_mid) < 0.03 * np.abs(r_end) + 0.01) & (
        np.abs(np.hypot(b.x[:, VX], b.x[:, VY]) - v) < 0.1 * v)
    beta_max = np.max(np.abs(beta_hist[last]), axis=0)
    # acceleration normal to the velocity, from the model's own derivative
    a_n = np.zeros(v.size)
    for i in range(v.size):
        xd = f(0.0, b.x[i], b.u[i], params)
        ax = xd[VX] - b.x[i, YAW_RATE] * b.x[i, VY]
        ay = xd[VY] + b.x[i, YAW_RATE] * b.x[i, VX]
        speed = max(math.hypot(b.x[i, VX], b.x[i, VY]), 1e-9)
        a_n[i] = (b.x[i, VX] * ay - b.x[i, VY] * ax) / speed
    return beta_max, a_n, steady


def compute_limits(params: ModelParams, max_side_slip_rad: float, speeds: np.ndarray,
                   n_steer: int = 24, n_torque: int = 12, show_progress: bool = True) -> Limits:
    """All three limits for one surface (params carries the surface)."""
    veh = params.vehicle
    nv = speeds.size
    d_max = veh.max_steering_angle if math.isfinite(veh.max_steering_angle) else 0.5
    steers = np.linspace(d_max / n_steer, d_max, n_steer)
    tau_max = veh.max_wheel_torque if math.isfinite(veh.max_wheel_torque) else 1.0
    # torque differences up to what a wheel can transmit (beyond that it spins)
    d_lim = min(tau_max, params.tyre.peak_mu * min(params.front_wheel_load,
                                                   params.rear_wheel_load)
                * params.front_static_radius)
    diffs = np.linspace(d_lim / n_torque, d_lim, n_torque)
    label = params.tyre.surface
    chunks = int(SETTLE_S / (CHUNK_STEPS * 1e-3))
    prog = Progress(2 * chunks + 1, label) if show_progress else None

    # question 1: steering sweep, speed held
    vv, dd = np.meshgrid(speeds, steers, indexing='ij')
    beta_max, ay_end, steady = _run_steady(params, vv.ravel(), dd.ravel(), np.zeros(vv.size),
                                           prog)
    ok = (steady & (beta_max <= max_side_slip_rad)).reshape(nv, n_steer)
    ay_grid = ay_end.reshape(nv, n_steer)
    b_grid = beta_max.reshape(nv, n_steer)
    max_steer = np.full(nv, np.nan)
    max_ay = np.full(nv, np.nan)
    beta_at = np.full(nv, np.nan)
    for i in range(nv):
        idx = np.nonzero(ok[i])[0]
        if idx.size:
            j = idx.max()
            max_steer[i], beta_at[i] = steers[j], b_grid[i, j]
            # the largest lateral acceleration among the admissible angles
            max_ay[i] = float(np.max(np.abs(ay_grid[i, idx])))

    # question 2: torque difference, delta = 0, speed held
    vv, tt = np.meshgrid(speeds, diffs, indexing='ij')
    beta_max, ay_end, steady = _run_steady(params, vv.ravel(), np.zeros(vv.size), tt.ravel(),
                                           prog)
    ok = (steady & (beta_max <= max_side_slip_rad)).reshape(nv, n_torque)
    v_end = vv.ravel()   # held within 10 %; r = a_y / v
    r_grid = np.abs((ay_end / v_end).reshape(nv, n_torque))
    max_r_tv = np.array([float(np.max(r_grid[i][ok[i]])) if ok[i].any() else np.nan
                         for i in range(nv)])

    # longitudinal: equal torques, mean acceleration over 0.2-0.5 s
    taus = np.linspace(tau_max / n_torque, tau_max, n_torque)
    vv, tt = np.meshgrid(speeds, taus, indexing='ij')
    x0 = np.stack([free_rolling_state(params, float(s)) for s in vv.ravel()])
    b = BatchIntegrator(params, x0)
    b.u[:, TAU_FL:TAU_FL + 4] = tt.ravel()[:, None]
    b.advance(200)
    v1 = np.hypot(b.x[:, VX], b.x[:, VY])
    b.advance(300)
    v2 = np.hypot(b.x[:, VX], b.x[:, VY])
    acc = ((v2 - v1) / 0.3).reshape(nv, n_torque)
    max_ax = np.max(acc, axis=1)
    if prog is not None:
        prog.step(1)
    return Limits(label, speeds, max_steer, max_ay, beta_at, max_ax, max_r_tv)


def write_limits(lim: Limits, out: Path) -> tuple[Path, Path]:
    """CSV and PNG of one surface's limits."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    csv = out / f'limits_{lim.surface}.csv'
    cols = np.column_stack([lim.speed, lim.max_steering, lim.max_lateral_accel,
                            np.degrees(lim.beta_at_max), lim.max_longitudinal_accel,
                            lim.max_torque_only_yaw_rate])
    np.savetxt(csv, cols, delimiter=',', fmt='%.6g', comments='',
               header='speed,max_steering_rad,max_lateral_accel,beta_at_max_deg,'
                      'max_longitudinal_accel,max_torque_only_yaw_rate')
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
    from ..core.errors import FourWDError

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
