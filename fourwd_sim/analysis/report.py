"""``fourwd-sim analyze BAG --out DIR``: plots and a report.md from a run's bag."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from .series import bag_params, load_series, RunSeries
from ..core.model.vehicle import D_ALPHA, D_FX, D_FY, D_FZ, D_SLIP
from ..params.surfaces import SURFACES


#: Steadiness: the slope of a local straight-line fit over STEADY_WINDOW_S (s) below a
#: base tolerance, or below STEADY_NOISE_FACTOR times the slope the measured noise alone
#: gives, whichever is larger (m/s^2 for speed, rad/s^2 for yaw rate, rad/s for steering).
STEADY_WINDOW_S = 0.25
STEADY_BASE = {'v': 0.05, 'r': 0.05, 'delta': 1e-3}
STEADY_NOISE_FACTOR = 4.0


def white_noise_sd(y: np.ndarray) -> float:
    """
    Return the standard deviation of the white noise on a sampled signal.

    From its second differences (a smooth signal's cancel, white noise's have 6 sigma^2),
    robustly (the median absolute deviation): a step or two in the signal does not count.
    """
    d2 = np.diff(np.asarray(y, dtype=float), 2)
    if d2.size < 3:
        return 0.0
    return float(1.4826 * np.median(np.abs(d2 - np.median(d2))) / math.sqrt(6.0))


def local_slope(t: np.ndarray, y: np.ndarray, window_s: float = STEADY_WINDOW_S) -> \
        tuple[np.ndarray, float]:
    """
    Return the slope of a straight line fitted over ``window_s`` around each sample.

    And the slope's standard deviation that white noise of the measured level gives
    (samples taken as evenly spaced at the median interval, as the bags' are).
    """
    from scipy.signal import savgol_filter

    dt = float(np.median(np.diff(t)))
    k = max(5, int(round(window_s / dt)) | 1)
    if y.size < k:
        return np.full(y.size, np.inf), 0.0
    slope = savgol_filter(y, k, 1, deriv=1, delta=dt, mode='interp')
    # a least-squares line through k points spaced dt: var(slope) = sigma^2 / sum (t - t_mean)^2
    spread = dt * math.sqrt(k * (k * k - 1) / 12.0)
    return slope, white_noise_sd(y) / spread


def true_runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """Return the runs of True in a boolean array as half-open index ranges [i, j)."""
    edges = np.diff(np.concatenate([[0], np.asarray(mask, dtype=np.int8), [0]]))
    return list(zip(np.flatnonzero(edges == 1).tolist(), np.flatnonzero(edges == -1).tolist()))


def steady_segments(s: RunSeries, min_duration_s: float = 1.0) -> list[dict]:
    """
    Segments with (nearly) constant speed, yaw rate and steering.

    Steadiness is judged on the slopes of local straight-line fits (see
    :data:`STEADY_BASE`), against the noise each signal carries, so sensor noise or a
    dithered torque do not break a steady corner into nothing. Returns one row per
    segment in the form of the report's Tables 3-5: v (m/s), delta, beta (deg), r
    (rad/s), alpha_f, alpha_r (deg); where the run has them, also the mean yaw
    acceleration ``r_dot`` (rad/s^2) and the mean wheel torques ``torque`` ([FL, FR,
    RL, RR] N m).
    """
    if s.t_odom.size < 10 or s.t_joint.size < 10:
        return []
    steer = np.interp(s.t_odom, s.t_joint, s.steering)
    calm = s.v > 0.3
    for name, y in (('v', s.v), ('r', s.yaw_rate), ('delta', steer)):
        slope, noise = local_slope(s.t_odom, y)
        calm &= np.abs(slope) < max(STEADY_BASE[name], STEADY_NOISE_FACTOR * noise)
    rows = []
    for i, j in true_runs(calm):
        if s.t_odom[j - 1] - s.t_odom[i] >= min_duration_s:
            sel = slice(i + (j - i) // 4, j)        # skip the settling part
            row = {'v': float(np.mean(s.v[sel])),
                   'delta_deg': math.degrees(float(np.mean(steer[sel]))),
                   'beta_deg': math.degrees(float(np.mean(s.beta[sel]))),
                   'r': float(np.mean(s.yaw_rate[sel])),
                   't0': float(s.t_odom[i]), 't1': float(s.t_odom[j - 1])}
            t_a, t_b = float(s.t_odom[sel][0]), float(s.t_odom[sel][-1])
            if t_b > t_a:
                row['r_dot'] = float(np.polyfit(s.t_odom[sel], s.yaw_rate[sel], 1)[0])
            # torque[k] acts over [t_joint[k-1], t_joint[k]]: the intervals inside
            m = (s.t_joint > t_a) & (s.t_joint <= t_b)
            if m.any() and s.torque.shape[0] == s.t_joint.size:
                row['torque'] = [float(q) for q in np.mean(s.torque[m], axis=0)]
            if s.t_tyre.size:
                m = (s.t_tyre >= s.t_odom[sel][0]) & (s.t_tyre <= s.t_odom[sel][-1])
                if m.any():
                    row['alpha_f_deg'] = math.degrees(float(np.mean(s.tyre[m, :2, D_ALPHA])))
                    row['alpha_r_deg'] = math.degrees(float(np.mean(s.tyre[m, 2:, D_ALPHA])))
            rows.append(row)
    return rows


def tracking_metrics(s: RunSeries) -> dict[str, float]:
    """RMS and max of v, beta, r errors against the reference (odometry times)."""
    if s.t_ref.size < 2:
        return {}
    lo, hi = s.t_ref[0], s.t_ref[-1]
    m = (s.t_odom >= lo) & (s.t_odom <= hi)
    out = {}
    for name, ref, act in (('v', s.v_ref, s.v), ('beta', s.beta_ref, s.beta),
                           ('r', s.r_ref, s.yaw_rate)):
        e = np.interp(s.t_odom[m], s.t_ref, ref) - act[m]
        out[f'{name}_rms'] = float(np.sqrt(np.mean(e ** 2))) if e.size else float('nan')
        out[f'{name}_max'] = float(np.max(np.abs(e))) if e.size else float('nan')
    return out


def _plots(s: RunSeries, out: Path) -> list[tuple[str, str]]:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    figs = []
    fig, ax = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
    ax[0].plot(s.t_odom, s.v, label='v')
    ax[1].plot(s.t_odom, np.degrees(s.beta), label='beta')
    ax[2].plot(s.t_odom, s.yaw_rate, label='r')
    if s.t_ref.size:
        ax[0].plot(s.t_ref, s.v_ref, '--', label='v_r')
        ax[1].plot(s.t_ref, np.degrees(s.beta_ref), '--', label='beta_r')
        ax[2].plot(s.t_ref, s.r_ref, '--', label='r_r')
    for a, lab in zip(ax, ('speed (m/s)', 'side slip (deg)', 'yaw rate (rad/s)')):
        a.set_ylabel(lab)
        a.grid(True)
        a.legend(loc='best')
    ax[-1].set_xlabel('time (s)')
    fig.suptitle('State against the reference')
    figs.append(('tracking.png', 'Speed, side slip and yaw rate against the reference'))
    fig.savefig(out / figs[-1][0], dpi=90)
    plt.close(fig)

    fig, ax = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    if s.t_joint.size:
        ax[0].plot(s.t_joint, s.steering)
        for i, w in enumerate(('FL', 'FR', 'RL', 'RR')):
            ax[1].plot(s.t_joint, s.torque[:, i], label=w)
    ax[0].set_ylabel('steering (rad)')
    ax[1].set_ylabel('wheel torque (N m)')
    ax[1].set_xlabel('time (s)')
    ax[1].legend(loc='best')
    for a in ax:
        a.grid(True)
    figs.append(('inputs.png', 'Steering angle and the four wheel torques'))
    fig.savefig(out / figs[-1][0], dpi=90)
    plt.close(fig)

    fig, ax = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    if s.t_tyre.size:
        for i, w in enumerate(('FL', 'FR', 'RL', 'RR')):
            ax[0].plot(s.t_tyre, s.tyre[:, i, D_SLIP], label=w)
            fz = np.maximum(s.tyre[:, i, D_FZ], 1e-9)
            ax[1].plot(s.t_tyre, np.hypot(s.tyre[:, i, D_FX], s.tyre[:, i, D_FY]) / fz, label=w)
    ax[0].set_ylabel('resultant slip s')
    ax[1].set_ylabel('friction used |F|/Fz')
    ax[1].set_xlabel('time (s)')
    for a in ax:
        a.grid(True)
        a.legend(loc='best')
    figs.append(('tyres.png', 'Wheel slips and friction use per wheel'))
    fig.savefig(out / figs[-1][0], dpi=90)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(7, 7))
    ax.plot(s.x, s.y)
    ax.plot(s.x[:1], s.y[:1], 'go', label='start')
    ax.plot(s.x[-1:], s.y[-1:], 'rs', label='end')
    ax.set_aspect('equal', adjustable='datalim')
    ax.set_xlabel('x (m)')
    ax.set_ylabel('y (m)')
    ax.grid(True)
    ax.legend()
    figs.append(('path.png', 'Path of the centre of gravity in odom'))
    fig.savefig(out / figs[-1][0], dpi=90)
    plt.close(fig)
    return figs


def write_report(bag: str | Path, out: str | Path) -> Path:
    """Write PNG plots and report.md for a bag; returns the report's path."""
    s = load_series(bag)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    figs = _plots(s, out)
    lines = ['# fourwd_sim run report', '', f'Bag: `{bag}`', '',
             f'- duration {s.t_odom[-1] - s.t_odom[0]:.2f} s, {s.t_odom.size} odometry messages',
             f'- distance {float(np.sum(np.hypot(np.diff(s.x), np.diff(s.y)))):.2f} m, '
             f'max speed {float(s.v.max()):.3f} m/s, '
             f'max |r| {float(np.abs(s.yaw_rate).max()):.3f} rad/s',
             '']
    car = bag_params(bag)
    if car is not None:
        v = car.vehicle
        lines += [f'Car (recorded in the bag): mass {v.mass:g} kg, l_f {v.cog_to_front_axle:g} m, '
                  f'l_r {v.cog_to_rear_axle:g} m, track {v.track_width:g} m, surface '
                  f'{car.tyre.surface}, C_f {car.front_axle_cornering_stiffness:.1f} N/rad, '
                  f'C_r {car.rear_axle_cornering_stiffness:.1f} N/rad.', '']
    met = tracking_metrics(s)
    lines += ['## Tracking', '']
    if met:
        lines += ['| quantity | RMS error | max error |', '| --- | --- | --- |',
                  f"| speed (m/s) | {met['v_rms']:.4f} | {met['v_max']:.4f} |",
                  f"| side slip (deg) | {math.degrees(met['beta_rms']):.4f} | "
                  f"{math.degrees(met['beta_max']):.4f} |",
                  f"| yaw rate (rad/s) | {met['r_rms']:.4f} | {met['r_max']:.4f} |", '']
    else:
        lines += ['No reference in this bag.', '']
    if s.t_tyre.size:
        peak = max(t.peak_mu for t in SURFACES.values())
        used = np.hypot(s.tyre[:, :, D_FX], s.tyre[:, :, D_FY]) / np.maximum(
            s.tyre[:, :, D_FZ], 1e-9)
        lines += ['Max friction used per wheel (FL, FR, RL, RR): '
                  + ', '.join(f'{u:.3f}' for u in used.max(axis=0))
                  + f' (the highest peak of any surface is {peak:.3f}).', '']
    rows = steady_segments(s)
    lines += ["## Steady-state segments (as the report's Tables 3-5)", '']
    if rows:
        lines += ['| v (m/s) | delta (deg) | beta (deg) | r (rad/s) | alpha_f (deg) | '
                  'alpha_r (deg) | from-to (s) |', '| --- | --- | --- | --- | --- | --- | --- |']
        for r in rows:
            lines.append(f"| {r['v']:.3f} | {r['delta_deg']:.3f} | {r['beta_deg']:.4f} | "
                         f"{r['r']:.4f} | {r.get('alpha_f_deg', float('nan')):.4f} | "
                         f"{r.get('alpha_r_deg', float('nan')):.4f} | "
                         f"{r['t0']:.1f}-{r['t1']:.1f} |")
    else:
        lines.append('No steady-state segment of at least 1 s.')
    lines += ['', '## Plots', '']
    for name, caption in figs:
        lines += [f'### {caption}', '', f'![{caption}]({name})', '']
    path = out / 'report.md'
    path.write_text('\n'.join(lines))
    return path
