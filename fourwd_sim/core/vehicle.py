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

from .errors import InputError
from .jit import njit
from .kernel_layout import (NP, P_C1, P_C2, P_C3, P_FZ_F, P_FZ_R, P_HALF_TRACK, P_JW, P_JZ, P_LF,
                            P_LR, P_MASS, P_ROLL, P_RSTAT_F, P_RSTAT_R, P_V_REG)
from .params import ModelParams
from .tyre import wheel_force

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

assert NP == 15, 'param_tuple lists every P_* slot'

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
            p[P_C3], p[P_FZ_F], p[P_FZ_R], p[P_RSTAT_F], p[P_RSTAT_R], p[P_V_REG], p[P_ROLL])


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
           p: tuple) -> tuple:
    """
    Tyre force of wheel i in its own frame: (fxw, fyw, slip, mu, vxw, vyw).

    ``cd, sd`` are cos and sin of the steering angle (only used for i < 2).
    """
    px, py, r_stat, fz = _wheel_geometry(i, p)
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
def _wheel_loads(i: int, vx: float, vy: float, r: float, cd: float, sd: float, omega: float,
                 tau: float, p: tuple) -> tuple:
    """Body-frame force, yaw moment and spin acceleration of wheel i."""
    px, py, r_stat, fz = _wheel_geometry(i, p)
    fxw, fyw, _, _, _, _ = _wheel(i, vx, vy, r, cd, sd, omega, p)
    if i < 2:
        # Eq. 2.4-2.5, wheel forces rotated by delta into the body frame.
        # Deviation (Eq. 2.5): the printed "- (Fx_FL + Fx_FR) sin(delta)"
        # has the wrong sign; a forward force on a left-steered wheel
        # pushes the body left: + Fx sin(delta).
        fbx = fxw * cd - fyw * sd
        fby = fxw * sd + fyw * cd
    else:
        fbx = fxw
        fby = fyw
    if p[P_ROLL] > 0.0:
        tau -= p[P_ROLL] * fz * r_stat * omega / math.sqrt(
            omega * omega + _ROLL_OMEGA_EPS * _ROLL_OMEGA_EPS)
    # Eq. 2.6 (l_w = track width) and Eq. 2.29 divided by J_w
    return fbx, fby, px * fby - py * fbx, (tau - fxw * r_stat) / p[P_JW]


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
        for i in range(4):
            fxw, fyw, s, mu, vxw, vyw = _wheel(i, vx, vy, r, cd, sd, x[OMEGA_FL + i], pt)
            diag[i, D_SLIP] = s
            diag[i, D_ALPHA] = -math.atan2(vyw, vxw) if (vxw != 0.0 or vyw != 0.0) else 0.0
            diag[i, D_MU] = mu
            diag[i, D_FX] = fxw
            diag[i, D_FY] = fyw
            diag[i, D_FZ] = _wheel_geometry(i, pt)[3]
    if xdot.shape[0] >= NX:
        yaw = x[YAW]
        cy = math.cos(yaw)
        sy = math.sin(yaw)
        xdot[X] = vx * cy - vy * sy
        xdot[Y] = vx * sy + vy * cy
        xdot[YAW] = r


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
    dynamics(x, u, params.to_array(), xdot, np.empty((4, ND)), False)
    return xdot


def diagnostics(x: np.ndarray, u: np.ndarray, params: ModelParams) -> np.ndarray:
    """Per-wheel (4 x ND) slip, slip angle (rad), mu, Fx, Fy (wheel frame, N), Fz."""
    x = _as_vector('state', x, NX)
    u = _as_vector('input', u, NU)
    diag = np.empty((4, ND))
    dynamics(x, u, params.to_array(), np.empty(NX), diag, True)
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
