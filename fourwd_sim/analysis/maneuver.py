"""
``fourwd-sim maneuver``: the standard vehicle-dynamics procedures on the model car.

Dynamic similarity (Froude): lambda = L / 2.7 m (the car's wheelbase over a full-size
one); lengths scale by lambda, times and speeds by sqrt(lambda), accelerations by 1.
Every full-size number of a standard is scaled unless ``--no-scaling``.

The five procedures run open loop and ``--loop closed`` (the driver's inputs through the
reference model and the controller, the nodes' Figure 1 loop), offline here; with
``--ros`` :mod:`fourwd_sim.maneuver_ros` runs them through the nodes and
:func:`analyze_bag` takes the values from the bag.
"""
from __future__ import annotations

from dataclasses import dataclass, replace
import json
import math
from pathlib import Path

import numpy as np

from ..core.loop.procedure_driver import (Course, DLC_PREVIEW_MIN_M, DLC_PREVIEW_S, DriverSpec,
                                          odom_view, OdomView, ProcedureDriver,
                                          sine_with_dwell_steering)
from ..core.loop.scenario import CSV_HEADER, parse_scenario, simulate, trajectory_table
from ..core.model.vehicle import f as model_f, VX, VY, YAW_RATE
from ..core.solver.steady import branch_limit, SteadySolver
from ..errors import FourWDError
from ..params.model_params import ModelParams

#: The full-size wheelbase the car is scaled against, m.
FULL_SIZE_WHEELBASE_M = 2.7
NAMES = ('slowly-increasing-steer', 'step-steer', 'swept-sine', 'sine-with-dwell',
         'double-lane-change')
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


#: The scalar values of the slowly increasing steer (the arrays are left out of a study).
RAMP_KEYS = ('understeer_gradient_rad_s2_per_m', 'side_slip_gradient_rad_s2_per_m',
             'characteristic_speed_m_s', 'critical_speed_m_s', 'max_lateral_acceleration_m_s2',
             'steering_at_0_3_g_rad')


#: The scalar values of the swept sine (its frequency response is arrays).
SWEEP_KEYS = ('yaw_rate_bandwidth_hz', 'steering_amplitude_rad')
#: The scalar values of the double lane change.
DLC_KEYS = ('passed', 'max_lateral_deviation_m', 'peak_yaw_rate_1_s', 'peak_side_slip_deg')
#: The scalar values of the sine with dwell.
SWD_KEYS = ('yaw_rate_ratio_at_1_00_s', 'yaw_rate_ratio_at_1_75_s', 'first_yaw_rate_peak_rad_s',
            'lateral_displacement_m', 'passed', 'steering_amplitude_rad')


def procedure(params: ModelParams, name: str, speed: float, max_side_slip_rad: float) -> Run:
    """Run a built procedure at a speed with its default options (what a study runs)."""
    scale = Scale.of(params)
    if name == 'slowly-increasing-steer':
        return slowly_increasing_steer(params, speed, scale, max_side_slip_rad)
    if name == 'sine-with-dwell':
        return sine_with_dwell(params, speed, scale)
    if name == 'swept-sine':
        return swept_sine(params, speed, scale)
    if name == 'double-lane-change':
        return double_lane_change(params, speed, scale)
    return step_steer(params, speed, scale)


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


def _step_amplitude(params: ModelParams, speed: float, amplitude: float | None,
                    factor: float | None) -> float:
    """
    Return the step's (and the sweep's) steering amplitude, rad.

    ``amplitude``, else the steady angle for a_y = min(4, 0.5 mu_peak g); times ``factor``;
    refused beyond the steering limit.
    """
    veh = params.vehicle
    ay_target = min(STEP_AY_M_S2, 0.5 * params.tyre.peak_mu * veh.gravity)
    delta = amplitude if amplitude is not None else steady_steering_for(params, speed,
                                                                        ay_target)
    if factor is not None:
        delta *= factor
    _check_amplitude(params, delta)
    return delta


def _check_amplitude(params: ModelParams, delta: float) -> None:
    limit = params.vehicle.max_steering_angle
    if math.isfinite(limit) and abs(delta) > limit:
        raise ManeuverError(f'--amplitude: {delta:g} rad is beyond vehicle.max_steering_angle '
                            f'({limit:g})')


def _trajectory_with_accel(params: ModelParams, t: np.ndarray, x: np.ndarray, u: np.ndarray,
                           c: np.ndarray, xd: np.ndarray) -> tuple[np.ndarray, np.ndarray,
                                                                   np.ndarray]:
    """Return the CSV table of recorded rows with ax, ay appended, and ax, ay (m/s^2)."""
    from ..core.loop.scenario import Trajectory
    from ..core.model.vehicle import diagnostics

    diag = np.array([diagnostics(xi, ui, params) for xi, ui in zip(x, u)])
    table = trajectory_table(Trajectory(t, x, u, diag, np.zeros(1), c, params))
    ax = xd[:, VX] - x[:, YAW_RATE] * x[:, VY]
    ay = xd[:, VY] + x[:, YAW_RATE] * x[:, VX]
    return np.column_stack([table, ax, ay]), ax, ay


def step_steer(params: ModelParams, speed: float, scale: Scale,
               amplitude: float | None = None, factor: float | None = None) -> Run:
    """ISO 7401 step steer, open loop: torques held at their pre-steer (speed-holding) value."""
    veh = params.vehicle
    delta = _step_amplitude(params, speed, amplitude, factor)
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


#: ISO 4138 / FMVSS 126 characterisation: 13.5 deg/s at the handwheel over a steering ratio
#: of 16, at the road wheels, full size (divided by the time scale at model scale).
RAMP_RATE_RAD_S = math.radians(13.5 / 16.0)
#: The fit ranges: K over a_y in [0.5, 3] m/s^2; steering at 0.3 g from 0.1-0.375 g.
K_FIT_M_S2 = (0.5, 3.0)
G_FIT = (0.1, 0.375)
#: The speed controller (per-wheel torque per m/s of speed error, N m s/m, per kg).
SPEED_GAIN = 0.5
#: Bins of a_y (m/s^2) for the understeer gradient along the ramp.
K_BIN_M_S2 = 0.5


def _fit_slope(x: np.ndarray, y: np.ndarray, lo: float, hi: float) -> float | None:
    sel = (x >= lo) & (x <= hi)
    if np.count_nonzero(sel) < 3 or np.ptp(x[sel]) < 0.5 * (hi - lo):
        return None
    return float(np.polyfit(x[sel], y[sel], 1)[0])


def _speed_held(params: ModelParams, speed: float, steering, duration: float,
                stop) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """
    Drive at a held speed (a P controller on equal torques) with steering(t).

    Up to ``duration`` (s); stop(x, xdot) ends the run. Returns t, x, achieved u,
    commanded u, xdot, one row per 1 ms step.
    """
    from ..core.loop.stepping import SteppingSession

    veh = params.vehicle
    dt = 1e-3
    session = SteppingSession(params, dt, speed, 10.0)
    tau0 = veh.rolling_resistance * veh.mass * veh.gravity * params.front_static_radius / 4
    gain = SPEED_GAIN * veh.mass * params.front_static_radius
    cap = veh.max_wheel_torque if math.isfinite(veh.max_wheel_torque) else 1.0
    rows_t, rows_x, rows_u, rows_c, rows_d = [], [], [], [], []
    n = int(round(duration / dt))
    for k in range(n + 1):
        t = k * dt
        x = session.state(0)
        v = math.hypot(x[VX], x[VY])
        tau = min(max(tau0 + gain * (speed - v), -cap), cap)
        delta = steering(t)
        session.set_steering(0, delta)
        session.set_torques(0, [tau] * 4, session.time_s)
        xd = session.derivative(0).copy()
        rows_t.append(t)
        rows_x.append(x.copy())
        rows_u.append(session.achieved_input(0).copy())
        rows_c.append(np.array([session.steering[0], *session.torques[0]]))
        rows_d.append(xd)
        if stop(x, xd) or k == n:
            break
        session.advance_to(t + dt)
    return (np.array(rows_t), np.array(rows_x), np.array(rows_u), np.array(rows_c),
            np.array(rows_d))


def ramp_stop(params: ModelParams, max_side_slip_rad: float):
    """
    Return the slowly increasing steer's end: stop(x, xdot) for each 1 ms state.

    |beta| past the bound, or a_y fallen from its maximum by 5 % (the limit passed).
    """
    from ..core.model.vehicle import speed_and_side_slip

    veh = params.vehicle
    best = [0.0]

    def stop(x: np.ndarray, xd: np.ndarray) -> bool:
        _, beta = speed_and_side_slip(x[VX], x[VY])
        ay = xd[VY] + x[YAW_RATE] * x[VX]
        best[0] = max(best[0], ay)
        # the a_y drop counts near the limit only: a servo's bias or lag moves a_y a
        # little at the start (the realistic car's 0.003 rad)
        near_limit = best[0] > 0.5 * params.tyre.peak_mu * veh.gravity
        return abs(beta) > max_side_slip_rad or (near_limit and ay < 0.95 * best[0] - 0.05)

    return stop


def slowly_increasing_steer(params: ModelParams, speed: float, scale: Scale,
                            max_side_slip_rad: float, loop: str = 'open') -> Run:
    """
    ISO 4138 constant speed (FMVSS 126's characterisation): steering ramped slowly.

    At the road-wheel rate :data:`RAMP_RATE_RAD_S` over the time scale, speed held, until
    |beta| passes the bound, a_y falls from its maximum by 5 % (the limit passed), or the
    steering limit. ``loop`` 'closed': the ramp is the driver's steering demand and the
    speed controller its acceleration demand, through the reference model and controller.
    """
    if loop == 'closed':
        return run_closed(params, closed_plan(params, 'slowly-increasing-steer', speed, scale,
                                              max_side_slip_rad=max_side_slip_rad))
    rate = RAMP_RATE_RAD_S / scale.time
    d_max = _steering_limit(params)
    duration = d_max / rate + 0.5
    t, x, u, c, xd = _speed_held(params, speed, lambda tt: min(rate * tt, d_max),
                                 duration, ramp_stop(params, max_side_slip_rad))
    table, _, ay = _trajectory_with_accel(params, t, x, u, c, xd)
    return Run('slowly-increasing-steer', table, CSV_HEADER + ',ax,ay',
               _ramp_metrics(params, x, ay, u[:, 0]))


def _steering_limit(params: ModelParams) -> float:
    """Return the steering limit (rad); 0.6 where the car has none."""
    d_max = params.vehicle.max_steering_angle
    return d_max if math.isfinite(d_max) else 0.6


def _ramp_metrics(params: ModelParams, x: np.ndarray, ay: np.ndarray,
                  delta: np.ndarray) -> dict:
    """ISO 4138 values from the states, a_y and the steering (the driver's, closed loop)."""
    from ..core.model.vehicle import speed_and_side_slip

    veh = params.vehicle
    v, beta = speed_and_side_slip(x[:, VX], x[:, VY])
    lw = veh.wheelbase
    ackermann = lw * x[:, YAW_RATE] / np.maximum(v, 1e-6)          # L / R
    k = _fit_slope(ay, delta - ackermann, *K_FIT_M_S2)
    g = veh.gravity
    sel = (ay >= G_FIT[0] * g) & (ay <= G_FIT[1] * g)
    steer_03g = None
    if np.count_nonzero(sel) >= 3:
        a1, a0 = np.polyfit(ay[sel], delta[sel], 1)
        steer_03g = float(a1 * 0.3 * g + a0)
    edges = np.arange(K_BIN_M_S2, float(np.max(ay)) + 1e-9, K_BIN_M_S2)
    along_a, along_k = [], []
    for lo, hi in zip(edges, edges[1:]):
        kk = _fit_slope(ay, delta - ackermann, lo - 0.5 * K_BIN_M_S2, hi + 0.5 * K_BIN_M_S2)
        if kk is not None:
            along_a.append(0.5 * (lo + hi))
            along_k.append(kk)
    return {
        'understeer_gradient_rad_s2_per_m': k,
        'side_slip_gradient_rad_s2_per_m': _fit_slope(ay, beta, *K_FIT_M_S2),
        'characteristic_speed_m_s': math.sqrt(lw / k) if k is not None and k > 1e-4 else None,
        'critical_speed_m_s': math.sqrt(-lw / k) if k is not None and k < -1e-4 else None,
        'max_lateral_acceleration_m_s2': float(np.max(ay)),
        'steering_at_0_3_g_rad': steer_03g,
        'lateral_acceleration_m_s2': along_a,
        'understeer_gradient_at_lateral_acceleration_rad_s2_per_m': along_k,
    }


#: FMVSS 126 / UN R140 sine with dwell, full size: 0.7 Hz, a 0.5 s dwell at the 3/4 period,
#: 6.5 times the 0.3 g steering, 1.07 s and 1.83 m for the displacement, the two ratios.
SWD_FREQ_HZ, SWD_DWELL_S, SWD_FACTOR = 0.7, 0.5, 6.5
SWD_DISPLACEMENT_AT_S, SWD_DISPLACEMENT_M = 1.07, 1.83
SWD_RATIO_TIMES_S = (1.00, 1.75)
SWD_RATIO_LIMITS = (0.35, 0.20)
SWD_AFTER_S = 2.5
SWD_BEFORE_S = 1.0


def _swd_amplitude(params: ModelParams, speed: float, scale: Scale, factor: float | None,
                   amplitude: float | None) -> float:
    """
    Return the sine with dwell's amplitude, rad.

    ``amplitude``, else ``factor`` (6.5) times the open slowly increasing steer's 0.3 g
    steering at the speed; refused beyond the steering limit.
    """
    if params.tyre.peak_mu < 0.3:
        raise ManeuverError(f'sine-with-dwell: {params.tyre.surface} cannot give the 0.3 g '
                            f'the amplitude is defined at (mu_peak {params.tyre.peak_mu:.3g})')
    if amplitude is None:
        ramp = slowly_increasing_steer(params, speed, scale, math.radians(5.0))
        d03 = ramp.metrics['steering_at_0_3_g_rad']
        if d03 is None:
            raise ManeuverError('sine-with-dwell: no steering at 0.3 g found at '
                                f'{speed:g} m/s')
        amplitude = (SWD_FACTOR if factor is None else factor) * d03
    _check_amplitude(params, amplitude)
    return amplitude


def sine_with_dwell(params: ModelParams, speed: float, scale: Scale,
                    factor: float | None = None, amplitude: float | None = None) -> Run:
    """
    FMVSS 126 sine with dwell, open loop: zero drive torque from the beginning of steer.

    One run at ``factor`` (6.5) times the steering at 0.3 g at the same speed (the slowly
    increasing steer's, as the standard takes it); the amplitude series is out of scope.
    """
    from ..core.model.vehicle import X, Y, YAW

    veh = params.vehicle
    amplitude = _swd_amplitude(params, speed, scale, factor, amplitude)
    freq = SWD_FREQ_HZ / scale.time
    steer, end = sine_with_dwell_steering(amplitude, freq, SWD_DWELL_S * scale.time)
    t_bos = SWD_BEFORE_S * scale.time                             # straight before the steer
    duration = t_bos + end + SWD_AFTER_S * scale.time
    from ..core.loop.stepping import SteppingSession

    dt = 1e-3
    session = SteppingSession(params, dt, speed, 10.0)
    tau0 = veh.rolling_resistance * veh.mass * veh.gravity * params.front_static_radius / 4
    rows_t, rows_x, rows_u, rows_c, rows_d = [], [], [], [], []
    for k in range(int(round(duration / dt)) + 1):
        t = k * dt
        session.set_steering(0, steer(t - t_bos))
        session.set_torques(0, [tau0 if t < t_bos else 0.0] * 4, session.time_s)
        rows_t.append(t)
        rows_x.append(session.state(0).copy())
        rows_u.append(session.achieved_input(0).copy())
        rows_c.append(np.array([session.steering[0], *session.torques[0]]))
        rows_d.append(session.derivative(0).copy())
        session.advance_to(t + dt)
    t, x, u, c, xd = (np.array(a) for a in (rows_t, rows_x, rows_u, rows_c, rows_d))
    table, _, _ = _trajectory_with_accel(params, t, x, u, c, xd)
    metrics = swd_metrics(t, c[:, 0], x[:, YAW_RATE], x[:, X], x[:, Y], x[0, YAW], t_bos,
                          t_bos + end, scale)
    metrics['steering_amplitude_rad'] = amplitude
    metrics['amplitude_series'] = 'one run (the FMVSS amplitude series is out of scope)'
    return Run('sine-with-dwell', table, CSV_HEADER + ',ax,ay', metrics)


def swd_metrics(t: np.ndarray, steering: np.ndarray, r: np.ndarray, x: np.ndarray,
                y: np.ndarray, yaw0: float, t_bos: float, t_cos: float, scale: Scale) -> dict:
    """
    FMVSS 126 values of one run: yaw-rate ratios, lateral displacement, pass/fail.

    The ratios: yaw rate at 1.00 and 1.75 s (full size, scaled) after the completion of
    steer over the first yaw-rate peak after the steering changes sign (its first peak).
    The displacement: of the CoG, across the initial heading, 1.07 s (scaled) after the
    beginning of steer.
    """
    # the steering's first change of sign after the beginning of steer
    moving = np.nonzero((t > t_bos) & (np.abs(steering) > 0.0))[0]
    sign0 = np.sign(steering[moving[0]])
    flip = moving[np.nonzero(np.sign(steering[moving]) == -sign0)[0][0]]
    # the first extremum of r (in the sense the steering has taken) after that
    after = np.arange(flip, len(t))
    seg = -sign0 * r[after]
    peak_k = after[int(np.argmax(seg))] if seg.size else flip
    for j in range(1, len(seg) - 1):
        if seg[j] >= seg[j - 1] and seg[j] > seg[j + 1] and seg[j] > 0.0:
            peak_k = after[j]
            break
    peak = r[peak_k]

    def at(time: float) -> float:
        return float(np.interp(time, t, r))

    ratios = [at(t_cos + s * scale.time) / peak for s in SWD_RATIO_TIMES_S]
    t_disp = t_bos + SWD_DISPLACEMENT_AT_S * scale.time
    dx, dy = np.interp(t_disp, t, x) - x[0], np.interp(t_disp, t, y) - y[0]
    lateral = float(-math.sin(yaw0) * dx + math.cos(yaw0) * dy)
    needed = SWD_DISPLACEMENT_M * scale.length
    return {'yaw_rate_ratio_at_1_00_s': ratios[0], 'yaw_rate_ratio_at_1_75_s': ratios[1],
            'first_yaw_rate_peak_rad_s': float(peak),
            'lateral_displacement_m': abs(lateral),
            'lateral_displacement_required_m': needed,
            'passed': bool(ratios[0] <= SWD_RATIO_LIMITS[0] and ratios[1] <= SWD_RATIO_LIMITS[1]
                           and abs(lateral) >= needed)}


#: ISO 7401 swept sine, full size: 0.2-2 Hz over 30 s, the amplitude of a steady 4 m/s^2
#: (taken at the steady state: 0.2 Hz is near it); H1 points with coherence >= 0.9.
SWEEP_HZ, SWEEP_S, SWEEP_COHERENCE = (0.2, 2.0), 30.0, 0.9
SWEEP_BEFORE_S = 1.0


def linear_frequency_response(params: ModelParams, speed: float,
                              freq_hz: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """
    Return r/delta (1/s) and a_y/delta (m/s^2 per rad) of the chapter 3 model, complex.

    The plant's axle stiffnesses C = 2 c F_z (Eq. 3.27-3.31) at the speed:
    x' = A x + b delta, x = [beta, r]; a_y = v (beta' + r).
    """
    from ..core.control.reference import LinearModel

    a, b = LinearModel.of_plant(params).lateral_matrices(speed)
    bd = b[:, 0]
    r_tf, ay_tf = [], []
    for f_hz in freq_hz:
        s_ = 2j * math.pi * f_hz
        x = np.linalg.solve(s_ * np.eye(2) - a, bd)
        r_tf.append(x[1])
        ay_tf.append(speed * (s_ * x[0] + x[1]))
    return np.array(r_tf), np.array(ay_tf)


def swept_sine(params: ModelParams, speed: float, scale: Scale,
               amplitude: float | None = None, factor: float | None = None,
               loop: str = 'open') -> Run:
    """
    ISO 7401 swept sine, open loop: torques held at their pre-steer value.

    ``loop`` 'closed': the sweep is the driver's steering demand (the speed controller
    before it), through the reference model and controller; the response is the car's to
    the driver's demand.
    """
    if loop == 'closed':
        return run_closed(params, closed_plan(params, 'swept-sine', speed, scale, amplitude,
                                              factor))
    veh = params.vehicle
    spec = closed_plan(params, 'swept-sine', speed, scale, amplitude, factor).spec
    steer = ProcedureDriver(spec).steering
    t0, length = spec.start_s, spec.length_s
    tau0 = veh.rolling_resistance * veh.mass * veh.gravity * params.front_static_radius / 4
    inputs = [{'t': 0.0, 'steering': 0.0, 'torques': [tau0] * 4}]
    n = int(round((t0 + length) / 1e-3))
    for k in range(int(round(t0 / 1e-3)) + 1, n + 1):
        inputs.append({'t': round(k * 1e-3, 9),
                       'steering': steer(OdomView(k * 1e-3, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))})
    sc = parse_scenario({'initial_speed': speed, 'duration': t0 + length + 0.5,
                         'output_rate': 1000.0, 'inputs': inputs}, 'swept-sine')
    tr = simulate(params, sc)
    table = trajectory_table(tr)
    ax, ay = body_accelerations(tr.x, tr.u, params)
    cols = CSV_HEADER.split(',')
    t = table[:, 0]
    steer_in, r_all = table[:, cols.index('steering')], table[:, cols.index('yaw_rate')]
    table = np.column_stack([table, ax, ay])
    return Run('swept-sine', table, CSV_HEADER + ',ax,ay',
               sweep_metrics(params, spec, t, steer_in, r_all, ay))


def sweep_metrics(params: ModelParams, spec: DriverSpec, t: np.ndarray, steering: np.ndarray,
                  r: np.ndarray, ay: np.ndarray) -> dict:
    """ISO 7401 frequency response (H1, coherent points) of a sweep's steering, r and a_y."""
    from scipy.signal import coherence, csd, welch

    f0, f1, t0, length = spec.f0_hz, spec.f1_hz, spec.start_s, spec.length_s
    sel = (t > t0) & (t < t0 + length)
    d_in = steering[sel]
    r_out = r[sel]
    ay_out = ay[sel]
    fs, nper = 1000.0, int(round(4.0 * 1000.0 / f0))      # 4 periods of the lowest frequency
    nper = min(nper, int(np.count_nonzero(sel)) // 4)
    freq, pxx = welch(d_in, fs, nperseg=nper)
    _, pxr = csd(d_in, r_out, fs, nperseg=nper)
    _, pxa = csd(d_in, ay_out, fs, nperseg=nper)
    _, coh = coherence(d_in, r_out, fs, nperseg=nper)
    keep = (freq >= f0) & (freq <= f1) & (coh >= SWEEP_COHERENCE)
    h_r, h_a = pxr[keep] / pxx[keep], pxa[keep] / pxx[keep]     # H1
    f_k = freq[keep]
    lin_r, lin_a = linear_frequency_response(params, spec.speed_m_s, f_k)
    gain = np.abs(h_r)
    bandwidth = None
    if gain.size:
        below = np.nonzero(gain < gain[0] / math.sqrt(2.0))[0]
        bandwidth = float(f_k[below[0]]) if below.size else None
    return {'frequency_hz': f_k.tolist(), 'yaw_rate_gain_1_s': gain.tolist(),
            'yaw_rate_phase_deg': np.degrees(np.angle(h_r)).tolist(),
            'lateral_acceleration_gain_m_s2_per_rad': np.abs(h_a).tolist(),
            'linear_model_yaw_rate_gain_1_s': np.abs(lin_r).tolist(),
            'linear_model_yaw_rate_phase_deg': np.degrees(np.angle(lin_r)).tolist(),
            'linear_model_lateral_acceleration_gain_m_s2_per_rad': np.abs(lin_a).tolist(),
            'yaw_rate_bandwidth_hz': bandwidth, 'steering_amplitude_rad': spec.amplitude_rad}


#: ISO 3888-2, full size (m): the straight before the course; the bisection's step.
DLC_RUN_IN_M = 10.0
DLC_SPEED_STEP_M_S = 0.05


def course_of(params: ModelParams, scale: Scale) -> Course:
    """Return the ISO 3888-2 course for the car's own width W (track plus tyre, unscaled)."""
    from ..description import WHEEL_WIDTH_M

    return Course.of(params.vehicle.track_width + WHEEL_WIDTH_M, scale.length)


def _footprint(params: ModelParams, x: float, y: float, yaw: float) -> np.ndarray:
    """Return the car's corners (wheels included), (4, 2) in the world, from its CoG pose."""
    from ..description import WHEEL_WIDTH_M

    veh = params.vehicle
    r = params.front_static_radius
    front, rear = veh.cog_to_front_axle + r, -(veh.cog_to_rear_axle + r)
    half = 0.5 * (veh.track_width + WHEEL_WIDTH_M)
    c, s_ = math.cos(yaw), math.sin(yaw)
    pts = [(front, half), (front, -half), (rear, half), (rear, -half)]
    return np.array([(x + c * px - s_ * py, y + s_ * px + c * py) for px, py in pts])


def _dlc_verdict(params: ModelParams, course: Course, run_in: float,
                 x: np.ndarray) -> dict:
    """Pass/fail and the peaks of a run's states (n, NX) over the course."""
    from ..core.model.vehicle import speed_and_side_slip, X, Y, YAW

    passed, worst, peak_r, peak_beta = True, 0.0, 0.0, 0.0
    for st in x:
        cx0 = st[X] - run_in
        if cx0 < 0.0:
            continue
        worst = max(worst, abs(st[Y] - course.centre(cx0)))
        peak_r = max(peak_r, abs(st[YAW_RATE]))
        peak_beta = max(peak_beta, abs(speed_and_side_slip(st[VX], st[VY])[1]))
        for cx, cy in _footprint(params, cx0, st[Y], st[YAW]):
            lane = course.lane_at(cx)
            if lane is not None and not lane[0] <= cy <= lane[1]:
                passed = False
    return {'passed': passed, 'max_lateral_deviation_m': worst,
            'peak_yaw_rate_1_s': peak_r, 'peak_side_slip_deg': math.degrees(peak_beta)}


def double_lane_change_run(params: ModelParams, speed: float, scale: Scale,
                           loop: str = 'open') -> dict:
    """
    One ISO 3888-2 run at an entry speed: the driver model steers, no drive torque.

    ``loop`` 'closed': the driver model's steering is the demand of the reference model
    and controller (the speed controller until the entry). Returns the metrics and rows.
    """
    from ..core.loop.stepping import SteppingSession
    from ..core.model.vehicle import X

    plan = closed_plan(params, 'double-lane-change', speed, scale)
    if loop == 'closed':
        rows = closed_loop_run(params, plan)
        return {'metrics': closed_metrics(params, plan, rows), 'rows': rows, 'plan': plan}
    veh = params.vehicle
    spec = plan.spec
    driver = ProcedureDriver(spec)
    assert driver.course is not None
    end_x = driver.course.starts[-1]
    dt = 1e-3
    session = SteppingSession(params, dt, speed, 10.0)
    tau0 = veh.rolling_resistance * veh.mass * veh.gravity * params.front_static_radius / 4
    lists: dict[str, list] = {k: [] for k in ('t', 'x', 'u', 'c', 'xd')}
    k = 0
    while True:
        t = k * dt
        st = session.state(0)
        cx0 = st[X] - spec.run_in_m                 # along the course, from its entry
        if cx0 >= end_x or t > plan.duration_s:
            break
        session.set_steering(0, driver.steering(odom_view(t, st)))
        session.set_torques(0, [tau0 if cx0 < 0.0 else 0.0] * 4, session.time_s)
        lists['t'].append(t)
        lists['x'].append(st.copy())
        lists['u'].append(session.achieved_input(0).copy())
        lists['c'].append(np.array([session.steering[0], *session.torques[0]]))
        lists['xd'].append(session.derivative(0).copy())
        session.advance_to(t + dt)
        k += 1
    rows = {key: np.array(v) for key, v in lists.items()}
    return {'metrics': _dlc_metrics(params, plan, rows['x']), 'rows': rows, 'plan': plan}


def _dlc_metrics(params: ModelParams, plan: 'ClosedPlan', x: np.ndarray) -> dict:
    """Return the lane change's verdict and peaks, and say which driver model steered."""
    spec = plan.spec
    metrics = _dlc_verdict(params, Course.of(spec.width_m, spec.scale_length), spec.run_in_m, x)
    metrics['driver_model'] = ("pure pursuit of the lanes' centre line, preview "
                               f'max({DLC_PREVIEW_S:g} s x v, {DLC_PREVIEW_MIN_M:g} m scaled)')
    return metrics


def double_lane_change(params: ModelParams, speed: float, scale: Scale,
                       find_max_speed: bool = False, loop: str = 'open') -> Run:
    """ISO 3888-2 with the driver model; ``find_max_speed`` bisects the highest passing speed."""
    out = double_lane_change_run(params, speed, scale, loop)
    metrics = dict(out['metrics'])
    if find_max_speed:
        metrics['max_passed_speed_m_s'] = max_passed_speed(params, speed, scale, loop)
    rows = out['rows']
    if loop == 'closed':
        table, _, _ = _closed_table(params, rows)
        return Run('double-lane-change', table, CLOSED_HEADER, metrics)
    recorded = (rows[k] for k in ('t', 'x', 'u', 'c', 'xd'))
    table, _, _ = _trajectory_with_accel(params, *recorded)
    return Run('double-lane-change', table, CSV_HEADER + ',ax,ay', metrics)


def max_passed_speed(params: ModelParams, speed: float, scale: Scale,
                     loop: str = 'open') -> float | None:
    """Bisect the highest passing entry speed (m/s, to 0.05 m/s) from ``speed`` on."""
    lo, hi = 0.0, params.reference.max_speed
    probe = speed
    while hi - lo > DLC_SPEED_STEP_M_S:
        ok = double_lane_change_run(params, probe, scale, loop)['metrics']['passed']
        lo, hi = (probe, hi) if ok else (lo, probe)
        probe = 0.5 * (lo + hi)
    return lo if lo > 0.0 else None


# -- the Figure 1 loop: the procedures through the reference model and the controller ---

#: The loop's period (the nodes' default rate, 100 Hz) and the physics step, s.
LOOP_PERIOD_S, PHYSICS_DT_S = 0.01, 1e-3
#: Recorded at every physics step: time, state, achieved input, command, xdot, the
#: reference in force (as the controller reads it) and the driver's steering demand.
ROW_KEYS = ('t', 'x', 'u', 'c', 'xd', 'ref', 'demand')


@dataclass(frozen=True)
class ClosedPlan:
    """A procedure through the Figure 1 loop: its driver, length (s), scale and end rule."""

    spec: DriverSpec
    duration_s: float
    scale: Scale
    max_side_slip_rad: float = math.radians(5.0)

    @property
    def name(self) -> str:
        """Return the procedure's name."""
        return self.spec.maneuver

    def stop(self, params: ModelParams):
        """Return the run's end rule, a predicate of (x, xdot); None: it runs its duration."""
        from ..core.model.vehicle import X

        if self.name == 'slowly-increasing-steer':
            return ramp_stop(params, self.max_side_slip_rad)
        if self.name == 'double-lane-change':
            end_x = Course.of(self.spec.width_m, self.spec.scale_length).starts[-1]
            run_in = self.spec.run_in_m
            return lambda x, xd: x[X] - run_in >= end_x
        return None

    def to_dict(self) -> dict:
        """Return the plan as JSON-ready data (what the ``maneuver`` topic carries)."""
        return {'driver': self.spec.to_dict(), 'duration_s': self.duration_s,
                'scale': {'length': self.scale.length, 'time': self.scale.time,
                          'speed': self.scale.speed},
                'max_side_slip_rad': self.max_side_slip_rad}

    @classmethod
    def from_dict(cls, d: dict) -> 'ClosedPlan':
        """Return the plan of :meth:`to_dict`'s data; :class:`ManeuverError` naming a bad key."""
        try:
            sc = d['scale']
            return cls(DriverSpec.from_dict(d['driver']), float(d['duration_s']),
                       Scale(float(sc['length']), float(sc['time']), float(sc['speed'])),
                       float(d['max_side_slip_rad']))
        except (KeyError, TypeError, ValueError) as exc:
            raise ManeuverError(f'maneuver: not a procedure plan ({type(exc).__name__}: '
                                f'{exc})') from None


def closed_plan(params: ModelParams, name: str, speed: float, scale: Scale,
                amplitude: float | None = None, factor: float | None = None,
                max_side_slip_rad: float = math.radians(5.0)) -> ClosedPlan:
    """Return the procedure's driver, resolved to numbers, and how long it runs."""
    veh = params.vehicle
    d_max = _steering_limit(params)
    if name == 'step-steer':
        t0 = STEP_START_S * scale.time
        spec = DriverSpec(name, speed, t0, start_s=t0,
                          amplitude_rad=_step_amplitude(params, speed, amplitude, factor),
                          rise_s=STEP_RISE_S * scale.time)
        duration = t0 + STEP_AFTER_S * scale.time
    elif name == 'slowly-increasing-steer':
        rate = RAMP_RATE_RAD_S / scale.time
        spec = DriverSpec(name, speed, math.inf, rate_rad_s=rate, max_steering_rad=d_max)
        duration = d_max / rate + 0.5
    elif name == 'swept-sine':
        t0, length = SWEEP_BEFORE_S * scale.time, SWEEP_S * scale.time
        f0, f1 = (f / scale.time for f in SWEEP_HZ)
        spec = DriverSpec(name, speed, t0, start_s=t0,
                          amplitude_rad=_step_amplitude(params, speed, amplitude, factor),
                          f0_hz=f0, f1_hz=f1, length_s=length)
        duration = t0 + length + 0.5
    elif name == 'sine-with-dwell':
        t_bos = SWD_BEFORE_S * scale.time
        freq, dwell = SWD_FREQ_HZ / scale.time, SWD_DWELL_S * scale.time
        spec = DriverSpec(name, speed, t_bos, start_s=t_bos,
                          amplitude_rad=_swd_amplitude(params, speed, scale, factor, amplitude),
                          freq_hz=freq, dwell_s=dwell)
        duration = t_bos + 1.0 / freq + dwell + SWD_AFTER_S * scale.time
    elif name == 'double-lane-change':
        from ..description import WHEEL_WIDTH_M

        run_in = DLC_RUN_IN_M * scale.length
        spec = DriverSpec(name, speed, run_in / max(speed, 0.1),
                          width_m=veh.track_width + WHEEL_WIDTH_M, scale_length=scale.length,
                          run_in_m=run_in, max_steering_rad=d_max, wheelbase_m=veh.wheelbase)
        end_x = Course.of(spec.width_m, scale.length).starts[-1]
        duration = 10.0 * (end_x + run_in) / max(speed, 0.1)
    else:
        raise ManeuverError(f"unknown maneuver {name!r}; known: {', '.join(NAMES)}")
    return ClosedPlan(spec, duration, scale, max_side_slip_rad)


def loop_settings() -> dict:
    """Return the node settings the loop runs with: ``closed_loop``'s defaults (the nodes')."""
    from ..params.node_settings import NODE_SPECS

    return {sp.key: sp.default for sp in NODE_SPECS['closed_loop']}


class _Rows:
    """The 1 ms rows of a closed-loop run (:data:`ROW_KEYS`)."""

    def __init__(self) -> None:
        self.lists: dict[str, list] = {k: [] for k in ROW_KEYS}

    def period(self, session, ref: tuple, demand: float, stop) -> bool:
        """Record and integrate one period's physics steps; True when ``stop`` ends the run."""
        for _ in range(int(round(LOOP_PERIOD_S / PHYSICS_DT_S))):
            if stop is not None and stop(session.state(0), session.derivative(0)):
                return True
            rows = self.lists
            rows['t'].append(session.time_s)
            rows['x'].append(session.state(0).copy())
            rows['u'].append(session.achieved_input(0).copy())
            rows['c'].append(np.array([session.steering[0], *session.torques[0]]))
            rows['xd'].append(session.derivative(0).copy())
            rows['ref'].append(ref)
            rows['demand'].append(demand)
            session.advance_to(session.time_s + PHYSICS_DT_S)
        return False

    def arrays(self) -> dict[str, np.ndarray]:
        return {k: np.array(v) for k, v in self.lists.items()}


class _LoopDriver:
    """The plan's driver as the loop's script: it answers the session's state at t."""

    def __init__(self, spec: DriverSpec, session) -> None:
        self.driver, self.session = ProcedureDriver(spec), session
        self.demand = 0.0

    def at(self, t: float) -> tuple[float, float]:
        steering, accel = self.driver.at(odom_view(t, self.session.state(0)))
        self.demand = steering
        return steering, accel


def closed_loop_run(params: ModelParams, plan: ClosedPlan) -> dict[str, np.ndarray]:
    """
    Drive the Figure 1 loop (reference model, controller, car; the nodes' defaults).

    The plan's driver answers each state at the loop's period with the reference model's
    inputs; the controller decides the wheels; the plan's end rule may end the run early.
    The rows (:data:`ROW_KEYS`) at every 1 ms physics step.
    """
    from ..core.loop.figure1 import as_transmitted, Figure1Loop, LoopCar
    from ..core.loop.stepping import SteppingSession
    from ..params.controller_gains import ControllerConfig

    d = loop_settings()
    speed = plan.spec.speed_m_s
    session = SteppingSession(params, PHYSICS_DT_S, speed, d['command_timeout_s'])
    car = LoopCar(params, ControllerConfig(), 0, speed, LOOP_PERIOD_S, d['driver_timeout_s'],
                  d['driver_timeout_deceleration'], d['max_acceleration'],
                  1.0 / LOOP_PERIOD_S, d['reference_timeout_s'])
    driver = _LoopDriver(plan.spec, session)
    loop = Figure1Loop(session, [car], LOOP_PERIOD_S, driver)
    rows, stop = _Rows(), plan.stop(params)
    ref = (speed, 0.0, 0.0)
    while loop.t < plan.duration_s - 1e-9:
        t_k, (sample,) = loop.references()
        if sample is not None:
            ref = as_transmitted(sample)
        car.close(session, sample, t_k)
        if rows.period(session, ref, driver.demand, stop):
            break
        loop.advance()
    return rows.arrays()


@dataclass(frozen=True)
class Answer:
    """What one period of a recorded run held: the command and what the loop read."""

    t_s: float
    steering_rad: float
    torques_nm: tuple[float, float, float, float]
    ref: tuple[float, float, float]       #: v_r, beta_r, r_r as the controller read them
    demand_rad: float                      #: the driver's steering demand


def replay_closed(params: ModelParams, plan: ClosedPlan,
                  answers: list[Answer]) -> tuple[dict[str, np.ndarray], np.ndarray, bool]:
    """
    Integrate a recorded closed-loop run again from its commands, at every physics step.

    The car starts as the loop's did; each period's command acts from its state's time,
    as the lockstep simulator applies it. Returns the rows (:data:`ROW_KEYS`), the state
    at each answered time (n, NX), for checking against the recording, and whether the
    plan's end rule ended the run (else the plan's duration or the answers did).
    """
    from ..core.loop.stepping import SteppingSession

    d = loop_settings()
    session = SteppingSession(params, PHYSICS_DT_S, plan.spec.speed_m_s, d['command_timeout_s'])
    rows, stop = _Rows(), plan.stop(params)
    at_answers = []
    for a in answers:
        if a.t_s >= plan.duration_s - 1e-9:
            break
        at_answers.append(session.state(0).copy())
        session.set_steering(0, a.steering_rad)
        session.set_torques(0, list(a.torques_nm), session.time_s)
        if rows.period(session, a.ref, a.demand_rad, stop):
            return rows.arrays(), np.array(at_answers), True
    return rows.arrays(), np.array(at_answers), False


def closed_metrics(params: ModelParams, plan: ClosedPlan, rows: dict[str, np.ndarray]) -> dict:
    """Return the procedure's values from a closed-loop run's rows (offline or replayed)."""
    from ..core.model.vehicle import X, Y, YAW

    t, x, xd, demand = rows['t'], rows['x'], rows['xd'], rows['demand']
    spec, scale = plan.spec, plan.scale
    ay = xd[:, VY] + x[:, YAW_RATE] * x[:, VX]
    r = x[:, YAW_RATE]
    if plan.name == 'step-steer':
        return step_metrics(t, demand, r, ay, plan.duration_s - STEADY_S * scale.time)
    if plan.name == 'slowly-increasing-steer':
        return _ramp_metrics(params, x, ay, demand)
    if plan.name == 'swept-sine':
        return sweep_metrics(params, spec, t, demand, r, ay)
    if plan.name == 'sine-with-dwell':
        end = 1.0 / spec.freq_hz + spec.dwell_s
        metrics = swd_metrics(t, demand, r, x[:, X], x[:, Y], x[0, YAW], spec.start_s,
                              spec.start_s + end, scale)
        metrics['steering_amplitude_rad'] = spec.amplitude_rad
        metrics['amplitude_series'] = 'one run (the FMVSS amplitude series is out of scope)'
        return metrics
    return _dlc_metrics(params, plan, x)


def _closed_table(params: ModelParams, rows: dict[str, np.ndarray]) -> tuple[
        np.ndarray, np.ndarray, np.ndarray]:
    table, ax, ay = _trajectory_with_accel(params, *(rows[k] for k in ('t', 'x', 'u', 'c',
                                                                       'xd')))
    return np.column_stack([table, rows['ref']]), ax, ay


CLOSED_HEADER = CSV_HEADER + ',ax,ay,v_r,beta_r,r_r'


def run_closed(params: ModelParams, plan: ClosedPlan,
               rows: dict[str, np.ndarray] | None = None) -> Run:
    """Run the procedure through the Figure 1 loop (``rows``: those of a replayed run)."""
    if rows is None:
        rows = closed_loop_run(params, plan)
    table, _, _ = _closed_table(params, rows)
    return Run(plan.name, table, CLOSED_HEADER, closed_metrics(params, plan, rows))


def check_options(params: ModelParams, name: str, speed: float | None, loop: str,
                  ros: bool, amplitude: float | None, factor: float | None,
                  scale: Scale) -> float:
    """Refuse what the options or the car cannot do; return the speed (m/s)."""
    if name not in NAMES:
        raise ManeuverError(f"unknown maneuver {name!r}; known: {', '.join(NAMES)}")
    if amplitude is not None and factor is not None:
        raise ManeuverError('--amplitude and --amplitude-factor: give one of them')
    if ros and loop == 'open':
        raise ManeuverError('--ros runs the loop through the nodes: it needs --loop closed')
    v = FULL_SIZE_SPEED_M_S * scale.speed if speed is None else speed
    if not (math.isfinite(v) and 0.0 < v <= params.reference.max_speed):
        raise ManeuverError(f'--speed: {v:g} m/s is outside (0, reference.max_speed = '
                            f'{params.reference.max_speed:g}]')
    return v


def run_maneuver(params: ModelParams, name: str, out: Path, speed: float | None = None,
                 amplitude: float | None = None, factor: float | None = None,
                 loop: str = 'open', surface: str | None = None, scaled: bool = True,
                 ros: bool = False, max_side_slip_deg: float | None = None,
                 find_max_speed: bool = False) -> Run:
    """
    Run one procedure offline; write trajectory.csv, metrics.json and report.md into ``out``.

    ``ros`` only checks the options: :func:`fourwd_sim.maneuver_ros.run` runs the nodes.
    """
    params, plan = maneuver_plan(params, name, speed, amplitude, factor, loop, surface,
                                 scaled, ros, max_side_slip_deg, find_max_speed)
    if ros:
        raise ManeuverError('--ros: the nodes run from fourwd_sim.maneuver_ros (fourwd-sim '
                            'maneuver --ros)')
    scale, v = plan.scale, plan.spec.speed_m_s
    if loop == 'closed':
        run = run_closed(params, plan)
        if find_max_speed:
            run.metrics['max_passed_speed_m_s'] = max_passed_speed(params, v, scale, loop)
    elif name == 'slowly-increasing-steer':
        run = slowly_increasing_steer(params, v, scale, plan.max_side_slip_rad)
    elif name == 'sine-with-dwell':
        run = sine_with_dwell(params, v, scale, factor, amplitude)
    elif name == 'swept-sine':
        run = swept_sine(params, v, scale, amplitude, factor)
    elif name == 'double-lane-change':
        run = double_lane_change(params, v, scale, find_max_speed)
    else:
        run = step_steer(params, v, scale, amplitude, factor)
    return write_run(out, run, params, plan, loop)


def maneuver_plan(params: ModelParams, name: str, speed: float | None = None,
                  amplitude: float | None = None, factor: float | None = None,
                  loop: str = 'open', surface: str | None = None, scaled: bool = True,
                  ros: bool = False, max_side_slip_deg: float | None = None,
                  find_max_speed: bool = False) -> tuple[ModelParams, ClosedPlan]:
    """
    Check a procedure's options; return the car (on ``surface``) and the procedure's plan.

    The plan (:class:`ClosedPlan`) drives ``--loop closed``; open loop takes its speed,
    scale and side-slip bound. :class:`ManeuverError` names a refused option.
    """
    if surface is not None:
        params = params.with_surface(surface)
    scale = Scale.of(params, scaled)
    v = check_options(params, name, speed, loop, ros, amplitude, factor, scale)
    if ros and find_max_speed:
        raise ManeuverError('--find-max-speed bisects offline: run it without --ros')
    slip = math.radians(5.0 if max_side_slip_deg is None else max_side_slip_deg)
    if loop == 'closed':
        return params, closed_plan(params, name, v, scale, amplitude, factor, slip)
    # open loop drives itself: the plan carries the speed, scale and bound only
    return params, ClosedPlan(DriverSpec(name, v, 0.0, width_m=1.0, wheelbase_m=1.0), 0.0,
                              scale, slip)


def write_run(out: Path, run: Run, params: ModelParams, plan: ClosedPlan, loop: str) -> Run:
    """Write trajectory.csv, metrics.json and report.md of a run into ``out``."""
    name, scale = run.name, plan.scale
    out.mkdir(parents=True, exist_ok=True)
    np.savetxt(out / 'trajectory.csv', run.table, delimiter=',', header=run.header,
               comments='', fmt='%.10g')
    metrics = {'maneuver': name, 'speed_m_s': plan.spec.speed_m_s, 'loop': loop,
               'scale': {'length': scale.length, 'time': scale.time, 'speed': scale.speed},
               **run.metrics}
    (out / 'metrics.json').write_text(json.dumps(metrics, indent=2) + '\n')
    if name == 'step-steer':
        _report(run, metrics, out)
    elif name == 'sine-with-dwell':
        _report_swd(run, metrics, out)
    elif name == 'swept-sine':
        _report_bode(run, metrics, out)
    elif name == 'double-lane-change':
        _report_dlc(run, metrics, out, course_of(params, scale), DLC_RUN_IN_M * scale.length)
    else:
        _report_ramp(run, metrics, out)
    return replace(run, metrics=metrics)


def _write_report(fig, out: Path, png: str, heading: str, alt: str, metrics: dict,
                  extra: tuple[str, ...] = ()) -> None:
    """Save the figure as ``png`` and write report.md: heading, the plot, the scalar values."""
    import matplotlib.pyplot as plt

    fig.savefig(out / png, dpi=80)
    plt.close(fig)
    lines = [heading, f'![{alt}]({png})\n', *extra]
    if not extra:
        lines += ['| value | |', '|---|---|']
        lines += [f'| {k} | {v:.6g} |' if isinstance(v, float) else f'| {k} | {v} |'
                  for k, v in metrics.items() if not isinstance(v, (list, dict))]
    (out / 'report.md').write_text('\n'.join(lines) + '\n')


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
    _write_report(fig, out, 'step_steer.png',
                  f"# {run.name} (ISO 7401), open loop, {metrics['speed_m_s']:.3g} m/s\n",
                  'inputs and responses', metrics)


def _report_ramp(run: Run, metrics: dict, out: Path) -> None:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    cols = run.header.split(',')
    ay = run.table[:, cols.index('ay')]
    fig, axs = plt.subplots(1, 3, figsize=(12, 3.6))
    axs[0].plot(ay, run.table[:, cols.index('steering')])
    axs[0].set_xlabel('a_y (m/s^2)')
    axs[0].set_ylabel('steering (rad)')
    if metrics['steering_at_0_3_g_rad'] is not None:
        axs[0].plot([0.3 * 9.81], [metrics['steering_at_0_3_g_rad']], 'ro', label='0.3 g')
        axs[0].legend()
    axs[1].plot(ay, np.degrees(run.table[:, cols.index('beta')]))
    axs[1].set_xlabel('a_y (m/s^2)')
    axs[1].set_ylabel('beta (deg)')
    axs[2].plot(metrics['lateral_acceleration_m_s2'],
                metrics['understeer_gradient_at_lateral_acceleration_rad_s2_per_m'], 'o-')
    axs[2].set_xlabel('a_y (m/s^2)')
    axs[2].set_ylabel('K (rad per m/s^2)')
    for a in axs:
        a.grid(True)
    fig.suptitle(f"{run.name}: {metrics['speed_m_s']:.3g} m/s")
    fig.tight_layout()
    _write_report(fig, out, 'slowly_increasing_steer.png',
                  f"# {run.name} (ISO 4138, constant speed), {metrics['speed_m_s']:.3g} m/s\n",
                  'steering, side slip and K over a_y', metrics)


def _report_swd(run: Run, metrics: dict, out: Path) -> None:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    cols = run.header.split(',')
    t = run.table[:, 0]
    fig, axs = plt.subplots(3, 1, sharex=True, figsize=(8, 7))
    axs[0].plot(t, run.table[:, cols.index('steering_cmd')])
    axs[0].set_ylabel('steering (rad)')
    r = run.table[:, cols.index('yaw_rate')]
    axs[1].plot(t, r)
    axs[1].axhline(metrics['first_yaw_rate_peak_rad_s'], color='r', lw=0.8, ls=':',
                   label='first peak')
    axs[1].legend(fontsize=8)
    axs[1].set_ylabel('yaw rate (rad/s)')
    axs[2].plot(t, run.table[:, cols.index('y')])
    axs[2].set_ylabel('y (m)')
    axs[2].set_xlabel('t (s)')
    for a in axs:
        a.grid(True)
    verdict = 'passed' if metrics['passed'] else 'failed'
    fig.suptitle(f"sine with dwell, {metrics['speed_m_s']:.3g} m/s: {verdict}")
    fig.tight_layout()
    _write_report(fig, out, 'sine_with_dwell.png',
                  f"# sine with dwell (FMVSS 126), {metrics['speed_m_s']:.3g} m/s: {verdict}\n",
                  'steering, yaw rate, lateral position', metrics)


def _report_bode(run: Run, metrics: dict, out: Path) -> None:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    f_hz = metrics['frequency_hz']
    fig, axs = plt.subplots(3, 1, sharex=True, figsize=(7, 8))
    axs[0].loglog(f_hz, metrics['yaw_rate_gain_1_s'], 'o', ms=3, label='car (H1)')
    axs[0].loglog(f_hz, metrics['linear_model_yaw_rate_gain_1_s'], '-', label='chapter 3')
    axs[0].set_ylabel('|r / delta| (1/s)')
    axs[0].legend()
    axs[1].semilogx(f_hz, metrics['yaw_rate_phase_deg'], 'o', ms=3)
    axs[1].semilogx(f_hz, metrics['linear_model_yaw_rate_phase_deg'], '-')
    axs[1].set_ylabel('phase (deg)')
    axs[2].loglog(f_hz, metrics['lateral_acceleration_gain_m_s2_per_rad'], 'o', ms=3)
    axs[2].loglog(f_hz, metrics['linear_model_lateral_acceleration_gain_m_s2_per_rad'], '-')
    axs[2].set_ylabel('|a_y / delta| (m/s^2/rad)')
    axs[2].set_xlabel('frequency (Hz, model scale)')
    if metrics['yaw_rate_bandwidth_hz'] is not None:
        for a in axs:
            a.axvline(metrics['yaw_rate_bandwidth_hz'], color='grey', lw=0.8, ls=':')
    for a in axs:
        a.grid(True, which='both')
    fig.suptitle(f"swept sine, {metrics['speed_m_s']:.3g} m/s")
    fig.tight_layout()
    _write_report(fig, out, 'swept_sine_bode.png',
                  f"# swept sine (ISO 7401), open loop, {metrics['speed_m_s']:.3g} m/s\n",
                  'Bode plot: the car against the chapter 3 model', metrics,
                  (f"yaw-rate bandwidth (-3 dB): {metrics['yaw_rate_bandwidth_hz']} Hz; "
                   f'{len(f_hz)} points with coherence >= {SWEEP_COHERENCE}.\n',))


def _report_dlc(run: Run, metrics: dict, out: Path, course: Course, run_in: float) -> None:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    cols = run.header.split(',')
    x = run.table[:, cols.index('x')] - run_in
    y = run.table[:, cols.index('y')]
    fig, ax = plt.subplots(figsize=(10, 3.5))
    s_ = course.starts
    for (lo, hi), (a, b) in zip(course.lanes, ((s_[0], s_[1]), (s_[2], s_[3]), (s_[4], s_[5]))):
        ax.plot([a, b], [lo, lo], 'k-')
        ax.plot([a, b], [hi, hi], 'k-')
    ax.plot(x, y, 'b-', label='CoG')
    xs = np.linspace(0.0, s_[-1], 300)
    ax.plot(xs, [course.centre(q) for q in xs], 'g:', label='centre line (driver)')
    ax.set_aspect('equal')
    ax.set_xlabel('x along the course (m)')
    ax.set_ylabel('y (m)')
    ax.legend(fontsize=8)
    verdict = 'passed' if metrics['passed'] else 'failed'
    ax.set_title(f"ISO 3888-2 at {metrics['speed_m_s']:.3g} m/s: {verdict}")
    fig.tight_layout()
    _write_report(fig, out, 'double_lane_change.png',
                  f"# double lane change (ISO 3888-2), {metrics['speed_m_s']:.3g} m/s: "
                  f'{verdict}\n', 'the course and the path', metrics)
