"""
What ``identify`` learns about the plant from a car's commands and sensors (no ROS).

From the same :class:`~fourwd_sim.analysis.validate.Recording` that ``validate``
replays:

* the steering servo (``actuators.steering.dead_time``, ``.time_constant``,
  ``.rate_limit``, ``.bias``, ``.dead_band``) from the commanded against the measured
  angle, by the simulator's own servo kernel
  (:func:`~fourwd_sim.core.solver.actuators.servo_response`): the dead time on a grid of
  physics steps, the rest by least squares at each, 95 % intervals from the Jacobian
  (the dead time's: the steps whose residual is within the F-test bound, at least half
  a step);
* ``vehicle.rolling_resistance`` from coasting (zero torque, straight, rolling): the
  measured deceleration against the model's at the same speed, which is linear in f_r;
* ``actuators.motor.time_constant`` from torque steps: as J_z below, the IMU's a_x
  against the model's (needs an IMU sampling faster than the lag, else the reason);
* ``vehicle.yaw_inertia`` from steering steps: the model replays each step's commands
  from the state measured just before it, and J_z is the value whose yaw-rate
  responses (their change from before the step: a gyro's bias drops out) fit the
  measured ones best; the rest of the car (the tyre curve) is the assumed one, so J_z
  takes up what it gets wrong in the transient.

Each estimate has a 95 % interval or a one-line reason. The tyre curve is fitted with
the steady-state fits (:func:`~fourwd_sim.analysis.identify.fit_tyre_curve`): it needs
the ground speed.
"""
from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Any

import numpy as np

from .identify import Estimate
from .validate import Recording, Series, STAMP_TOLERANCE_S
from ..params.model_params import ModelParams

#: Physics step the servo is fitted at, s (the simulator's default).
SERVO_STEP_S = 1e-3
#: Dead times searched, s.
MAX_DEAD_TIME_S = 0.15
#: Coasting: at least this long (s) after the torque command went to zero, straight, rolling.
COAST_SETTLE_S = 0.15
COAST_MIN_S = 0.5
COAST_MAX_STEERING_RAD = 0.01
COAST_MIN_SPEED_M_S = 0.3
#: Steering steps for J_z: a commanded jump of at least this (rad) within one command, at
#: least this speed (m/s); the yaw rate compared from STEP_BEFORE_S before the step to
#: STEP_AFTER_S after it, the model started from the measured state there.
STEP_MIN_RAD = 0.02
STEP_MIN_SPEED_M_S = 1.0
STEP_BEFORE_S, STEP_AFTER_S = 0.05, 0.6
#: Torque steps for the motor lag: the summed command jumps by at least this (N m) at
#: at least this speed (m/s); a_x compared from TORQUE_BEFORE_S before to TORQUE_AFTER_S
#: after; lags searched up to MAX_MOTOR_LAG_S.
TORQUE_STEP_MIN_NM = 0.04
TORQUE_BEFORE_S, TORQUE_AFTER_S = 0.05, 0.15
#: A replay from a measured state settles this long before it is compared (s): the
#: encoders' quantised wheel speeds start it with a wrong slip (a_x off by 1.5 m/s^2 for
#: the first 5 ms of the realistic car).
REPLAY_SETTLE_S = 0.02
MAX_MOTOR_LAG_S = 0.2
#: J_z searched within this factor of the assumed one either way.
YAW_INERTIA_RANGE = 4.0
#: Relative error J_z takes from what the replay does not know at a step's start (the
#: side slip without odom, encoder-quantised wheel speeds): measured -0.3 % to +0.02 %
#: with odom, -1.3 % to +0.4 % without, on two cars (test_identify_plant.py).
YAW_INERTIA_MODEL_ERROR = 0.02


@dataclass(frozen=True)
class ServoFit:
    """The fitted servo: estimates by parameter name, reasons for what was not."""

    estimates: dict[str, Estimate]
    reasons: dict[str, str]
    rms_rad: float


def held(series_t: np.ndarray, series_y: np.ndarray, t: np.ndarray
         ) -> tuple[np.ndarray, np.ndarray]:
    """Return the values held from each sample at ``t`` (s), and their age (inf before one)."""
    k = np.searchsorted(series_t, t + STAMP_TOLERANCE_S, side='right') - 1
    before = k < 0
    k = np.clip(k, 0, series_t.size - 1)
    return series_y[k], np.where(before, np.inf, t - series_t[k])


#: A measured angle equal to the held command at this share of its samples is taken for
#: the command logged as the angle, where the assumed car has a servo (no real servo
#: matches its command to the last bit while the command moves).
COMMAND_LOGGED_SHARE = 0.95


def command_logged_share(rec: Recording) -> float:
    """Share of the measured steering's samples that equal the held command (0: none)."""
    cmd_s, meas = rec.series.get('steering'), rec.series.get('steering_measured')
    if cmd_s is None or meas is None or meas.t.size < 20 or np.ptp(cmd_s.y[:, 0]) < 1e-3:
        return 0.0
    held_cmd, _ = held(cmd_s.t, cmd_s.y[:, 0], meas.t)
    return float(np.mean(np.abs(meas.y[:, 0] - held_cmd) < 1e-9))


def steering_is_command(rec: Recording, params: ModelParams) -> str:
    """
    Say whether the bag's measured steering is the command logged as the angle ('' if not).

    Only where the assumed car has a servo that would show: an ideal servo's angle is its
    command, and the servo fit then finds it.
    """
    share = command_logged_share(rec)
    if share < COMMAND_LOGGED_SHARE or params.steering_servo.ideal:
        return ''
    s = params.steering_servo
    return (f'the measured steering equals the command at {100 * share:.0f} % of its '
            f'samples (the command logged as the angle?): the front slip angles take the '
            f"assumed car's servo (dead time {s.dead_time:g} s, lag {s.time_constant:g} s, "
            f'bias {s.bias:g} rad, dead band {s.dead_band:g} rad), not fitted')


def ideal_servo_note(rec: Recording, params: ModelParams) -> str:
    """
    Return what a refused C_f adds where the angle equals the command and no servo is assumed.

    '' where the angle differs from the command, or the assumed car has a servo (then
    :func:`steering_is_command` says it).
    """
    if not params.steering_servo.ideal or command_logged_share(rec) < COMMAND_LOGGED_SHARE:
        return ''
    return ('; the measured steering equals the command (the command logged as the angle?) '
            "and the assumed servo is ideal: a real servo's bias or dead band moves every "
            "front slip angle (give --params with the car's servo, or log the achieved angle)")


def fit_servo(rec: Recording, params: ModelParams) -> ServoFit:
    """Fit the steering servo to the commanded and measured angle of a recording."""
    from scipy.optimize import least_squares

    from ..core.solver.actuators import (actuator_settings, C_STEER_BAND, C_STEER_BIAS,
                                         C_STEER_DELAY, C_STEER_RATE, C_STEER_T, servo_response)

    names = ('actuators.steering.dead_time', 'actuators.steering.time_constant',
             'actuators.steering.rate_limit', 'actuators.steering.bias',
             'actuators.steering.dead_band')
    cmd_s, meas = rec.series['steering'], rec.series.get('steering_measured')
    if meas is None or meas.t.size < 20:
        return ServoFit({}, dict.fromkeys(names, 'no measured steering angle '
                                          '(steering_measured)'), math.nan)
    if why := steering_is_command(rec, params):
        return ServoFit({}, dict.fromkeys(names, why), math.nan)
    h = SERVO_STEP_S
    t0 = max(cmd_s.t[0], meas.t[0])
    t1 = meas.t[-1]
    n = int((t1 - t0) / h)
    cmd, _ = held(cmd_s.t, cmd_s.y[:, 0], t0 + h * np.arange(n))
    inside = (meas.t >= t0) & (meas.t <= t0 + n * h)
    tm, ym = meas.t[inside], meas.y[inside, 0]
    idx = np.clip(np.round((tm - t0) / h).astype(int), 0, n)
    if np.ptp(cmd) < 1e-3:
        return ServoFit({}, dict.fromkeys(names, 'the steering command never moved'), math.nan)
    c = actuator_settings(params, h)
    out = np.empty(n + 1)
    start = float(ym[0])

    def model(theta: np.ndarray, delay: int) -> np.ndarray:
        c[C_STEER_DELAY] = delay
        c[C_STEER_T], c[C_STEER_BIAS], c[C_STEER_BAND] = theta[0], theta[1], theta[2]
        c[C_STEER_RATE] = 1.0 / theta[3] if theta[3] > 0.0 else math.inf
        servo_response(cmd, c, h, start, out)
        return out[idx]

    def residual(theta: np.ndarray, delay: int) -> np.ndarray:
        return model(theta, delay) - ym

    lo, hi = np.array([0.0, -0.1, 0.0, 0.0]), np.array([1.0, 0.1, 0.05, 10.0])
    rates = np.abs(np.diff(ym) / np.diff(tm))
    fastest = float(np.max(rates)) if rates.size else 0.0
    bias0 = float(np.median(ym - held(cmd_s.t, cmd_s.y[:, 0], tm)[0]))
    # two starts at each dead time: rate-limited at the fastest measured rate, and not
    starts = [np.clip([0.02, bias0, 0.0, 1.0 / max(fastest, 0.1)], lo, hi),
              np.clip([0.02, bias0, 0.0, 0.0], lo, hi)]
    fits: dict[int, Any] = {}

    def fit_at(delay: int) -> None:
        if delay in fits or delay < 0 or delay * h > MAX_DEAD_TIME_S + 1e-12:
            return
        best_r = None
        for x0 in starts:
            r = least_squares(residual, x0, bounds=(lo, hi), args=(delay,),
                              x_scale=[0.01, 0.001, 0.001, 0.1], method='trf')
            if best_r is None or r.cost < best_r.cost:
                best_r = r
        fits[delay] = best_r

    coarse = 5
    for delay in range(0, int(MAX_DEAD_TIME_S / h) + 1, coarse):
        fit_at(delay)
    first = min(fits, key=lambda d: fits[d].cost)
    for delay in range(first - coarse + 1, first + coarse):
        fit_at(delay)

    def polish(delay: int):
        return least_squares(residual, fits[delay].x, bounds=(lo, hi), args=(delay,),
                             x_scale=[0.01, 0.001, 0.001, 0.1], method='trf', ftol=1e-14,
                             xtol=1e-14, gtol=1e-14)

    rss = {d: float(2.0 * r.cost) for d, r in fits.items()}
    # the dead times within reach of the best polished too: the F-test below compares
    # converged fits, not the tolerances of unfinished ones
    near_best = min(rss.values()) * 10.0 + ym.size * 1e-12
    polished = {d: polish(d) for d, v in rss.items() if v <= near_best}
    rss.update({d: float(2.0 * r_d.cost) for d, r_d in polished.items()})
    best = min(rss, key=rss.get)
    if best not in polished:
        polished[best] = polish(best)
    r = polished[best]
    rss[best] = float(2.0 * r.cost)
    # residuals of a fit are correlated (a model error is smooth, not white): the
    # intervals count the independent samples, n (1 - rho) / (1 + rho) at lag-1
    # autocorrelation rho, not n
    res = r.fun
    rho = float(np.dot(res[1:], res[:-1]) / max(np.dot(res, res), 1e-300))
    rho = min(max(rho, 0.0), 0.999)
    n_eff = max(ym.size * (1.0 - rho) / (1.0 + rho), 6.0)
    dof = max(n_eff - 5.0, 1.0)
    s2 = max(rss[best] / ym.size * ym.size / dof, 1e-30)
    # (residuals below 1 nrad RMS are exact: between them round-off decides, not the data;
    # an ideal servo sampled every 10 ms fitted a 1 ms dead time +- 0.5 ms without this)
    bound = rss[best] * (1.0 + 3.84 / dof) + ym.size * 1e-18
    near = [d for d, v in rss.items() if v <= bound]
    # the region of dead times the data allow, followed to its ends (an ideal servo
    # sampled every 10 ms fits every dead time from 0 to 9 ms exactly)
    grown = True
    while grown:
        grown = False
        for d in (min(near) - 1, max(near) + 1):
            if d not in rss and 0 <= d <= int(MAX_DEAD_TIME_S / h):
                fit_at(d)
                polished[d] = polish(d)
                rss[d] = float(2.0 * polished[d].cost)
                if rss[d] <= bound:
                    near.append(d)
                    grown = True
    # the shortest of them, and an interval over all: what the data cannot tell apart is
    # not resolved (the demo's ideal servo fitted 8 +- 4 ms, then 1 +- 0.5 ms, without)
    chosen = min(near)
    r = polished[chosen] if chosen in polished else polish(chosen)
    # and no better than the commands' times are known (a sim-time bag placed by the
    # states' log order: to a state period either way)
    timing = rec.command_time_resolution_s
    dead_ci = max(0.5 * h, (max(near) - min(near)) * h, timing)
    est = {names[0]: Estimate(chosen * h, dead_ci)}
    best = chosen
    reasons: dict[str, str] = {}
    jac = r.jac
    try:
        cov = s2 * np.linalg.pinv(jac.T @ jac)
    except np.linalg.LinAlgError:
        cov = np.full((4, 4), np.inf)
    half = 1.96 * np.sqrt(np.clip(np.diag(cov), 0.0, None))
    # round-off of a noise-free fit: 1e-7 rad, far below what a servo resolves
    half = np.maximum(half, 1e-7 + 1e-6 * np.abs(r.x))
    tau, bias, band, inv_rate = r.x
    # fitted on 1 ms steps against commands placed to a step: a lag below half a step is
    # not resolved (the demo's ideal servo fitted 0.2 ms +- 1e-9 without this floor)
    est[names[1]] = Estimate(float(tau), float(max(half[0], 0.5 * h, timing)))
    est[names[3]] = Estimate(float(bias), float(half[1]))
    # the limit is identified where the servo without it would have moved faster
    free = np.array([tau, bias, band, 0.0])
    model(free, best)
    unlimited = float(np.max(np.abs(np.diff(out)))) / h
    if inv_rate <= 1e-6 or unlimited <= 1.02 / inv_rate or np.linalg.norm(jac[:, 3]) < 1e-9:
        reasons[names[2]] = (f'the servo never reached its rate limit (fastest measured '
                             f'{fastest:.3g} rad/s)')
    elif timing > 0.0 and float(np.max(np.abs(np.diff(cmd)))) * inv_rate <= timing:
        reasons[names[2]] = (f'the command times are known to {1e3 * timing:.3g} ms only: '
                             f'a rate limit of {1.0 / inv_rate:.3g} rad/s moves the largest '
                             'step within that')
    else:
        rate = 1.0 / inv_rate
        # the interval of 1/rate mapped through 1/x (the upper end can be infinite)
        lo_r = 1.0 / (inv_rate + half[3])
        hi_r = 1.0 / (inv_rate - half[3]) if inv_rate > half[3] else math.inf
        est[names[2]] = Estimate(rate, float(max(rate - lo_r, hi_r - rate)))
    if np.linalg.norm(jac[:, 2]) < 1e-9:
        reasons[names[4]] = 'no steering reversal small enough to show a dead band'
    else:
        est[names[4]] = Estimate(float(band), float(half[2]))
    return ServoFit(est, reasons, math.sqrt(rss[best] / ym.size))


def fit_rolling_resistance(rec: Recording, params: ModelParams) -> tuple[Estimate | None, str]:
    """
    Return f_r from the coasting segments of a recording (or None and the reason).

    The measured deceleration is the IMU's a_x where there is one, else the slope of the
    odometry's v_x; the model's deceleration at the segment's speed is linear in f_r.
    """
    from dataclasses import replace

    from ..core.loop.stepping import SteppingSession
    from ..core.model.vehicle import VX

    s = rec.series
    tq, steer = s['torques'], s['steering']
    imu, od = s.get('imu'), s.get('odom')
    if imu is None and od is None:
        return None, 'needs an IMU or odom to measure the deceleration'
    zero = np.all(tq.y == 0.0, axis=1)
    # start of each run of zero-torque commands, and its end (the next non-zero one)
    segments = []
    k = 0
    while k < zero.size:
        if zero[k]:
            j = k
            while j + 1 < zero.size and zero[j + 1]:
                j += 1
            end = tq.t[j + 1] if j + 1 < zero.size else max(
                x.t[-1] for x in (imu, od) if x is not None)
            segments.append((tq.t[k] + COAST_SETTLE_S + params.motor.dead_time +
                             5.0 * params.motor.time_constant, end))
            k = j + 1
        else:
            k += 1
    decel, speed = [], []
    for a, b in segments:
        if b - a < COAST_MIN_S:
            continue
        sel_s = (steer.t >= a) & (steer.t <= b)
        if np.any(np.abs(steer.y[sel_s, 0]) > COAST_MAX_STEERING_RAD) or \
                abs(held(steer.t, steer.y[:, 0], np.array([a]))[0][0]) > COAST_MAX_STEERING_RAD:
            continue
        if od is not None:
            sel = (od.t >= a) & (od.t <= b)
            v = od.y[sel, 3]
            if sel.sum() < 10 or v.min() < COAST_MIN_SPEED_M_S:
                continue
            slope, _ = np.polyfit(od.t[sel], v, 1)
            m_dec = -slope
            if imu is not None:
                sel_i = (imu.t >= a) & (imu.t <= b)
                m_dec = -float(np.mean(imu.y[sel_i, 1])) if sel_i.sum() > 10 else m_dec
            decel.append((m_dec, float(np.std(np.diff(v))) if imu is None else
                          float(np.std(imu.y[(imu.t >= a) & (imu.t <= b), 1])),
                          int(sel.sum())))
            speed.append(float(np.mean(v)))
        else:
            # sensors only: the encoders' speed times the rolling radius
            enc = s.get('wheel_encoders')
            if enc is None:
                continue
            radius = 0.5 * (params.front_static_radius + params.rear_static_radius)
            sel_e = (enc.t >= a) & (enc.t <= b)
            v = enc.y[sel_e].mean(axis=1) * radius
            sel_i = (imu.t >= a) & (imu.t <= b)
            if sel_i.sum() < 10 or v.size < 2 or v.min() < COAST_MIN_SPEED_M_S:
                continue
            decel.append((-float(np.mean(imu.y[sel_i, 1])),
                          float(np.std(imu.y[sel_i, 1])), int(sel_i.sum())))
            speed.append(float(np.mean(v)))
    if not decel:
        return None, (f'no coasting: zero torque for {COAST_MIN_S:g} s, straight, above '
                      f'{COAST_MIN_SPEED_M_S:g} m/s')
    probe = 0.01
    q = replace(params, vehicle=replace(params.vehicle, rolling_resistance=probe))
    values, weights = [], []
    for (d, sd, n), v in zip(decel, speed):
        # the model coasting from v: its deceleration once the wheels have settled
        car = SteppingSession(q, 1e-3, v, 10.0)
        car.advance_to(0.2)
        v0 = float(car.state(0)[VX])
        car.advance_to(0.5)
        per = (v0 - float(car.state(0)[VX])) / 0.3 / probe     # m/s^2 per unit f_r
        values.append(d / per)
        weights.append(n / max(sd / per, 1e-9) ** 2)
    w = np.array(weights)
    value = float(np.sum(w * np.array(values)) / w.sum())
    ci = float(1.96 / math.sqrt(w.sum()))
    return Estimate(value, ci), ''


def _step_windows(rec: Recording, radius_m: float) -> list[tuple[float, float, float]]:
    """Return (t0, step time, t1) of each steering step the yaw rate can be compared over."""
    s = rec.series
    steer = s['steering']
    gyro = s['imu'] if 'imu' in s else s.get('odom')
    if gyro is None:
        return []
    out: list[tuple[float, float, float]] = []
    jumps = np.nonzero(np.abs(np.diff(steer.y[:, 0])) >= STEP_MIN_RAD)[0] + 1
    end = min(float(gyro.t[-1]), float(steer.t[-1]) + 1.0)
    for k in jumps:
        ts = float(steer.t[k])
        t0, t1 = ts - STEP_BEFORE_S, ts + STEP_AFTER_S
        if t0 < float(gyro.t[0]) or t1 > end or (out and t0 < out[-1][2]):
            continue
        if _speed_at(rec, t0, radius_m) >= STEP_MIN_SPEED_M_S:
            out.append((t0, ts, t1))
    return out


def fit_yaw_inertia(rec: Recording, params: ModelParams,
                    command_timeout_s: float = 0.5) -> tuple[Estimate | None, str]:
    """
    J_z (kg m^2) from the yaw-rate responses to steering steps, with a 95 % interval.

    :func:`_windowed_fit` in log J_z (within :data:`YAW_INERTIA_RANGE` and what the
    model takes), the yaw rate from the IMU, else odom. None and the reason where there
    is no step or the data cannot tell.
    """
    from dataclasses import replace as dc_replace

    from ..core.model.vehicle import YAW_RATE
    from ..params.validation import DYNAMIC_INDEX_RANGE

    windows = _step_windows(rec, params.front_static_radius)
    if not windows:
        return None, (f'no steering step (>= {STEP_MIN_RAD:g} rad at >= '
                      f'{STEP_MIN_SPEED_M_S:g} m/s, with a yaw-rate measurement after it)')
    s = rec.series
    gyro, col = (s['imu'], 0) if 'imu' in s else (s['odom'], 5)
    veh = params.vehicle
    j0 = veh.yaw_inertia
    index = j0 / (veh.mass * veh.cog_to_front_axle * veh.cog_to_rear_axle)
    # within the factor, and within what the model takes (J_z / (m l_f l_r))
    lo = max(-math.log(YAW_INERTIA_RANGE), math.log(DYNAMIC_INDEX_RANGE[0] / index) + 1e-6)
    hi = min(math.log(YAW_INERTIA_RANGE), math.log(DYNAMIC_INDEX_RANGE[1] / index) - 1e-6)

    def with_j(p: ModelParams, q: float) -> ModelParams:
        return dc_replace(p, vehicle=dc_replace(p.vehicle, yaw_inertia=j0 * math.exp(q)))

    fit = _windowed_fit(rec, params, windows, gyro, col, lambda rp: rp.x[:, YAW_RATE],
                        with_j, lo, hi, command_timeout_s)
    if fit is None:
        return None, 'no steering step with yaw-rate samples before and after it'
    q, ci_log, edge = fit
    value = j0 * math.exp(q)
    if edge:
        return None, (f'the steps cannot tell: the best J_z is at the edge of the search '
                      f'({value:.4g} kg m^2; the tyre curve assumed may be off)')
    return Estimate(value, value * (math.expm1(ci_log) + YAW_INERTIA_MODEL_ERROR)), ''


def _speed_at(rec: Recording, t: float, radius_m: float) -> float:
    """Return the measured speed at t (odom, else the encoders' mean times the radius)."""
    s = rec.series
    if 'odom' in s:
        od = s['odom']
        return float(np.hypot(np.interp(t, od.t, od.y[:, 3]), np.interp(t, od.t, od.y[:, 4])))
    if 'wheel_encoders' in s:
        enc = s['wheel_encoders']
        return float(np.mean([np.interp(t, enc.t, enc.y[:, j]) for j in range(4)])) * radius_m
    return 0.0


def _windowed_fit(rec: Recording, params: ModelParams, windows, sensor: Series,
                  measured_col: int, model_signal, set_value, lo: float, hi: float,
                  command_timeout_s: float, free_gain: bool = False
                  ) -> tuple[float, float, bool] | None:
    """
    Fit one parameter by replaying windows of a recording from their measured states.

    ``windows`` (t0, t_step, t1): each replayed from the state measured at t0, the
    actuators settled on the commands then (:func:`~.validate.replay`); the sensor's
    column ``measured_col`` against ``model_signal(replay)``, both as their change from
    before the step (a bias drops out), from :data:`REPLAY_SETTLE_S` after t0;
    ``set_value(params, q)`` is the car at q in [lo, hi]. Least squares by a bounded
    search; the 95 % half-width from the residuals' curvature, the sample count cut to
    the independent samples their lag-1 correlation leaves. With ``free_gain`` the
    model's responses are scaled by the gain that fits them best: the timing alone is
    fitted, not the amplitude. Returns (q, half-width, at an edge of the search), or
    None without a usable window.
    """
    from scipy.optimize import minimize_scalar

    from .validate import replay

    imu = sensor
    measured = []
    for t0, ts, t1 in windows:
        m = (imu.t >= t0 + REPLAY_SETTLE_S) & (imu.t <= t1)
        base = imu.t[m] < ts
        if np.count_nonzero(base) < 1 or np.count_nonzero(~base) < 5:
            continue
        y = imu.y[m, measured_col]
        measured.append((t0, t1, imu.t[m], y - float(np.mean(y[base])), base))
    if not measured:
        return None

    def residual(q: float) -> np.ndarray:
        p = set_value(params, q)
        sim, meas = [], []
        for t0, t1, tm, dy, base in measured:
            rp = replay(p, rec, t0, t1, math.inf, command_timeout_s, settled=True)
            y_sim = np.interp(tm, rp.t, model_signal(rp))
            sim.append(y_sim - float(np.mean(y_sim[base])))
            meas.append(dy)
        ys, ym = np.concatenate(sim), np.concatenate(meas)
        if free_gain:
            ys = ys * (float(ys @ ym) / max(float(ys @ ys), 1e-300))
        return ys - ym

    sol = minimize_scalar(lambda q: float(np.sum(residual(q) ** 2)), bounds=(lo, hi),
                          method='bounded', options={'xatol': 1e-6 * max(hi - lo, 1e-9)})
    q = float(sol.x)
    edge = q < lo + 0.02 * (hi - lo) or q > hi - 0.02 * (hi - lo)
    e = residual(q)
    h = 1e-3 * (hi - lo)
    qa, qb = max(q - h, lo), min(q + h, hi)
    jac = (residual(qb) - residual(qa)) / (qb - qa)
    n = e.size
    rho = float(np.corrcoef(e[:-1], e[1:])[0, 1]) if n > 3 and np.std(e) > 0 else 0.0
    rho = min(max(rho, 0.0), 0.99)
    n_eff = max(n * (1 - rho) / (1 + rho), 2.0)
    s2 = float(e @ e) / max(n - 1, 1)
    ci = 1.959963984540054 * math.sqrt(s2 / max(float(jac @ jac), 1e-300) * n / n_eff)
    return q, ci, edge


def fit_motor_lag(rec: Recording, params: ModelParams,
                  command_timeout_s: float = 0.5) -> tuple[Estimate | None, str]:
    """
    Fit the motors' lag ``actuators.motor.time_constant`` (s) to a_x after torque steps.

    The IMU's a_x against the model's, each torque step replayed from the state measured
    before it; needs an IMU whose samples come faster than the lag (else the reason). The
    motors' dead time is the assumed car's; where it gives none, the interval adds how far
    the lag moves with one an IMU period long (the IMU cannot tell a delay that short
    from a lag).
    """
    from dataclasses import replace as dc_replace

    s = rec.series
    if 'imu' not in s:
        return None, 'no IMU: the lag is seen in a_x'
    tq = s['torques']
    total = tq.y.sum(axis=1)
    jumps = np.nonzero(np.abs(np.diff(total)) >= TORQUE_STEP_MIN_NM)[0] + 1
    imu = s['imu']
    windows: list[tuple[float, float, float]] = []
    for k in jumps:
        ts = float(tq.t[k])
        t0, t1 = ts - TORQUE_BEFORE_S, ts + TORQUE_AFTER_S
        if t0 < float(imu.t[0]) or t1 > float(imu.t[-1]) or (windows and t0 < windows[-1][2]):
            continue
        if _speed_at(rec, t0, params.front_static_radius) >= STEP_MIN_SPEED_M_S:
            windows.append((t0, ts, t1))
    if not windows:
        return None, (f'no torque step (>= {TORQUE_STEP_MIN_NM:g} N m summed at >= '
                      f'{STEP_MIN_SPEED_M_S:g} m/s, with IMU samples after it)')

    def with_lag(p: ModelParams, q: float) -> ModelParams:
        return dc_replace(p, motor=dc_replace(p.motor, time_constant=q))

    # the timing alone: an amplitude the assumed car gets wrong (a mass, a motor envelope
    # the file does not have: 74 +- 12 ms for a 10 ms lag) is no lag
    fit = _windowed_fit(rec, params, windows, imu, 1, lambda rp: rp.ax, with_lag, 0.0,
                        MAX_MOTOR_LAG_S, command_timeout_s, free_gain=True)
    if fit is None:
        return None, 'no torque step with IMU samples before and after it'
    value, ci, edge = fit
    period = float(np.median(np.diff(imu.t)))
    # a dead time within an IMU period looks like lag: where the file gives none, the
    # interval adds the change with one a period long (the docs' car: a 10 ms lag behind
    # 5 ms the file does not know fitted 10.8 +- 0.2 ms without this)
    if params.motor.dead_time == 0.0:
        later = dc_replace(params, motor=dc_replace(params.motor, dead_time=period))
        other = _windowed_fit(rec, later, windows, imu, 1, lambda rp: rp.ax, with_lag, 0.0,
                              MAX_MOTOR_LAG_S, command_timeout_s, free_gain=True)
        if other is not None:
            ci += abs(other[0] - value)
    if edge and value > 0.5 * MAX_MOTOR_LAG_S:
        return None, (f'the steps cannot tell: the best lag is at the edge of the search '
                      f'({value:.3g} s)')
    if value + ci < period:
        return None, (f'the IMU samples every {1e3 * period:.3g} ms, slower than the lag '
                      f'(below {1e3 * (value + ci):.3g} ms): it cannot be resolved')
    return Estimate(value, ci), ''


def with_estimates(params: ModelParams, est: dict[str, Estimate]) -> ModelParams:
    """
    Return the car with the estimates that differ from it (J_z is fitted on that servo).

    An estimate whose interval holds the assumed value leaves it: the data do not say it
    differs (a 1 ms dead time +- 4.5 ms against an ideal servo's 0 is no news).
    """
    from ..params.flat_keys import from_flat, to_flat

    flat = to_flat(params)
    flat.update({k: float(e.value) for k, e in est.items()
                 if k in flat and flat[k] is not None and not k.startswith('tyre.c')
                 and abs(float(e.value) - float(flat[k])) > e.ci95})
    # the tyre curve as one: its three coefficients together (a file's surface has none)
    curve = ('tyre.c1', 'tyre.c2', 'tyre.c3')
    if all(k in est for k in curve):
        t = params.tyre
        if any(abs(est[k].value - v) > est[k].ci95 for k, v in zip(curve, (t.c1, t.c2, t.c3))):
            flat.update({k: float(est[k].value) for k in curve})
    return from_flat(flat)


def identify_plant(rec: Recording, params: ModelParams) -> tuple[dict[str, Estimate],
                                                                 dict[str, str]]:
    """Return every plant estimate this version makes, and a reason for each it could not."""
    servo = fit_servo(rec, params)
    est = dict(servo.estimates)
    reasons = dict(servo.reasons)
    f_r, why = fit_rolling_resistance(rec, params)
    if f_r is not None:
        est['vehicle.rolling_resistance'] = f_r
    else:
        reasons['vehicle.rolling_resistance'] = why
    lag, why = fit_motor_lag(rec, with_estimates(params, est))
    if lag is not None:
        est['actuators.motor.time_constant'] = lag
    else:
        reasons['actuators.motor.time_constant'] = why
    j_z, why = fit_yaw_inertia(rec, with_estimates(params, est))
    if j_z is not None:
        est['vehicle.yaw_inertia'] = j_z
    else:
        reasons['vehicle.yaw_inertia'] = why
    return est, reasons


def refit_on_curve(rec: Recording, params: ModelParams, est: dict[str, Estimate],
                   curve: dict[str, Estimate]) -> dict[str, Estimate]:
    """
    Return the plant's estimates with the motor lag and J_z fitted again on a tyre curve.

    Both replays run on the tyre the car is assumed to have, and both take up what it
    gets wrong: on the docs' car (wet, the default file's dry curve assumed) the lag came
    out 26 ms (10 ms) and J_z 0.0696 +- 0.0021 (0.062). On the fitted curve, each
    interval adds how far the value moves with c2 at its interval's ends (the initial
    slope c1 c2 - c3 the transients feel).
    """
    out = dict(est)
    fits = (('actuators.motor.time_constant', fit_motor_lag),
            ('vehicle.yaw_inertia', fit_yaw_inertia))
    for key, fit in fits:
        if key not in out:
            continue
        others = {k: e for k, e in out.items() if k != key}
        value, _ = fit(rec, with_estimates(params, {**others, **curve}))
        if value is None:
            continue
        moved = 0.0
        c2 = curve['tyre.c2']
        for sign in (-1.0, 1.0):
            ends = {**curve, 'tyre.c2': Estimate(c2.value + sign * c2.ci95, 0.0)}
            other, _ = fit(rec, with_estimates(params, {**others, **ends}))
            if other is not None:
                moved = max(moved, abs(other.value - value.value))
        out[key] = Estimate(value.value, value.ci95 + moved)
    return out
