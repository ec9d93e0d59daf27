"""
``fourwd-sim maneuver``: the standard vehicle-dynamics procedures on the model car.

Dynamic similarity (Froude): lambda = L / 2.7 m (the car's wheelbase over a full-size
one); lengths scale by lambda, times and speeds by sqrt(lambda), accelerations by 1.
Every full-size number of a standard is scaled unless ``--no-scaling``.

This version has ISO 7401's step steer, open loop, offline. The other procedures
(``slowly-increasing-steer``, ``swept-sine``, ``sine-with-dwell``,
``double-lane-change``), ``--loop closed`` and ``--ros`` are refused naming what is missing.
"""
from __future__ import annotations

from dataclasses import dataclass, replace
import json
import math
from pathlib import Path

import numpy as np

from ..core.loop.scenario import CSV_HEADER, parse_scenario, simulate, trajectory_table
from ..core.model.vehicle import f as model_f, VX, VY, YAW_RATE
from ..core.solver.steady import branch_limit, SteadySolver
from ..errors import FourWDError
from ..params.model_params import ModelParams

#: The full-size wheelbase the car is scaled against, m.
FULL_SIZE_WHEELBASE_M = 2.7
NAMES = ('slowly-increasing-steer', 'step-steer', 'swept-sine', 'sine-with-dwell',
         'double-lane-change')
BUILT = ('step-steer',)
FULL_SIZE_SPEED_M_S = 80.0 / 3.6
#: ISO 7401 step: the steady lateral acceleration aimed at (full size and model alike:
#: accelerations do not scale), and the steering's rise time at full size.
STEP_AY_M_S2 = 4.0
STEP_RISE_S = 0.15
#: The step's timeline at full size (s): straight before it, the response after it.
STEP_START_S, STEP_AFTER_S = 1.0, 4.0
#: The steady state: the last STEADY_S (full size) of the run.
STEADY_S = 1.0


#: The scalar values of the step steer, in the order a study's columns take them.
STEP_KEYS = ('yaw_rate_steady_gain_1_s', 'yaw_rate_response_time_s',
             'yaw_rate_peak_response_time_s', 'yaw_rate_overshoot',
             'lateral_acceleration_response_time_s', 'steady_yaw_rate_rad_s',
             'steady_lateral_acceleration_m_s2', 'steering_amplitude_rad')


class ManeuverError(FourWDError):
    """A procedure or one of its options is refused; the message names it."""


@dataclass(frozen=True)
class Scale:
    """Froude scaling of one car: factors from full size to model scale."""

    length: float
    time: float
    speed: float

    @classmethod
    def of(cls, params: ModelParams, scaled: bool = True) -> 'Scale':
        """Return the car's scale (1, 1, 1 with ``scaled`` false)."""
        if not scaled:
            return cls(1.0, 1.0, 1.0)
        lam = params.vehicle.wheelbase / FULL_SIZE_WHEELBASE_M
        return cls(lam, math.sqrt(lam), math.sqrt(lam))


@dataclass(frozen=True)
class Run:
    """A procedure's result: its trajectory table (CSV columns), metrics, plot series."""

    name: str
    table: np.ndarray
    header: str
    metrics: dict


def steady_steering_for(params: ModelParams, speed: float, ay: float) -> float:
    """
    Return the steering (rad) whose steady state at held speed has lateral acceleration ay.

    On the nonlinear model (the steady solver of ``limits``): along the main branch to the
    first state at ``ay``, then bisection. :class:`ManeuverError` if the branch ends first.
    """
    solver = SteadySolver(params, speed)
    d_max = params.vehicle.max_steering_angle if math.isfinite(
        params.vehicle.max_steering_angle) else 0.6
    _, _, _, _, path = branch_limit(solver, 'delta', d_max, math.pi / 4)
    for (q0, s0), (q1, s1) in zip(path, path[1:]):
        a0, a1 = speed * s0.yaw_rate, speed * s1.yaw_rate
        if a0 <= ay <= a1:
            lo, hi, guess = q0, q1, s0.z
            for _ in range(60):
                mid = 0.5 * (lo + hi)
                st = solver.solve(mid, 0.0, guess)
                if st is None:
                    break
                guess = st.z
                if speed * st.yaw_rate < ay:
                    lo = mid
                else:
                    hi = mid
                if hi - lo < 1e-9:
                    break
            return 0.5 * (lo + hi)
    best = max(speed * s.yaw_rate for _, s in path) if path else 0.0
    raise ManeuverError(f'the car has no steady state at a_y = {ay:g} m/s^2 at {speed:g} m/s '
                        f'on {params.tyre.surface} (at most {best:.3g})')


def body_accelerations(x: np.ndarray, u: np.ndarray,
                       params: ModelParams) -> tuple[np.ndarray, np.ndarray]:
    """
    Return a_x, a_y (m/s^2, body frame, as an IMU measures them) at every sample.

    x (n, NX) states, u (n, NU) the inputs the car sees. a_x = dv_x/dt - r v_y,
    a_y = dv_y/dt + r v_x, with dv/dt from the model itself (exact, not a difference).
    """
    ax, ay = np.empty(len(x)), np.empty(len(x))
    for i in range(len(x)):
        xd = model_f(0.0, x[i], u[i], params)
        ax[i] = xd[VX] - x[i, YAW_RATE] * x[i, VY]
        ay[i] = xd[VY] + x[i, YAW_RATE] * x[i, VX]
    return ax, ay


def step_metrics(t: np.ndarray, steering: np.ndarray, r: np.ndarray, ay: np.ndarray,
                 steady_from_s: float) -> dict:
    """
    ISO 7401 step-steer values from a run (SI; times from 50 % of the steering step).

    The steady values are the means from ``steady_from_s`` on.
    """
    d_ss = float(np.mean(steering[t >= steady_from_s]))
    r_ss = float(np.mean(r[t >= steady_from_s]))
    ay_ss = float(np.mean(ay[t >= steady_from_s]))
    t50 = float(t[np.nonzero(np.abs(steering) >= 0.5 * abs(d_ss))[0][0]])

    def first(series: np.ndarray, level: float) -> float | None:
        hit = np.nonzero((t >= t50) & (np.abs(series) >= abs(level)))[0]
        return float(t[hit[0]]) - t50 if hit.size else None

    after = t >= t50
    k_peak = int(np.argmax(np.abs(r) * after))
    return {'yaw_rate_steady_gain_1_s': r_ss / d_ss,
            'yaw_rate_response_time_s': first(r, 0.9 * r_ss),
            'yaw_rate_peak_response_time_s': float(t[k_peak]) - t50,
            'yaw_rate_overshoot': abs(float(r[k_peak])) / abs(r_ss) - 1.0,
            'lateral_acceleration_response_time_s': first(ay, 0.9 * ay_ss),
            'steady_yaw_rate_rad_s': r_ss, 'steady_lateral_acceleration_m_s2': ay_ss,
            'steering_amplitude_rad': d_ss}


def step_steer(params: ModelParams, speed: float, scale: Scale,
               amplitude: float | None = None, factor: float | None = None) -> Run:
    """ISO 7401 step steer, open loop: torques held at their pre-steer (speed-holding) value."""
    veh = params.vehicle
    ay_target = min(STEP_AY_M_S2, 0.5 * params.tyre.peak_mu * veh.gravity)
    delta = amplitude if amplitude is not None else steady_steering_for(params, speed,
                                                                        ay_target)
    if factor is not None:
        delta *= factor
    if math.isfinite(veh.max_steering_angle) and abs(delta) > veh.max_steering_angle:
        raise ManeuverError(f'--amplitude: {delta:g} rad is beyond vehicle.max_steering_angle '
                            f'({veh.max_steering_angle:g})')
    t0, rise = STEP_START_S * scale.time, STEP_RISE_S * scale.time
    duration = t0 + STEP_AFTER_S * scale.time
    tau0 = veh.rolling_resistance * veh.mass * veh.gravity * params.front_static_radius / 4
    inputs = [{'t': 0.0, 'steering': 0.0, 'torques': [tau0] * 4}]
    n_ramp = max(int(round(rise / 1e-3)), 1)
    for k in range(1, n_ramp + 1):
        inputs.append({'t': round(t0 + k * 1e-3, 9), 'steering': delta * k / n_ramp})
    sc = parse_scenario({'initial_speed': speed, 'duration': duration, 'output_rate': 1000.0,
                         'inputs': inputs}, 'step-steer')
    tr = simulate(params, sc)
    table = trajectory_table(tr)
    ax, ay = body_accelerations(tr.x, tr.u, params)
    cols = CSV_HEADER.split(',')
    t = table[:, 0]
    steering = table[:, cols.index('steering_cmd')]
    metrics = step_metrics(t, steering, table[:, cols.index('yaw_rate')], ay,
                           duration - STEADY_S * scale.time)
    full = np.column_stack([table, ax, ay])
    return Run('step-steer', full, CSV_HEADER + ',ax,ay', metrics)


def check_options(params: ModelParams, name: str, speed: float | None, loop: str,
                  ros: bool, amplitude: float | None, factor: float | None,
                  scale: Scale) -> float:
    """Refuse what this version cannot run or the car cannot do; return the speed (m/s)."""
    if name not in NAMES:
        raise ManeuverError(f"unknown maneuver {name!r}; known: {', '.join(NAMES)}")
    if name not in BUILT:
        raise ManeuverError(f'{name}: not in this version yet (it has: {", ".join(BUILT)})')
    if amplitude is not None and factor is not None:
        raise ManeuverError('--amplitude and --amplitude-factor: give one of them')
    if ros and loop == 'open':
        raise ManeuverError('--ros runs the loop through the nodes: it needs --loop closed')
    if loop != 'open' or ros:
        raise ManeuverError('--loop closed and --ros: not in this version yet (open loop, '
                            'offline only)')
    v = FULL_SIZE_SPEED_M_S * scale.speed if speed is None else speed
    if not (math.isfinite(v) and 0.0 < v <= params.reference.max_speed):
        raise ManeuverError(f'--speed: {v:g} m/s is outside (0, reference.max_speed = '
                            f'{params.reference.max_speed:g}]')
    return v


def run_maneuver(params: ModelParams, name: str, out: Path, speed: float | None = None,
                 amplitude: float | None = None, factor: float | None = None,
                 loop: str = 'open', surface: str | None = None, scaled: bool = True,
                 ros: bool = False) -> Run:
    """Run one procedure; write trajectory.csv, metrics.json and report.md into ``out``."""
    if surface is not None:
        params = params.with_surface(surface)
    scale = Scale.of(params, scaled)
    v = check_options(params, name, speed, loop, ros, amplitude, factor, scale)
    run = step_steer(params, v, scale, amplitude, factor)
    out.mkdir(parents=True, exist_ok=True)
    np.savetxt(out / 'trajectory.csv', run.table, delimiter=',', header=run.header,
               comments='', fmt='%.10g')
    metrics = {'maneuver': name, 'speed_m_s': v, 'loop': loop,
               'scale': {'length': scale.length, 'time': scale.time, 'speed': scale.speed},
               **run.metrics}
    (out / 'metrics.json').write_text(json.dumps(metrics, indent=2) + '\n')
    _report(run, metrics, out)
    return replace(run, metrics=metrics)


def _report(run: Run, metrics: dict, out: Path) -> None:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    cols = run.header.split(',')
    t = run.table[:, 0]
    t50 = t[np.nonzero(np.abs(run.table[:, cols.index('steering_cmd')])
                       >= 0.5 * abs(metrics['steering_amplitude_rad']))[0][0]]
    fig, axs = plt.subplots(3, 1, sharex=True, figsize=(8, 7))
    axs[0].plot(t, run.table[:, cols.index('steering_cmd')], label='command')
    axs[0].plot(t, run.table[:, cols.index('steering')], '--', label='achieved')
    axs[0].axvline(t50, color='grey', lw=0.8)
    axs[0].set_ylabel('steering (rad)')
    axs[0].legend()
    r = run.table[:, cols.index('yaw_rate')]
    axs[1].plot(t, r)
    axs[1].axhline(metrics['steady_yaw_rate_rad_s'], color='grey', lw=0.8, ls=':')
    marks = (('yaw_rate_response_time_s', 'go'), ('yaw_rate_peak_response_time_s', 'r^'))
    for key, style in marks:
        if metrics[key] is not None:
            k = int(np.argmin(np.abs(t - (t50 + metrics[key]))))
            axs[1].plot(t[k], r[k], style, label=key)
    axs[1].legend(fontsize=8)
    axs[1].set_ylabel('yaw rate (rad/s)')
    axs[2].plot(t, run.table[:, cols.index('ay')])
    axs[2].set_ylabel('a_y (m/s^2)')
    axs[2].set_xlabel('t (s)')
    for a in axs:
        a.grid(True)
    fig.suptitle(f"{run.name}: {metrics['speed_m_s']:.3g} m/s")
    fig.tight_layout()
    fig.savefig(out / 'step_steer.png', dpi=80)
    plt.close(fig)
    lines = [f"# {run.name} (ISO 7401), open loop, {metrics['speed_m_s']:.3g} m/s\n",
             '![inputs and responses](step_steer.png)\n', '| value | |', '|---|---|']
    lines += [f'| {k} | {v:.6g} |' if isinstance(v, float) else f'| {k} | {v} |'
              for k, v in metrics.items() if k != 'scale']
    (out / 'report.md').write_text('\n'.join(lines) + '\n')
