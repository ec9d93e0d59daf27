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
  measured deceleration against the model's at the same speed, which is linear in f_r.

Each estimate has a 95 % interval or a one-line reason; what this version does not
identify says so.
"""
from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Any

import numpy as np

from .identify import Estimate
from .validate import Recording, STAMP_TOLERANCE_S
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
#: What this version does not identify, and why (one line each).
NOT_IDENTIFIED = {
    'actuators.motor.time_constant': 'not identified by this version (needs a_x against '
                                     'the summed torque from an IMU faster than the lag)',
    'tyre.c1': 'not identified by this version (needs runs past the friction peak and a '
               'ground-speed measurement)',
    'vehicle.yaw_inertia': 'not identified by this version (needs step steers and the '
                           'tyre curve)',
}


@dataclass(frozen=True)
class ServoFit:
    """The fitted servo: estimates by parameter name, reasons for what was not."""

    estimates: dict[str, Estimate]
    reasons: dict[str, str]
    rms_rad: float


def _held(series_t: np.ndarray, series_y: np.ndarray, t: np.ndarray) -> np.ndarray:
    k = np.searchsorted(series_t, t + STAMP_TOLERANCE_S, side='right') - 1
    return series_y[np.clip(k, 0, series_t.size - 1)]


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
    h = SERVO_STEP_S
    t0 = max(cmd_s.t[0], meas.t[0])
    t1 = meas.t[-1]
    n = int((t1 - t0) / h)
    cmd = _held(cmd_s.t, cmd_s.y[:, 0], t0 + h * np.arange(n))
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
    bias0 = float(np.median(ym - _held(cmd_s.t, cmd_s.y[:, 0], tm)))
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
    rss = {d: float(2.0 * r.cost) for d, r in fits.items()}
    best = min(rss, key=rss.get)
    r = least_squares(residual, fits[best].x, bounds=(lo, hi), args=(best,),
                      x_scale=[0.01, 0.001, 0.001, 0.1], method='trf', ftol=1e-14,
                      xtol=1e-14, gtol=1e-14)     # polished at the best dead time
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
    bound = rss[best] * (1.0 + 3.84 / dof) + 1e-24
    near = [d for d, v in rss.items() if v <= bound]
    # and no better than the commands' times are known (a sim-time bag: to a state
    # period either way; the demo's ideal servo fitted 4-9 ms on it)
    timing = rec.command_time_resolution_s
    dead_ci = max(0.5 * h, 0.5 * (max(near) - min(near)) * h, timing)
    est = {names[0]: Estimate(best * h, dead_ci)}
    reasons: dict[str, str] = {}
    jac = r.jac
    try:
        cov = s2 * np.linalg.pinv(jac.T @ jac)
    except np.linalg.LinAlgError:
        cov = np.full((4, 4), np.inf)
    half = 1.96 * np.sqrt(np.clip(np.diag(cov), 0.0, None))
    half = np.maximum(half, 1e-9 + 1e-6 * np.abs(r.x))     # round-off of a noise-free fit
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
                abs(_held(steer.t, steer.y[:, 0], np.array([a]))[0]) > COAST_MAX_STEERING_RAD:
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
    reasons.update(NOT_IDENTIFIED)
    return est, reasons
