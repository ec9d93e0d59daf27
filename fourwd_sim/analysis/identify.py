"""
``fourwd-sim identify``: fit the linear model, the friction slope and the tyre curve.

The axle cornering stiffnesses (and lever arms) come from steady-state
cornering, the friction curve's initial slope c from straight acceleration,
the whole curve (c1, c2, c3) from straight runs whose wheels slip past the
friction peak, each with a 95 % confidence interval.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
import math
from pathlib import Path

import numpy as np
from scipy.optimize import least_squares

from ..errors import FourWDError
from ..params.flat_keys import ros_params_yaml, to_flat
from ..params.model_params import ModelParams

Z95 = 1.959963984540054
#: Relative error the steady axle balance of :func:`axle_forces` leaves in a
#: cornering stiffness: it takes one slip angle per axle (the wheels' differ across
#: the track) and the left and right wheels' lateral forces as equal (measured:
#: <= 0.45 % on three cars, two surfaces, a_y up to 3.8 m/s^2; test_identify.py).
AXLE_MODEL_ERROR = 0.005


@dataclass(frozen=True)
class Estimate:
    """A fitted value with its 95 % confidence half-width."""

    value: float
    ci95: float


def _steady(v: np.ndarray, delta: np.ndarray, a: float, b: float, lf: float, lr: float):
    """beta, r of Eq. 3.27-3.28 (a = C_f/m, b = C_r/m; J_z cancels)."""
    a11 = -(a + b) / v
    a12 = -1.0 + (b * lr - a * lf) / v ** 2
    a21 = b * lr - a * lf
    a22 = -(b * lr ** 2 + a * lf ** 2) / v
    b1, b2 = a / v * delta, a * lf * delta
    det = a11 * a22 - a12 * a21
    beta = (-b1 * a22 + a12 * b2) / det
    r = (-a11 * b2 + a21 * b1) / det
    return beta, r


def fit_cornering(v, delta, beta, r, mass: float, lf: float | None = None,
                  lr: float | None = None) -> dict[str, Estimate]:
    """Least squares on relative errors of beta and r; lever arms fitted if not given."""
    v, delta, beta, r = (np.asarray(x, dtype=float) for x in (v, delta, beta, r))
    keep = np.abs(delta) > 1e-6
    v, delta, beta, r = v[keep], delta[keep], beta[keep], r[keep]
    if v.size < 2:
        raise FourWDError('identify: need at least 2 steady-state cornering points')
    fit_arms = lf is None or lr is None
    sb = np.maximum(np.abs(beta), 1e-3 * np.max(np.abs(beta)))
    sr = np.maximum(np.abs(r), 1e-3 * np.max(np.abs(r)))

    def unpack(q):
        return (q[0], q[1], q[2], q[3]) if fit_arms else (q[0], q[1], lf, lr)

    def res(q):
        bb, rr = _steady(v, delta, *unpack(q))
        return np.concatenate([(bb - beta) / sb, (rr - r) / sr])

    best = None
    starts = ([(x, y, p, s) for x in (50, 300, 2000) for y in (50, 300, 2000)
               for p in (0.1, 0.5) for s in (0.1, 0.5)] if fit_arms
              else [(x, y) for x in (30, 300, 3000) for y in (30, 300, 3000)])
    for q0 in starts:
        try:
            sol = least_squares(res, q0, bounds=(1e-6, np.inf), x_scale='jac')
        except ValueError:
            continue
        if best is None or sol.cost < best.cost:
            best = sol
    assert best is not None
    dof = max(best.fun.size - best.x.size, 1)
    s2 = 2 * best.cost / dof
    try:
        cov = np.linalg.inv(best.jac.T @ best.jac) * s2
        ci = Z95 * np.sqrt(np.maximum(np.diag(cov), 0.0))
    except np.linalg.LinAlgError:
        ci = np.full(best.x.size, np.inf)
    out = {'front_axle_cornering_stiffness': Estimate(best.x[0] * mass, ci[0] * mass),
           'rear_axle_cornering_stiffness': Estimate(best.x[1] * mass, ci[1] * mass)}
    if fit_arms:
        out['cog_to_front_axle'] = Estimate(best.x[2], ci[2])
        out['cog_to_rear_axle'] = Estimate(best.x[3], ci[3])
    out['_max_rel_residual'] = Estimate(float(np.max(np.abs(best.fun))), 0.0)
    return out


def _drive_forces(rows: list[dict], params: ModelParams) -> tuple[np.ndarray, np.ndarray]:
    """
    Per steady segment: the front wheels' drive force S_f (N) and the yaw balance's known side.

    The known side is J_z r_dot + w/2 (dF_f cos(delta) + dF_r) (N m), dF an axle's left
    minus right drive force, the forces from the segment's mean torques over the static
    radii less the rolling resistance; zero where a row has no torques.
    """
    veh = params.vehicle
    v = np.array([r['v'] for r in rows])
    delta = np.radians([r['delta_deg'] for r in rows])
    yaw_rate = np.array([r['r'] for r in rows])
    r_dot = np.array([r.get('r_dot', 0.0) for r in rows])
    radius = np.array(params.static_radii)
    # the wheels' loads with the quasi-static lateral transfer m a_y h / w (split by the
    # roll stiffness, as the model's): the outer wheels' larger rolling resistance is a
    # yaw moment (-0.44 % and +0.47 % on C_f and C_r of the realistic car without it)
    shift = veh.mass * yaw_rate * v * veh.cog_height / veh.track_width
    share = veh.roll_stiffness_front_share
    loads = np.array(params.wheel_loads)[None, :] + shift[:, None] * np.array(
        [-share, share, share - 1.0, 1.0 - share])[None, :]
    rolling = veh.rolling_resistance * np.maximum(loads, 0.0)
    fx = np.array([np.asarray(r['torque']) / radius - q if 'torque' in r else np.zeros(4)
                   for r, q in zip(rows, rolling)]).reshape(-1, 4)
    s_front = fx[:, 0] + fx[:, 1]
    moment = 0.5 * veh.track_width * ((fx[:, 0] - fx[:, 1]) * np.cos(delta)
                                      + fx[:, 2] - fx[:, 3])
    return s_front, veh.yaw_inertia * r_dot + moment


def axle_forces(rows: list[dict], params: ModelParams) -> tuple[np.ndarray, ...]:
    """
    Steady segments -> (sin alpha_f, F_yf, sin alpha_r, F_yr) per segment (N, axle).

    In a steady corner the body's lateral balance m r v_x = F_yf cos(delta) +
    S_f sin(delta) + F_yr and its yaw balance l_f (F_yf cos(delta) + S_f sin(delta)) -
    l_r F_yr = J_z r_dot + w/2 (dF_f cos(delta) + dF_r) give the axle forces (Eq.
    2.1-2.3 summed per axle), S_f the front wheels' drive force and dF the left minus
    right one of an axle, from the segment's mean torques over the static radii where
    the row has them (a dithered torque leaves segment means that differ per wheel:
    their yaw moment moved C_f and C_r by -2.5 % and +2.4 % against each other, the
    intervals missing). The slip angles follow from the kinematics. Mass and lever arms
    are the assumed ones; the wheel loads cancel, but for the drive force's rolling
    resistance.
    """
    veh = params.vehicle
    lf, lr = veh.cog_to_front_axle, veh.cog_to_rear_axle
    wb = lf + lr
    v = np.array([r['v'] for r in rows])
    delta = np.radians([r['delta_deg'] for r in rows])
    beta = np.radians([r['beta_deg'] for r in rows])
    yaw_rate = np.array([r['r'] for r in rows])
    s_front, yaw = _drive_forces(rows, params)
    vx, vy = v * np.cos(beta), v * np.sin(beta)
    alpha_f = delta - np.arctan2(vy + lf * yaw_rate, vx)
    alpha_r = -np.arctan2(vy - lr * yaw_rate, vx)
    lateral = veh.mass * yaw_rate * vx
    front = (lr * lateral + yaw) / wb                 # F_yf cos(delta) + S_f sin(delta)
    rear = (lf * lateral - yaw) / wb
    return (np.sin(alpha_f), (front - s_front * np.sin(delta)) / np.cos(delta),
            np.sin(alpha_r), rear)


def fit_initial_slope(s: np.ndarray, force: np.ndarray, what: str) -> Estimate:
    """
    Slope at zero slip of an odd force curve F(s) = c s + k s|s| + q s^3, N/rad.

    The curvature terms take out the bias of a secant (mu(s)/s falls off from
    c well before the peak). The 95 % half-width adds the statistical interval
    and the model error: the change of c when the highest term is dropped (the
    series' next term is smaller than that at small slip), plus
    :data:`AXLE_MODEL_ERROR` of c for what the axle balance leaves out.
    """
    s = np.asarray(s, dtype=float)
    f = np.asarray(force, dtype=float)
    keep = np.abs(s) > 1e-7
    s, f = s[keep], f[keep]
    if s.size < 2:
        raise FourWDError(f'identify: {what}: need at least 2 steady cornering segments')
    w = 1.0 / np.abs(s)            # relative errors: small slips weigh as much as large

    def fit(n_terms: int) -> tuple[float, float]:
        cols = [s, s * np.abs(s), s ** 3][:n_terms]
        a = np.column_stack(cols) * w[:, None]
        coef, *_ = np.linalg.lstsq(a, f * w, rcond=None)
        resid = f * w - a @ coef
        dof = s.size - n_terms
        s2 = float(resid @ resid) / dof if dof > 0 else 0.0
        cov = np.linalg.pinv(a.T @ a) * s2
        return float(coef[0]), Z95 * math.sqrt(max(float(cov[0, 0]), 0.0))

    spread = np.ptp(np.abs(s)) > 0.2 * np.max(np.abs(s))
    n = min(3, s.size) if spread else 1     # curvature needs slips of several sizes
    c, ci = fit(max(n, 1))
    trunc = abs(c - fit(n - 1)[0]) if n >= 2 else abs(c) * 0.5 * float(np.max(np.abs(s)))
    return Estimate(c, ci + trunc + AXLE_MODEL_ERROR * abs(c))


#: ``--lever-arms``: corners at speeds at least this ratio apart (at one speed the steady
#: states do not tell l_f from l_r), and at least this many of them (the fit with curved
#: axle laws and the one with a term less, each with residual degrees of freedom).
ARMS_SPEED_RATIO = 1.2
ARMS_MIN_CORNERS = 4


def fit_lever_arms(rows: list[dict], params: ModelParams) -> tuple[dict[str, Estimate], str]:
    """
    Fit l_f and l_r, then the axle stiffnesses on them, from steady corners.

    Both balances of each corner (those of :func:`axle_forces`) with odd axle laws
    F = C s + k s|s| (+ q s^3 where the corners allow) of the slip angles the
    kinematics give at (l_f, l_r): equation errors scaled by m a_y, least squares. A
    linear law (the linear model's steady states) biases them by the curve's curvature
    (-2.3 % and -3.3 % on C_f and C_r with intervals of 1 % at a_y 0.44 m/s^2). The
    lever arms' 95 % half-width adds the change from the fit with a term less; the
    stiffnesses come from :func:`axle_forces` on the fitted arms, their half-width adding
    how far they move across the arms' interval (steady corners tell the stiffnesses
    poorly once the arms are free). Returns the four estimates, or nothing and the
    reason.
    """
    from scipy.optimize import least_squares as lsq

    if len(rows) < ARMS_MIN_CORNERS:
        return {}, (f'the lever arms need >= {ARMS_MIN_CORNERS} steady corners '
                    f'({len(rows)} found)')
    v = np.array([r['v'] for r in rows])
    if float(np.max(v)) < ARMS_SPEED_RATIO * float(np.min(v)):
        return {}, (f'the lever arms need steady corners at speeds >= {ARMS_SPEED_RATIO:g} '
                    f'times apart (all at {np.min(v):.2f}-{np.max(v):.2f} m/s): at one '
                    'speed the steady states do not tell l_f from l_r')
    veh = params.vehicle
    delta = np.radians([r['delta_deg'] for r in rows])
    beta = np.radians([r['beta_deg'] for r in rows])
    yaw_rate = np.array([r['r'] for r in rows])
    vx, vy = v * np.cos(beta), v * np.sin(beta)
    scale = np.maximum(veh.mass * np.abs(yaw_rate * vx), 1e-6)
    s_front, known = _drive_forces(rows, params)
    wheelbase = veh.cog_to_front_axle + veh.cog_to_rear_axle

    def law(s_: np.ndarray, coef: np.ndarray) -> np.ndarray:
        return sum(c * t for c, t in zip(coef, (s_, s_ * np.abs(s_), s_ ** 3)))

    def fit(terms: int) -> tuple[np.ndarray, np.ndarray]:
        def residual(q: np.ndarray) -> np.ndarray:
            lf, lr = q[0], q[1]
            s_f = np.sin(delta - np.arctan2(vy + lf * yaw_rate, vx))
            s_r = np.sin(-np.arctan2(vy - lr * yaw_rate, vx))
            f_f, f_r = law(s_f, q[2:2 + terms]), law(s_r, q[2 + terms:])
            body_f = f_f * np.cos(delta) + s_front * np.sin(delta)
            lateral = (veh.mass * yaw_rate * vx - body_f - f_r) / scale
            yaw = (lf * body_f - lr * f_r - known) / (0.5 * wheelbase * scale)
            return np.concatenate([lateral, yaw])

        stiff = [params.front_axle_cornering_stiffness] + [0.0] * (terms - 1)
        rear = [params.rear_axle_cornering_stiffness] + [0.0] * (terms - 1)
        lo = [1e-3, 1e-3] + ([1e-3] + [-np.inf] * (terms - 1)) * 2
        best = None
        for share in (0.3, 0.5, 0.7):
            sol = lsq(residual, [share * wheelbase, (1 - share) * wheelbase] + stiff + rear,
                      x_scale='jac', bounds=(lo, np.inf))
            if best is None or sol.cost < best.cost:
                best = sol
        assert best is not None
        e = best.fun
        s2 = float(e @ e) / max(e.size - best.x.size, 1)
        cov = np.linalg.pinv(best.jac.T @ best.jac) * s2
        return best.x[:2], Z95 * np.sqrt(np.maximum(np.diag(cov)[:2], 0.0))

    terms = min(3, (2 * len(rows) - 3) // 2)
    arms, ci = fit(terms)
    fewer, _ = fit(terms - 1)
    ci = ci + np.abs(arms - fewer) + AXLE_MODEL_ERROR * arms
    lf, lr = (float(q) for q in arms)

    def stiffnesses(a: float, b: float) -> tuple[Estimate, Estimate]:
        car = dataclasses.replace(params, vehicle=dataclasses.replace(
            veh, cog_to_front_axle=a, cog_to_rear_axle=b))
        s_f, f_f, s_r, f_r = axle_forces(rows, car)
        return fit_initial_slope(s_f, f_f, 'front axle'), fit_initial_slope(s_r, f_r, 'rear axle')

    c_f, c_r = stiffnesses(lf, lr)
    corners = [stiffnesses(max(lf + i * ci[0], 1e-3), max(lr + j * ci[1], 1e-3))
               for i in (-1, 1) for j in (-1, 1)]
    moved_f = max(abs(c[0].value - c_f.value) for c in corners)
    moved_r = max(abs(c[1].value - c_r.value) for c in corners)
    return {'cog_to_front_axle': Estimate(lf, float(ci[0])),
            'cog_to_rear_axle': Estimate(lr, float(ci[1])),
            'front_axle_cornering_stiffness': Estimate(c_f.value, c_f.ci95 + moved_f),
            'rear_axle_cornering_stiffness': Estimate(c_r.value, c_r.ci95 + moved_r)}, ''


#: Relative error of the friction slope from what the wheel equation leaves out
#: (omega-dot by finite differences, rolling resistance as a constant force):
#: errors measured +0.6 to +1.4 % on three cars and three surfaces (test_identify.py).
WHEEL_MODEL_ERROR = 0.01


def fit_friction_slope(slip: np.ndarray, force_over_load: np.ndarray,
                       resultant: np.ndarray | None = None) -> Estimate:
    """
    Fit c = dmu/ds at 0 from Fx/Fz = s_x (c + k s + q s^2) (small slips).

    ``slip`` is the longitudinal slip s_x, ``resultant`` the resultant slip s (default
    |s_x|: going straight); the combined-slip law Fx/Fz = mu(s) s_x / s (Eq. 2.24)
    with mu(s) / s expanded at 0. The curvature terms absorb the fall-off of mu(s)
    (-c1 c2^2 s / 2 + c1 c2^3 s^2 / 6 for Burckhardt), so c is the initial slope, not
    a secant; in a gentle curve the lateral slip lowers the wheels' F_x as it does. Of the
    fits with and without the cubic term, the one with the smaller bound is
    taken; the 95 % half-width adds the statistical interval, the change of c
    when its highest term is dropped and :data:`WHEEL_MODEL_ERROR`.
    """
    s = np.asarray(slip, dtype=float)
    y = np.asarray(force_over_load, dtype=float)
    res = np.abs(s) if resultant is None else np.asarray(resultant, dtype=float)
    if s.size < 4 or np.ptp(s) == 0:
        raise FourWDError('identify: no straight-line acceleration samples with wheel slip')

    def fit(n_terms: int) -> tuple[float, float]:
        x = np.column_stack([s, s * res, s * res ** 2][:n_terms])
        coef, *_ = np.linalg.lstsq(x, y, rcond=None)
        resid = y - x @ coef
        s2 = float(np.dot(resid, resid)) / max(s.size - n_terms, 1)
        cov = np.linalg.pinv(x.T @ x) * s2
        return float(coef[0]), Z95 * math.sqrt(max(float(cov[0, 0]), 0.0))

    fits = [fit(n) for n in (1, 2, 3)]
    # the model with the smaller error bound: the cubic term only where the slips
    # reach far enough for it (else it is collinear with the others and noisy)
    (c, ci), err = min(((fits[n], fits[n][1] + abs(fits[n][0] - fits[n - 1][0]))
                        for n in (1, 2)), key=lambda f: f[1])
    return Estimate(c, err + WHEEL_MODEL_ERROR * abs(c))


#: An estimate whose 95 % half-width exceeds this share of its value says nothing:
#: the data cannot identify it (e.g. every slip in one narrow band).
UNINFORMATIVE = 0.2
NO_CORNERS = 'no steady cornering (need >= 2 steady segments with steering)'
NO_STRAIGHT = 'no straight acceleration with small wheel slip'
#: The notes' key for the tyre curve (one reason for its three coefficients).
CURVE_NOTE = 'tyre.c1..c3'


#: The notes' key for what the model cannot represent (said, not a failed fit).
MODEL_LIMIT_NOTE = 'model_limit'


def axle_slopes_limit(est: dict[str, Estimate], params: ModelParams) -> str:
    """
    Say where the axles' slopes per load differ: the model has one tyre curve ('' if not).

    C_f / (2 F_zf) and C_r / (2 F_zr) are one initial slope c for the plant's single curve
    (Eq. 2.23 for four wheels); a car whose front and rear tyres differ gives two, each
    interval apart. The reference model takes both stiffnesses as fitted; the plant's
    curve cannot follow both.
    """
    keys = ('front_axle_cornering_stiffness', 'rear_axle_cornering_stiffness')
    if not all(k in est for k in keys):
        return ''
    if 'cog_to_front_axle' in est and 'cog_to_rear_axle' in est:     # on the fitted arms
        veh = params.vehicle
        lf, lr = est['cog_to_front_axle'].value, est['cog_to_rear_axle'].value
        weight = veh.mass * veh.gravity
        loads = (weight * lr / (lf + lr), weight * lf / (lf + lr))
    else:
        loads = (2.0 * params.front_wheel_load, 2.0 * params.rear_wheel_load)
    (cf, ef), (cr, er) = ((est[k].value / f, est[k].ci95 / f) for k, f in zip(keys, loads))
    if abs(cf - cr) <= ef + er:
        return ''
    return (f'the front and rear axles have different slopes per load ({cf:.4g} +- '
            f'{ef:.3g} and {cr:.4g} +- {er:.3g}): different tyres front and rear, which the '
            'model (one tyre curve for four wheels) does not represent, or lever arms other '
            'than the assumed (--lever-arms tells); the reference model takes both '
            'stiffnesses, the plant one curve')


def achieved_steering(t: np.ndarray, command: np.ndarray, params: ModelParams) -> np.ndarray:
    """
    Return the angle (rad) the car's servo reaches from a command held from each sample.

    ``t`` (n,) s and ``command`` (n,) rad; the simulator's own servo kernel on 1 ms steps,
    starting where the first command (plus the bias) puts it.
    """
    from ..core.solver.actuators import actuator_settings, servo_response

    h = 1e-3
    n = int((t[-1] - t[0]) / h) + 1
    grid = t[0] + h * np.arange(n + 1)
    held = command[np.clip(np.searchsorted(t, grid[:-1] + 1e-9, side='right') - 1, 0,
                           t.size - 1)]
    out = np.empty(n + 1)
    servo_response(held, actuator_settings(params, h), h,
                   float(command[0]) + params.steering_servo.bias, out)
    return np.interp(t, grid, out)


def identify_series(series, params: ModelParams, fit_arms: bool = False,
                    notes: dict[str, str] | None = None,
                    steering_is_command: bool = False) -> dict:
    """
    Both fits from a run (bag series); parts the data cannot identify are left out.

    ``notes`` (if given) receives, per estimate left out, the reason. With
    ``steering_is_command`` the series' steering is the command, not the angle: the
    assumed car's servo turns it into the angle first (a servo's bias and dead band
    otherwise move every front slip angle: C_f was refused at -2496 +- 2050 N/rad).
    """
    from .report import steady_segments

    notes = {} if notes is None else notes
    if steering_is_command and not params.steering_servo.ideal and series.t_joint.size > 1:
        series = dataclasses.replace(series, steering=achieved_steering(
            series.t_joint, series.steering, params))
    out: dict[str, Estimate] = {}
    rows = [r for r in steady_segments(series) if abs(r['delta_deg']) > 0.05]
    corners = ['front_axle_cornering_stiffness', 'rear_axle_cornering_stiffness']
    arms: dict[str, Estimate] = {}
    if len(rows) >= 2 and fit_arms:
        arms, why = fit_lever_arms(rows, params)
        out.update(arms)
        if not arms:            # the stiffnesses then on the file's arms, said
            notes.update({'cog_to_front_axle': why, 'cog_to_rear_axle': why})
    if len(rows) >= 2 and not arms:
        s_f, f_f, s_r, f_r = axle_forces(rows, params)
        out[corners[0]] = fit_initial_slope(s_f, f_f, 'front axle')
        out[corners[1]] = fit_initial_slope(s_r, f_r, 'rear axle')
    elif not arms:
        notes.update({k: NO_CORNERS for k in corners})
    quantum = wheel_speed_quantum(series.omega) if series.omega.size else 0.0
    s_all, y_all, res_all = _straight_slip_samples(
        series, params, window_s=ENCODER_WINDOW_S if quantum else None)
    if s_all.size >= 4 and np.ptp(s_all) > 0:
        out['tyre_initial_slope'] = fit_friction_slope(s_all, y_all, res_all)
    else:
        notes['tyre_initial_slope'] = NO_STRAIGHT
    curve, why = fit_tyre_curve(series, params)
    if curve:
        out.update(curve)            # the initial slope then derived from c1..c3
        notes.pop('tyre_initial_slope', None)
    else:
        notes[CURVE_NOTE] = why
    for key, e in list(out.items()):
        if key.startswith('_') or key in TYRE_CURVE:
            continue
        if not (math.isfinite(e.value) and math.isfinite(e.ci95)) or \
                e.ci95 > UNINFORMATIVE * abs(e.value):
            del out[key]
            if arms and key in corners:
                notes[key] = (f'with the lever arms fitted too the corners cannot tell it '
                              f'(estimate {e.value:.4g} +- {e.ci95:.3g}); without '
                              "--lever-arms it is fitted on the file's arms")
                continue
            if key == 'tyre_initial_slope' and quantum:
                notes[key] = (f'the wheel speeds are quantised in {quantum:.3g} rad/s steps '
                              f'(encoder ticks): over {ENCODER_WINDOW_S:g} s windows the '
                              f'estimate is {e.value:.4g} +- {e.ci95:.3g} (longer '
                              'accelerations at a held torque narrow it)')
                continue
            notes[key] = (f'the data cannot identify it (estimate {e.value:.4g} +- '
                          f'{e.ci95:.3g}: e.g. all slips in one narrow band)')
    if limit := axle_slopes_limit(out, params):
        notes[MODEL_LIMIT_NOTE] = limit
    if not [k for k in out if not k.startswith('_')]:
        reasons = '; '.join(sorted(set(notes.values())))
        raise FourWDError(f'identify: nothing to identify in this data: {reasons}')
    return out


#: "Straight" for the friction slope: lateral acceleration and steering this small (a
#: servo's bias keeps a real car from 0 exactly: 0.003 rad in model_car_realistic.yaml).
STRAIGHT_AY_M_S2 = 0.2
STRAIGHT_STEERING_RAD = 0.02
STRAIGHT_STEERING_RATE_RAD_S = 0.01


def _straight_slip_samples(series, params: ModelParams, max_slip: float | None = None,
                           window_s: float | None = None, quantum: float = 0.0
                           ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """
    (slip s_x, Fx/Fz, resultant slip s) of driven wheels going straight or nearly so.

    Each wheel's slip is formed with its own centre's speed along its heading (Eq.
    2.7-2.14): in a gentle curve the wheels roll at speeds that differ by r times the
    half track, as much as the slips measured here. Resultant slips up to ``max_slip``
    (default: a tenth of the assumed peak's, the initial slope's range). With a CoG
    height the loads carry the quasi-static longitudinal transfer m a_x h / L of the
    measured a_x, as the model's (a wheelspin run's a_x moves 10 % of an axle's load).
    """
    if series.t_joint.size < 3 or series.omega.shape[0] != series.t_joint.size:
        return np.zeros(0), np.zeros(0), np.zeros(0)       # no wheel speeds measured
    omega = series.omega
    tq = series.torque
    t = series.t_joint
    vx = np.interp(t, series.t_odom, series.vx)
    vy = np.interp(t, series.t_odom, series.vy)
    r = np.interp(t, series.t_odom, series.yaw_rate)
    delta = series.steering
    veh = params.vehicle
    radius = np.array(params.static_radii)
    fz_static = np.array(params.wheel_loads)
    jw = veh.wheel_inertia
    px = np.array([veh.cog_to_front_axle] * 2 + [-veh.cog_to_rear_axle] * 2)
    py = 0.5 * veh.track_width * np.array([1.0, -1.0, 1.0, -1.0])
    vbx = vx[:, None] - r[:, None] * py[None, :]
    vby = vy[:, None] + r[:, None] * px[None, :]
    steered = np.array([1.0, 1.0, 0.0, 0.0])[None, :] * delta[:, None]
    vxw = vbx * np.cos(steered) + vby * np.sin(steered)
    vyw = -vbx * np.sin(steered) + vby * np.cos(steered)
    # the model's slips (Eq. 2.17-2.21, Table 1): the patch's sliding velocity over
    # max(|v_w|, v_R cos(alpha)); longitudinal s_x, resultant s
    v_r = omega * radius
    vw = np.maximum(np.hypot(vxw, vyw), veh.low_speed_regularisation)
    den = np.maximum(vw * vw, v_r * vxw) / vw
    slip = (v_r - vxw) / den
    slip_res = np.hypot(slip, vyw / den)
    # Per interval [t_k-1, t_k] with the torque that acted over it (RunSeries
    # convention: torque[k]): omega-dot by the difference, the slip at the middle.
    dt = np.diff(t)
    ok = dt > 0.0
    domega = np.diff(omega, axis=0)[ok] / dt[ok, None]
    tau = tq[1:][ok]
    s_mid = 0.5 * (slip[1:] + slip[:-1])[ok]
    s_res = 0.5 * (slip_res[1:] + slip_res[:-1])[ok]
    # Eq. 2.29 solved for Fx, with the rolling-resistance torque f_r Fz r of the
    # driven wheel (it is part of the wheel equation, not of the tyre force)
    ax = np.diff(vx)[ok] / dt[ok] - 0.5 * (r[1:] * vy[1:] + r[:-1] * vy[:-1])[ok]
    shift = veh.mass * ax * veh.cog_height / (veh.cog_to_front_axle + veh.cog_to_rear_axle)
    fz = fz_static[None, :] + 0.5 * shift[:, None] * np.array([-1.0, -1.0, 1.0, 1.0])[None, :]
    fx = (tau - jw * domega) / radius - veh.rolling_resistance * fz * np.sign(omega[1:][ok])
    straight = (np.abs(r * vx) < STRAIGHT_AY_M_S2) & (np.abs(delta) < STRAIGHT_STEERING_RAD)
    # and the steering held: a sine through zero is no straight line (its transient's
    # lateral slip is what the wheels' forces are busy with)
    held = np.abs(np.diff(delta)) <= STRAIGHT_STEERING_RATE_RAD_S * np.maximum(dt, 1e-9)
    straight = (straight[1:] & straight[:-1] & held)[ok][:, None]
    v_mid = 0.5 * (vx[1:] + vx[:-1])[ok][:, None]
    # small slips only (a tenth of the assumed peak): the initial slope
    # the lateral slip of a gentle curve no larger than the longitudinal one: where it
    # dominates, F_x is a small remainder of the wheel equation, and noise
    bound = 0.1 * params.tyre.peak_slip if max_slip is None else max_slip
    y = fx / fz
    if window_s is not None:
        # per window: the slip of the travels (a tick's error over the whole window, not
        # per sample), F_x / F_z averaged; omega[k] is the mean over [t_k-1, t_k] of an
        # encoder's speed
        usable = np.broadcast_to(straight & (v_mid > 0.5), fz.shape) & (fz > 0.0)
        s_mid, y, s_res = _windows(dt[ok], usable, v_r[1:][ok],
                                   0.5 * (vxw[1:] + vxw[:-1])[ok],
                                   0.5 * (vyw[1:] + vyw[:-1])[ok], y, window_s)
        straight = np.ones_like(s_mid, dtype=bool)
        v_mid = np.ones_like(s_mid)
        fz = np.ones_like(s_mid)
    longitudinal = s_res * s_res < 2.0 * s_mid * s_mid
    keep = straight & longitudinal & (np.abs(s_mid) > 1e-5) & (s_res < bound) & (v_mid > 0.5) \
        & (fz > 0.0)
    if quantum > 0.0 and window_s is None:
        # a sample's slip from an encoder's speed is off by up to a step over the speed:
        # only slips three times that are resolved (the rest is noise in the abscissa,
        # which pulled the curve's c3 from 0.35 to 1.7)
        keep &= s_res > 3.0 * quantum * radius[None, :] / (math.sqrt(6.0) * v_mid)
    return s_mid[keep], y[keep], s_res[keep]


def _windows(dt: np.ndarray, usable: np.ndarray, v_roll: np.ndarray, v_x: np.ndarray,
             v_y: np.ndarray, y: np.ndarray, window_s: float
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """
    Per wheel, runs of usable intervals cut into windows of ``window_s``: (s_x, y, s).

    s_x = (rolled - travelled) / travelled distance, s = hypot(s_x, lateral / travelled),
    y the window's mean; flattened over wheels and windows.
    """
    from .report import true_runs

    sx, ys, sr = [], [], []
    for w in range(usable.shape[1]):
        for start, end in true_runs(usable[:, w]):
            k = start
            while k < end:
                j, span = k, 0.0
                while j < end and span < window_s:
                    span += dt[j]
                    j += 1
                if span >= 0.999 * window_s:
                    travel = float(np.dot(v_x[k:j, w], dt[k:j]))
                    rolled = float(np.dot(v_roll[k:j, w], dt[k:j]))
                    side = float(np.dot(v_y[k:j, w], dt[k:j]))
                    if travel > 0.0:
                        sx.append((rolled - travel) / travel)
                        sr.append(math.hypot(sx[-1], side / travel))
                        ys.append(float(np.dot(y[k:j, w], dt[k:j])) / span)
                k = j
    return np.array(sx), np.array(ys), np.array(sr)


#: Wheel speeds on a lattice (an encoder's ticks over its sample period) are averaged
#: over windows this long for the friction slope: one sample's slip error is a tick
#: over 10 ms (about 3 % of the speed at 2 m/s for 512 ticks/rev), ten times the slips
#: the initial slope is fitted on; a window's is a tick over its travel.
ENCODER_WINDOW_S = 1.0


def wheel_speed_quantum(omega: np.ndarray) -> float:
    """
    Return the step (rad/s) the wheel speeds are quantised in, 0 when they are not.

    An encoder's speeds are tick counts over the sample period: every change between
    samples is a whole number of one step.
    """
    d = np.abs(np.diff(np.asarray(omega, dtype=float), axis=0)).ravel()
    nz = d[d > 1e-9]
    if nz.size < 20:
        return 0.0
    # the smallest step that nearly every change is a multiple of (a change from a
    # first sample taken otherwise, or a dropped one, may be off the lattice)
    for q in np.unique(np.round(nz, 9))[:10]:
        ratio = nz / q
        if q >= 1e-3 and float(np.mean(np.abs(ratio - np.round(ratio)) < 0.01)) > 0.99:
            return float(q)
    return 0.0


#: The tyre curve needs this many wheel samples past the fitted peak's slip, reaching
#: this multiple of it: the fall-off beyond the peak is what tells c3 from c1 and c2.
CURVE_MIN_PAST_PEAK = 20
CURVE_MIN_REACH = 1.5
#: Resultant slips the curve is fitted up to (the model bounds s to [0, 1]).
CURVE_MAX_SLIP = 1.0
TYRE_CURVE = ('tyre.c1', 'tyre.c2', 'tyre.c3')


def fit_tyre_curve(series, params: ModelParams) -> tuple[dict[str, Estimate], str]:
    """
    Fit the whole Burckhardt curve (Eq. 2.23) to wheel slips up to and past the peak.

    The straight-line samples of :func:`_straight_slip_samples` at every slip, the
    combined-slip law Fx/Fz = mu(s) s_x / s (Eq. 2.24), by bounded least squares from
    the assumed curve. The 95 % half-widths from the Jacobian, the sample count cut to
    the independent samples the residuals' lag-1 correlation leaves, plus
    :data:`WHEEL_MODEL_ERROR` of each value. Returns ``{tyre.c1, tyre.c2, tyre.c3}``, or
    nothing and the reason: no slip past the peak (a run must spin or lock the wheels),
    or a curve the samples leave undetermined.
    """
    quantum = wheel_speed_quantum(series.omega) if series.omega.size else 0.0
    sx, y, sres = _straight_slip_samples(series, params, CURVE_MAX_SLIP, quantum=quantum)
    if sx.size < 2 * CURVE_MIN_PAST_PEAK:
        return {}, 'no straight-line wheel slip samples (a run that spins or locks the wheels)'
    t = params.tyre

    def residual(q: np.ndarray) -> np.ndarray:
        c1, c2, c3 = q
        return (c1 * (1.0 - np.exp(-c2 * sres)) - c3 * sres) * sx / sres - y

    sol = least_squares(residual, x0=[t.c1, t.c2, t.c3], x_scale='jac',
                        bounds=([1e-3, 0.1, 0.0], [5.0, 2000.0, 5.0]))
    c1, c2, c3 = (float(q) for q in sol.x)
    peak = math.log(c1 * c2 / c3) / c2 if c3 > 0.0 and c1 * c2 > c3 else CURVE_MAX_SLIP
    past = int(np.count_nonzero(sres > peak))
    if past < CURVE_MIN_PAST_PEAK or float(np.max(sres)) < CURVE_MIN_REACH * peak:
        seen = (f'{past} samples beyond the fitted peak near {peak:.3g}'
                if peak < CURVE_MAX_SLIP else 'no peak within them')
        return {}, (f'no wheel slip past the friction peak (largest slip {np.max(sres):.3g}, '
                    f'{seen}): a run that spins or locks the wheels, e.g. full torque on a '
                    'low-grip road')
    e, jac = sol.fun, sol.jac
    n = e.size
    rho = float(np.corrcoef(e[:-1], e[1:])[0, 1]) if n > 3 and np.std(e) > 0 else 0.0
    rho = min(max(rho, 0.0), 0.99)
    s2 = float(e @ e) / max(n - 3, 1) * (1 + rho) / (1 - rho)
    cov = np.linalg.pinv(jac.T @ jac) * s2
    out = {k: Estimate(v, Z95 * math.sqrt(max(float(cov[i, i]), 0.0))
                       + WHEEL_MODEL_ERROR * abs(v))
           for i, (k, v) in enumerate(zip(TYRE_CURVE, (c1, c2, c3)))}
    # c3 may be 0 (ice): its interval is judged on the scale of c1 (c3 s against c1 at s = 1)
    wide = [k for k, scale in zip(TYRE_CURVE, (c1, c2, c1))
            if out[k].ci95 > UNINFORMATIVE * scale]
    if wide:
        return {}, (f"the samples leave the curve undetermined ({', '.join(wide)}: "
                    + ', '.join(f'{out[k].value:.4g} +- {out[k].ci95:.3g}' for k in wide) + ')')
    grad = np.array([c2, c1, -1.0])                # c = c1 c2 - c3
    slope_ci = Z95 * math.sqrt(max(float(grad @ cov @ grad), 0.0))
    out['tyre_initial_slope'] = Estimate(c1 * c2 - c3, slope_ci
                                         + WHEEL_MODEL_ERROR * abs(c1 * c2 - c3))
    return out, ''


def write_params(est: dict[str, Estimate], params: ModelParams, path: Path) -> None:
    """Write a complete parameters file: the car with the estimates (CIs as comments)."""
    flat = to_flat(params)
    lines = ['# identified by fourwd-sim identify (95 % confidence half-widths):']
    for k, e in est.items():
        if k.startswith('_'):
            continue
        lines.append(f'#   {k}: {e.value:.6g} +- {e.ci95:.3g}')
        if k in ('cog_to_front_axle', 'cog_to_rear_axle'):
            flat[f'vehicle.{k}'] = float(e.value)
        elif k.endswith('cornering_stiffness'):
            flat[f'reference.{k}'] = float(e.value)
        elif k in TYRE_CURVE:           # the three together: a custom curve
            flat[k] = float(e.value)
        elif k in flat:                 # a parameter by its name (the plant's fits)
            flat[k] = float(e.value)
    v = params.vehicle
    lf, lr = flat['vehicle.cog_to_front_axle'], flat['vehicle.cog_to_rear_axle']
    if (lf, lr) != (v.cog_to_front_axle, v.cog_to_rear_axle) and \
            'vehicle.yaw_inertia' not in est:
        # steady states do not identify J_z: keep the car's J_z / (m l_f l_r)
        flat['vehicle.yaw_inertia'] = v.yaw_inertia * lf * lr / (
            v.cog_to_front_axle * v.cog_to_rear_axle)
        lines.append('# vehicle.yaw_inertia scaled with l_f l_r (not identifiable from '
                     'steady states)')
    text = '\n'.join(lines) + '\n' + ros_params_yaml(flat)
    path.write_text(text)
