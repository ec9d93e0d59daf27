"""
Nonlinear two-track model of report chapter 2 (corrected), f(t, x, u, p).

State (named indices, SI): body-frame velocity of the centre of gravity
``VX, VY`` (m/s), ``YAW_RATE`` (rad/s), wheel speeds ``OMEGA_FL..OMEGA_RR``
(rad/s), planar pose ``X, Y`` (m) and ``YAW`` (rad) in the odom frame.

Deviation (standstill): the report's states are speed v and side slip beta
(Eq. 2.1-2.3), and Eq. 2.2 divides by v. With ``vx = v cos(beta)``,
``vy = v sin(beta)`` the same Newton-Euler equations read

    m (dvx/dt - r vy) = f_x,   m (dvy/dt + r vx) = f_y,   J_z dr/dt = m_z,

which is Eq. 2.1-2.2 multiplied out, exactly, but finite at v = 0 and in
reverse. ``v`` and ``beta = atan2(vy, vx)`` are outputs (:func:`speed_and_side_slip`).

Inputs: ``STEERING`` (front wheel angle, rad, positive left) and the drive
torques ``TAU_FL..TAU_RR`` (N m, positive forward). Wheel order everywhere:
FL, FR, RL, RR.
"""
from __future__ import annotations

import math
from typing import Any

import numpy as np

from .jit import njit, preload
from .kernel_layout import (NP, P_C1, P_C2, P_C3, P_COG_H, P_FZ_F, P_FZ_R, P_HALF_TRACK, P_JW,
                            P_JZ, P_LF, P_LR, P_MASS, P_MAX_POWER, P_NO_LOAD_SPEED, P_ROLL,
                            P_ROLL_SHARE_F, P_RSTAT_F, P_RSTAT_R, P_STALL, P_V_REG, param_array)
from .tyre import wheel_force
from ...errors import InputError
from ...params.model_params import ModelParams

# State indices. The first NX_DYN states are the force-generating dynamics;
# the pose follows from them and never feeds back.
VX, VY, YAW_RATE = 0, 1, 2
OMEGA_FL, OMEGA_FR, OMEGA_RL, OMEGA_RR = 3, 4, 5, 6
X, Y, YAW = 7, 8, 9
NX_DYN = 7
NX = 10
STATE_NAMES = ('vx', 'vy', 'yaw_rate', 'omega_fl', 'omega_fr', 'omega_rl', 'omega_rr',
               'x', 'y', 'yaw')

# Input indices.
STEERING, TAU_FL, TAU_FR, TAU_RL, TAU_RR = 0, 1, 2, 3, 4
NU = 5
INPUT_NAMES = ('steering', 'tau_fl', 'tau_fr', 'tau_rl', 'tau_rr')

WHEEL_NAMES = ('fl', 'fr', 'rl', 'rr')

# Per-wheel diagnostics columns (see :func:`diagnostics`).
D_SLIP, D_ALPHA, D_MU, D_FX, D_FY, D_FZ = 0, 1, 2, 3, 4, 5
ND = 6
DIAG_NAMES = ('slip', 'slip_angle', 'mu', 'fx', 'fy', 'fz')

assert NP == 20, 'param_tuple lists every P_* slot'

# Rolling-resistance torque uses a smooth sign omega/sqrt(omega^2 + eps^2) so
# that a car at rest is an exact, chatter-free equilibrium.
_ROLL_OMEGA_EPS = 0.5  # rad/s


@njit(inline='always')
def param_tuple(p: np.ndarray) -> tuple:
    """
    Return the flat parameter vector (``P_*``) as a tuple of floats.

    The kernels take parameters as a tuple: a value, where an array argument
    of an inlined compiled function costs an atomic reference count per call.
    """
    # in slot order, so that pt[P_X] is p[P_X] (kernel_layout checks the order)
    return (p[P_MASS], p[P_JZ], p[P_LF], p[P_LR], p[P_HALF_TRACK], p[P_JW], p[P_C1], p[P_C2],
            p[P_C3], p[P_FZ_F], p[P_FZ_R], p[P_RSTAT_F], p[P_RSTAT_R], p[P_V_REG], p[P_ROLL],
            p[P_COG_H], p[P_ROLL_SHARE_F], p[P_STALL], p[P_NO_LOAD_SPEED], p[P_MAX_POWER])


@njit(inline='always')
def _wheel_geometry(i: int, p: tuple) -> tuple:
    """(px, py, r_stat, fz) of wheel i relative to the CoG."""
    if i < 2:
        px, r_stat, fz = p[P_LF], p[P_RSTAT_F], p[P_FZ_F]
    else:
        px, r_stat, fz = -p[P_LR], p[P_RSTAT_R], p[P_FZ_R]
    py = p[P_HALF_TRACK] if (i % 2) == 0 else -p[P_HALF_TRACK]
    return px, py, r_stat, fz


@njit(inline='always')
def _wheel(i: int, vx: float, vy: float, r: float, cd: float, sd: float, omega: float,
           fz: float, p: tuple) -> tuple:
    """
    Tyre force of wheel i under load fz (N) in its own frame: (fxw, fyw, slip, mu, vxw, vyw).

    ``cd, sd`` are cos and sin of the steering angle (only used for i < 2).
    """
    px, py, r_stat, _ = _wheel_geometry(i, p)
    # Eq. 2.7-2.10: wheel-centre velocity = v_cog + r x p (body frame).
    vbx = vx - r * py
    vby = vy + r * px
    if i < 2:
        # Deviation (Eq. 2.13-2.14): the report forms the slip angle with
        # small-angle terms (v*beta, v instead of v sin, v cos beta). Here
        # the exact velocity is rotated into the steered wheel's frame.
        vxw = vbx * cd + vby * sd
        vyw = -vbx * sd + vby * cd
    else:
        vxw = vbx
        vyw = vby
    fxw, fyw, s, mu = wheel_force(vxw, vyw, omega, r_stat, fz, p[P_C1], p[P_C2], p[P_C3],
                                  p[P_V_REG])
    return fxw, fyw, s, mu, vxw, vyw


@njit(inline='always')
def _to_body(i: int, fxw: float, fyw: float, cd: float, sd: float) -> tuple:
    """Wheel-frame force of wheel i in the body frame."""
    if i < 2:
        # Eq. 2.4-2.5, wheel forces rotated by delta into the body frame.
        # Deviation (Eq. 2.5): the printed "- (Fx_FL + Fx_FR) sin(delta)"
        # has the wrong sign; a forward force on a left-steered wheel
        # pushes the body left: + Fx sin(delta).
        return fxw * cd - fyw * sd, fxw * sd + fyw * cd
    return fxw, fyw


@njit(inline='always')
def motor_limit(tau: float, omega: float, stall: float, no_load_speed: float,
                max_power: float) -> float:
    """
    Clip a wheel torque (N m) to the hub motor's envelope at wheel speed omega (rad/s).

    Driving (the torque along the rotation, or at standstill): |tau| <= min(stall (1 -
    |omega| / no_load_speed), max_power / |omega|), the back-EMF line and the power limit.
    Braking (against the rotation) regenerates: |tau| <= min(stall, max_power / |omega|);
    the back-EMF helps the current there instead of opposing it, so a motor brakes above
    its no-load speed too (docs/deviations.md). ``inf``: no limit (the report's motor).
    """
    if stall == math.inf and max_power == math.inf:
        return tau
    w = abs(omega)
    lim = stall
    if lim < math.inf and no_load_speed < math.inf and tau * omega >= 0.0:
        lim = stall * max(0.0, 1.0 - w / no_load_speed)
    if max_power < math.inf and lim * w > max_power:
        lim = max_power / w
    return min(max(tau, -lim), lim)


@njit(inline='always')
def _spin(i: int, omega: float, tau: float, fxw: float, fz: float, p: tuple) -> float:
    """Spin acceleration of wheel i (rad/s^2) under drive torque tau and tyre force fxw."""
    r_stat = p[P_RSTAT_F] if i < 2 else p[P_RSTAT_R]
    tau = motor_limit(tau, omega, p[P_STALL], p[P_NO_LOAD_SPEED], p[P_MAX_POWER])
    if p[P_ROLL] > 0.0:
        tau -= p[P_ROLL] * fz * r_stat * omega / math.sqrt(
            omega * omega + _ROLL_OMEGA_EPS * _ROLL_OMEGA_EPS)
    # Eq. 2.29 divided by J_w
    return (tau - fxw * r_stat) / p[P_JW]


@njit(inline='always')
def _wheel_loads(i: int, vx: float, vy: float, r: float, cd: float, sd: float, omega: float,
                 tau: float, p: tuple) -> tuple:
    """Body-frame force, yaw moment and spin acceleration of wheel i (static load)."""
    px, py, r_stat, fz = _wheel_geometry(i, p)
    fxw, fyw, _, _, _, _ = _wheel(i, vx, vy, r, cd, sd, omega, fz, p)
    fbx, fby = _to_body(i, fxw, fyw, cd, sd)
    # Eq. 2.6 (l_w = track width)
    return fbx, fby, px * fby - py * fbx, _spin(i, omega, tau, fxw, fz, p)


@njit(inline='always')
def _axle(total: float, dtotal: float, shift: float, dshift_x: float,
          dshift_y: float) -> tuple:
    """
    Split an axle load (N) into (left, right) by a lateral shift, with derivatives.

    ``dtotal`` = d total / d a_x; ``dshift_x``, ``dshift_y`` = d shift / d a_x, d a_y.
    Returns (left, right, dleft/da_x, dleft/da_y, dright/da_x, dright/da_y). A shift beyond
    half the axle load lifts the inner wheel (load 0), the outer one carries the axle.
    """
    half = 0.5 * total
    if shift > half:
        return 0.0, total, 0.0, 0.0, dtotal, 0.0
    if shift < -half:
        return total, 0.0, dtotal, 0.0, 0.0, 0.0
    return (half - shift, half + shift, 0.5 * dtotal - dshift_x, -dshift_y,
            0.5 * dtotal + dshift_x, dshift_y)


@njit(inline='always')
def _excess(shift: float, dshift_y: float, total: float, dtotal: float) -> tuple:
    """
    Return the part of an axle's lateral shift its lifted inner wheel cannot carry.

    (excess N, d excess / d a_x, d excess / d a_y): 0 while both wheels are on the ground.
    """
    half = 0.5 * total
    if shift > half:
        return shift - half, -0.5 * dtotal, dshift_y
    if shift < -half:
        return shift + half, 0.5 * dtotal, dshift_y
    return 0.0, 0.0, 0.0


@njit(inline='always')
def _loads_at(ax: float, ay: float, p: tuple) -> tuple:
    """
    Wheel loads (FL, FR, RL, RR; N) at body specific force (ax, ay) (m/s^2), with derivatives.

    Quasi-static transfer: the front axle carries m g l_r / L - m a_x h / L (clamped to
    [0, m g]), the rear the rest, so the loads always sum to m g; each axle's share of the
    lateral transfer m a_y h / track moves load to the right wheels when a_y > 0 (left turn).
    """
    m = p[P_MASS]
    h = p[P_COG_H]
    weight = 2.0 * (p[P_FZ_F] + p[P_FZ_R])
    wheelbase = p[P_LF] + p[P_LR]
    track = 2.0 * p[P_HALF_TRACK]
    front = 2.0 * p[P_FZ_F] - m * ax * h / wheelbase
    dfront = -m * h / wheelbase
    if front < 0.0:
        front, dfront = 0.0, 0.0
    elif front > weight:
        front, dfront = weight, 0.0
    share = p[P_ROLL_SHARE_F]
    lat = m * ay * h / track
    dlat = m * h / track
    # an axle whose inner wheel lifted carries no more roll moment: the rest of it goes to
    # the other axle (the body is one rigid roll), until that one lifts too
    sf, sr = share * lat, (1.0 - share) * lat
    ef, efx, efy = _excess(sf, share * dlat, front, dfront)
    er, erx, ery = _excess(sr, (1.0 - share) * dlat, weight - front, -dfront)
    fl, fr, dfl_x, dfl_y, dfr_x, dfr_y = _axle(front, dfront, sf + er, erx,
                                               share * dlat + ery)
    rl, rr, drl_x, drl_y, drr_x, drr_y = _axle(weight - front, -dfront, sr + ef, efx,
                                               (1.0 - share) * dlat + efy)
    return (fl, fr, rl, rr, dfl_x, dfr_x, drl_x, drr_x, dfl_y, dfr_y, drl_y, drr_y)


@njit(inline='always')
def _solve_loads(gx0: float, gx1: float, gx2: float, gx3: float, gy0: float, gy1: float,
                 gy2: float, gy3: float, p: tuple) -> tuple:
    """
    Wheel loads consistent with the forces they produce (no one-step lag).

    ``gx_i, gy_i``: body-frame tyre force of wheel i per newton of load (the tyre law is
    linear in Fz, Eq. 2.24-2.25). The specific force a = sum(g_i Fz_i(a)) / m is
    piecewise linear in a (lift-off clamps): Newton on it ends in a few steps.
    """
    m = p[P_MASS]
    ax = 0.0
    ay = 0.0
    for _ in range(8):
        (f0, f1, f2, f3, d0x, d1x, d2x, d3x, d0y, d1y, d2y, d3y) = _loads_at(ax, ay, p)
        rx = m * ax - (gx0 * f0 + gx1 * f1 + gx2 * f2 + gx3 * f3)
        ry = m * ay - (gy0 * f0 + gy1 * f1 + gy2 * f2 + gy3 * f3)
        if abs(rx) + abs(ry) <= 1e-12 * m * (1.0 + abs(ax) + abs(ay)):
            break
        jxx = m - (gx0 * d0x + gx1 * d1x + gx2 * d2x + gx3 * d3x)
        jxy = -(gx0 * d0y + gx1 * d1y + gx2 * d2y + gx3 * d3y)
        jyx = -(gy0 * d0x + gy1 * d1x + gy2 * d2x + gy3 * d3x)
        jyy = m - (gy0 * d0y + gy1 * d1y + gy2 * d2y + gy3 * d3y)
        det = jxx * jyy - jxy * jyx
        if det == 0.0:
            break
        ax -= (jyy * rx - jxy * ry) / det
        ay -= (jxx * ry - jyx * rx) / det
    res = _loads_at(ax, ay, p)
    return res[0], res[1], res[2], res[3]


@njit(inline='always')
def _unit_forces(i: int, vx: float, vy: float, r: float, cd: float, sd: float, omega: float,
                 p: tuple) -> tuple:
    """(fxw, fyw, fbx, fby) of wheel i per newton of load."""
    fxw, fyw, _, _, _, _ = _wheel(i, vx, vy, r, cd, sd, omega, 1.0, p)
    fbx, fby = _to_body(i, fxw, fyw, cd, sd)
    return fxw, fyw, fbx, fby


@njit(inline='always')
def normal_loads(vx: float, vy: float, r: float, w_fl: float, w_fr: float, w_rl: float,
                 w_rr: float, cd: float, sd: float, p: tuple) -> tuple:
    """Wheel loads (FL, FR, RL, RR; N): static, or with load transfer when h > 0."""
    if p[P_COG_H] <= 0.0:
        return p[P_FZ_F], p[P_FZ_F], p[P_FZ_R], p[P_FZ_R]
    _, _, gx0, gy0 = _unit_forces(0, vx, vy, r, cd, sd, w_fl, p)
    _, _, gx1, gy1 = _unit_forces(1, vx, vy, r, cd, sd, w_fr, p)
    _, _, gx2, gy2 = _unit_forces(2, vx, vy, r, cd, sd, w_rl, p)
    _, _, gx3, gy3 = _unit_forces(3, vx, vy, r, cd, sd, w_rr, p)
    return _solve_loads(gx0, gx1, gx2, gx3, gy0, gy1, gy2, gy3, p)


@njit
def _rates_load_transfer(vx: float, vy: float, r: float, w_fl: float, w_fr: float,
                         w_rl: float, w_rr: float, cd: float, sd: float, t_fl: float,
                         t_fr: float, t_rl: float, t_rr: float, p: tuple) -> tuple:
    """:func:`rates` with the wheel loads of :func:`_solve_loads`."""
    hx0, _, gx0, gy0 = _unit_forces(0, vx, vy, r, cd, sd, w_fl, p)
    hx1, _, gx1, gy1 = _unit_forces(1, vx, vy, r, cd, sd, w_fr, p)
    hx2, _, gx2, gy2 = _unit_forces(2, vx, vy, r, cd, sd, w_rl, p)
    hx3, _, gx3, gy3 = _unit_forces(3, vx, vy, r, cd, sd, w_rr, p)
    f0, f1, f2, f3 = _solve_loads(gx0, gx1, gx2, gx3, gy0, gy1, gy2, gy3, p)
    m = p[P_MASS]
    lf, lr, hw = p[P_LF], p[P_LR], p[P_HALF_TRACK]
    fx = gx0 * f0 + gx1 * f1 + gx2 * f2 + gx3 * f3
    fy = gy0 * f0 + gy1 * f1 + gy2 * f2 + gy3 * f3
    # Eq. 2.6 with the loaded forces: px fby - py fbx per wheel
    mz = (lf * (gy0 * f0 + gy1 * f1) - lr * (gy2 * f2 + gy3 * f3)
          - hw * (gx0 * f0 - gx1 * f1 + gx2 * f2 - gx3 * f3))
    return (fx / m + r * vy, fy / m - r * vx, mz / p[P_JZ],
            _spin(0, w_fl, t_fl, hx0 * f0, f0, p), _spin(1, w_fr, t_fr, hx1 * f1, f1, p),
            _spin(2, w_rl, t_rl, hx2 * f2, f2, p), _spin(3, w_rr, t_rr, hx3 * f3, f3, p))


@njit
def rates(vx: float, vy: float, r: float, w_fl: float, w_fr: float, w_rl: float, w_rr: float,
          cd: float, sd: float, t_fl: float, t_fr: float, t_rl: float, t_rr: float,
          p: tuple) -> tuple:
    """
    Time derivatives of the NX_DYN force states, from scalars.

    The one source of the chapter-2 physics: :func:`dynamics` and the
    integrator's Newton loop both call it. Scalars in and a tuple out keep the
    compiled hot path free of array views; and it is compiled once and called,
    not inlined (a call with scalars costs nanoseconds, while inlining its
    four wheels into every caller made the first compilation 3.7x longer).
    ``cd, sd``: cos and sin of the steering angle; ``t_*``: drive torques,
    N m; ``p``: :func:`param_tuple`.
    """
    if p[P_COG_H] > 0.0:
        return _rates_load_transfer(vx, vy, r, w_fl, w_fr, w_rl, w_rr, cd, sd, t_fl, t_fr,
                                    t_rl, t_rr, p)
    fx0, fy0, mz0, wd0 = _wheel_loads(0, vx, vy, r, cd, sd, w_fl, t_fl, p)
    fx1, fy1, mz1, wd1 = _wheel_loads(1, vx, vy, r, cd, sd, w_fr, t_fr, p)
    fx2, fy2, mz2, wd2 = _wheel_loads(2, vx, vy, r, cd, sd, w_rl, t_rl, p)
    fx3, fy3, mz3, wd3 = _wheel_loads(3, vx, vy, r, cd, sd, w_rr, t_rr, p)
    m = p[P_MASS]
    # Eq. 2.1-2.2 in vx, vy; Eq. 2.3
    return ((fx0 + fx1 + fx2 + fx3) / m + r * vy,
            (fy0 + fy1 + fy2 + fy3) / m - r * vx,
            (mz0 + mz1 + mz2 + mz3) / p[P_JZ],
            wd0, wd1, wd2, wd3)


@njit
def dynamics(x: np.ndarray, u: np.ndarray, p: np.ndarray, xdot: np.ndarray,
             diag: np.ndarray, want_diag: bool) -> None:
    """
    Kernel: write dx/dt into ``xdot`` (length >= NX_DYN, pose if >= NX).

    ``diag`` (4 x ND) receives per-wheel diagnostics when ``want_diag``.
    """
    vx = x[VX]
    vy = x[VY]
    r = x[YAW_RATE]
    pt = param_tuple(p)
    cd = math.cos(u[STEERING])
    sd = math.sin(u[STEERING])
    d = rates(vx, vy, r, x[OMEGA_FL], x[OMEGA_FR], x[OMEGA_RL], x[OMEGA_RR], cd, sd,
              u[TAU_FL], u[TAU_FR], u[TAU_RL], u[TAU_RR], pt)
    for k in range(NX_DYN):
        xdot[k] = d[k]
    if want_diag:
        fzs = normal_loads(vx, vy, r, x[OMEGA_FL], x[OMEGA_FR], x[OMEGA_RL], x[OMEGA_RR], cd, sd,
                           pt)
        for i in range(4):
            fz = fzs[i]
            fxw, fyw, s, mu, vxw, vyw = _wheel(i, vx, vy, r, cd, sd, x[OMEGA_FL + i], fz, pt)
            diag[i, D_SLIP] = s
            diag[i, D_ALPHA] = -math.atan2(vyw, vxw) if (vxw != 0.0 or vyw != 0.0) else 0.0
            diag[i, D_MU] = mu
            diag[i, D_FX] = fxw
            diag[i, D_FY] = fyw
            diag[i, D_FZ] = fz
    if xdot.shape[0] >= NX:
        yaw = x[YAW]
        cy = math.cos(yaw)
        sy = math.sin(yaw)
        xdot[X] = vx * cy - vy * sy
        xdot[Y] = vx * sy + vy * cy
        xdot[YAW] = r


# the standalone kernel first, in every process (fourwd_sim.core.model.jit.materialise)
preload(dynamics, lambda: (np.zeros(NX), np.zeros(NU), np.ones(NP), np.zeros(NX),
                           np.zeros((4, ND)), False))


def _as_vector(name: str, a: np.ndarray | list[float], n: int) -> np.ndarray:
    arr = np.asarray(a, dtype=np.float64)
    if arr.shape != (n,):
        raise InputError(f'{name}: expected shape ({n},), got {arr.shape}')
    if not np.all(np.isfinite(arr)):
        raise InputError(f'{name}: contains non-finite values {arr.tolist()}')
    return arr


def f(t: float, x: np.ndarray, u: np.ndarray, params: ModelParams) -> np.ndarray:
    """Return dx/dt of the nonlinear model: the model contract (time-invariant)."""
    x = _as_vector('state', x, NX)
    u = _as_vector('input', u, NU)
    xdot = np.empty(NX)
    dynamics(x, u, param_array(params), xdot, np.empty((4, ND)), False)
    return xdot


def diagnostics(x: np.ndarray, u: np.ndarray, params: ModelParams) -> np.ndarray:
    """Per-wheel (4 x ND) slip, slip angle (rad), mu, Fx, Fy (wheel frame, N), Fz."""
    x = _as_vector('state', x, NX)
    u = _as_vector('input', u, NU)
    diag = np.empty((4, ND))
    dynamics(x, u, param_array(params), np.empty(NX), diag, True)
    return diag


def free_rolling_state(params: ModelParams, speed_m_s: float = 0.0) -> np.ndarray:
    """Straight driving at ``speed_m_s`` along +x, wheels free-rolling."""
    if not math.isfinite(speed_m_s):
        raise InputError(f'initial_speed: must be finite, got {speed_m_s!r}')
    x = np.zeros(NX)
    x[VX] = speed_m_s
    x[OMEGA_FL] = x[OMEGA_FR] = speed_m_s / params.front_static_radius
    x[OMEGA_RL] = x[OMEGA_RR] = speed_m_s / params.rear_static_radius
    return x


#: Below this speed the side slip is reported as 0 (m/s): the direction of a velocity this
#: small is noise. The one threshold for every output, the controller and the analysis.
SIDE_SLIP_MIN_SPEED_M_S = 0.1


def speed_and_side_slip(vx: Any, vy: Any) -> tuple[Any, Any]:
    """
    Return v = |(vx, vy)| (m/s) and beta = atan2(vy, vx) (rad) of velocities in base_link.

    Scalars give floats, arrays arrays; beta is 0 below ``SIDE_SLIP_MIN_SPEED_M_S``.
    """
    if np.ndim(vx) == 0 and np.ndim(vy) == 0:
        vx, vy = float(vx), float(vy)
        v = math.hypot(vx, vy)
        return v, (math.atan2(vy, vx) if v > SIDE_SLIP_MIN_SPEED_M_S else 0.0)
    v = np.hypot(vx, vy)
    return v, np.where(v > SIDE_SLIP_MIN_SPEED_M_S, np.arctan2(vy, vx), 0.0)


def kinetic_energy(x: np.ndarray, params: ModelParams) -> float:
    """Return the translational + yaw + wheel spin kinetic energy, J."""
    v = params.vehicle
    return 0.5 * (v.mass * (x[VX] ** 2 + x[VY] ** 2) + v.yaw_inertia * x[YAW_RATE] ** 2
                  + v.wheel_inertia * float(np.sum(x[OMEGA_FL:OMEGA_RR + 1] ** 2)))
