"""
Fixed-step, L-stable integrator for the stiff nonlinear model.

The wheel-spin modes have eigenvalues near -Fz c r^2/(J_w v) (about -6800/v
1/s for the default car), and near standstill the regularised tyre law is a
stiff viscous coupling of body and wheels. Explicit schemes at 1 ms are
unstable there. Two implicit methods, both second order and L-stable, share
one Newton solver:

* BDF2, the main method (one implicit stage per step)::

      y1 = (4 y0 - y_-1) / 3 + (2/3) h f(y1)

* the two-stage, stiffly accurate SDIRK of Alexander (1977),
  gamma = 1 - 1/sqrt(2), as the one-step starter::

      Z1 = y0 + h gamma f(Z1)
      Z2 = y0 + h (1 - gamma) f(Z1) + h gamma f(Z2),   y1 = Z2

  It takes the first two steps after every restart: the start, an input
  change (so the BDF2 history never straddles a discontinuity of the
  zero-order-held input), a parameter change, a state set from outside. It
  also takes the halved sub-steps of the fallback when Newton fails at the
  full step.

Each implicit stage z = rhs + hg f(z) is solved on the seven force states by
simplified Newton with an LU of (I - hg J); J comes from finite differences
and is reused across steps (refreshed after an input change, when Newton was
slow or stalled, and every 32 steps). In the fallback sub-steps Newton is
close to full Newton (a fresh J whenever it converges slowly): near rest with
torques beyond the friction limit and J_w = 1e-5 the stage equation is too
nonlinear for a stale J. The pose does not feed back into the forces, so its
stage values follow explicitly from each solved stage: the 10-state scheme
is solved exactly, not split.

L-stability means stiff modes are damped: no chattering at rest. BDF2 has
complex roots for stiff modes (damped by at least 1/2 per step); the two
SDIRK steps after an input change let the stiff transient of the input step
decay before BDF2 takes over, so wheel speeds do not ring.

Speed: everything is preallocated (a step allocates nothing) and the hot path
compiles to one function (:func:`run`, its step helpers inlined) that calls the
physics with scalars (:func:`vehicle.rates`), never with array views, so a step
does no reference counting. ``benchmarks/bench_core.py`` measures it.
"""
from __future__ import annotations

import math

import numpy as np

from ..model.jit import njit, prange
from ..model.kernel_layout import NP, param_array
from ..model.vehicle import (NU, NX, NX_DYN, OMEGA_FL, OMEGA_FR, OMEGA_RL, OMEGA_RR, param_tuple,
                             rates, STEERING, TAU_FL, TAU_FR, TAU_RL, TAU_RR, VX, VY, X, Y, YAW,
                             YAW_RATE)
from ...errors import InputError
from ...params.model_params import ModelParams

GAMMA = 1.0 - 1.0 / math.sqrt(2.0)
_BDF2_G = 2.0 / 3.0

# Rows of the per-vehicle scratch array ``ws`` (NWS x NX).
(_W_Y0, _W_Z, _W_RHS, _W_D, _W_F0, _W_K1, _W_PK1, _W_XP, _W_FP, _W_FB, _W_SAVE, _W_YN, _W_YN1,
 _W_YN2, _W_UH, _W_META) = range(16)
NWS = 16
# Columns of the _W_UH row: the input the cached cos/sin(steering) and the
# Jacobian belong to, then these.
_U_HG = NU          # h * gamma of the factored Newton matrix, -1 if none
_U_CD = NU + 1      # cos(steering)
_U_SD = NU + 2      # sin(steering)
_U_F0 = NU + 3      # 1 if the _W_F0 row holds f(x) for the current x and input
_U_SMOOTH = NU + 4  # 1: the input is a continuous function of time (actuator outputs)
# Columns of the _W_META row: BDF2 history.
_M_COUNT = 0        # consecutive states spaced by _M_H ending at _W_YN (capped)
_M_H = 1
# BDF2 takes over after this many SDIRK steps from a restart (>= 2, so that
# three states are there for its predictor).
_SDIRK_START = 2

# Largest turn of the body frame per (sub-)step, rad. The body-frame equations rotate the
# velocity at the yaw rate r; BDF2's error on a rotation grows as (r h)^3 per step, so a car
# spinning at 110 rad/s (0.11 rad per 1 ms step) lost 1.6 % of its speed in 2 s. Steps with
# |r| h above this are taken in 2, 4, ... 64 sub-steps; driving (|r| < 10 rad/s) never is.
SPIN_TURN_PER_STEP_RAD = 0.01
_NEWTON_MAX = 12
_RTOL = 1e-9
_ATOL = 1e-9

# Newton statistics slots (``stats`` array of int64). S_JAC_AGE is state:
# steps since the Jacobian was formed.
S_STEPS, S_NEWTON_ITERS, S_JAC_EVALS, S_SUBSTEPS, S_FAILURES, S_JAC_AGE = 0, 1, 2, 3, 4, 5
S_SPIN_STEPS = 6    # steps taken in sub-steps because the car turned too fast (see run)
NSTATS = 7
# The Jacobian is reused across steps, as stiff solvers do (Hairer & Wanner,
# IV.8): simplified Newton converges to the same tolerance with a stale
# matrix, so accuracy does not depend on it. It is rebuilt after this many
# steps, when the input or step size changes, or when Newton was slow.
_JAC_MAX_AGE = 32
_SLOW_NEWTON = 3


@njit
def _lu_factor(a: np.ndarray, piv: np.ndarray, n: int) -> bool:
    """LU with partial pivoting in place; the diagonal keeps 1 / U_kk."""
    for k in range(n):
        pmax = k
        vmax = abs(a[k, k])
        for i in range(k + 1, n):
            if abs(a[i, k]) > vmax:
                vmax = abs(a[i, k])
                pmax = i
        piv[k] = pmax
        if vmax == 0.0:
            return False
        if pmax != k:
            for j in range(n):
                tmp = a[k, j]
                a[k, j] = a[pmax, j]
                a[pmax, j] = tmp
        inv = 1.0 / a[k, k]
        for i in range(k + 1, n):
            a[i, k] *= inv
            lik = a[i, k]
            for j in range(k + 1, n):
                a[i, j] -= lik * a[k, j]
        a[k, k] = inv   # the solve multiplies instead of dividing
    return True


@njit
def _eval_row(ws: np.ndarray, row: int, out: int, u: np.ndarray, cd: float, sd: float,
              pt: tuple) -> None:
    """ws[out, :NX_DYN] = f(ws[row]) (force states only)."""
    fz = rates(ws[row, VX], ws[row, VY], ws[row, YAW_RATE], ws[row, OMEGA_FL],
               ws[row, OMEGA_FR], ws[row, OMEGA_RL], ws[row, OMEGA_RR], cd, sd,
               u[TAU_FL], u[TAU_FR], u[TAU_RL], u[TAU_RR], pt)
    for i in range(NX_DYN):
        ws[out, i] = fz[i]


@njit
def _jacobian(ws: np.ndarray, row: int, out: int, u: np.ndarray, cd: float, sd: float,
              pt: tuple, jac: np.ndarray) -> None:
    """
    Forward-difference Jacobian of the force states at ws[row]; f there into ws[out].

    Uses the scratch rows _W_XP and _W_FP (so out must be neither).
    """
    _eval_row(ws, row, out, u, cd, sd, pt)
    for k in range(NX_DYN):
        ws[_W_XP, k] = ws[row, k]
    for k in range(NX_DYN):
        yk = ws[row, k]
        eps = 1e-7 * max(1.0, abs(yk))
        ws[_W_XP, k] = yk + eps
        _eval_row(ws, _W_XP, _W_FP, u, cd, sd, pt)
        inv = 1.0 / eps
        for i in range(NX_DYN):
            jac[i, k] = (ws[_W_FP, i] - ws[out, i]) * inv
        ws[_W_XP, k] = yk


@njit
def _newton_matrix(jac: np.ndarray, m: np.ndarray, piv: np.ndarray, hg: float) -> bool:
    for i in range(NX_DYN):
        for j in range(NX_DYN):
            m[i, j] = -hg * jac[i, j]
        m[i, i] += 1.0
    return _lu_factor(m, piv, NX_DYN)


#: The parts of a step :func:`run` inlines (``benchmarks/bench_inlining.py`` calls them).
STEP_HELPERS = ('_lu_solve', '_spin_substeps', '_stage_setup', '_first_stage_rates',
                '_finish_step', '_push_history')


@njit(inline='always')
def _lu_solve(m: np.ndarray, piv: np.ndarray, ws: np.ndarray, row: int) -> None:
    """Solve (I - hg J) d = ws[row] in place with the factors of :func:`_lu_factor`."""
    for k in range(NX_DYN):
        pk = piv[k]
        if pk != k:
            tmp = ws[row, k]
            ws[row, k] = ws[row, pk]
            ws[row, pk] = tmp
    for i in range(1, NX_DYN):
        acc = ws[row, i]
        for j in range(i):
            acc -= m[i, j] * ws[row, j]
        ws[row, i] = acc
    for i in range(NX_DYN - 1, -1, -1):
        acc = ws[row, i]
        for j in range(i + 1, NX_DYN):
            acc -= m[i, j] * ws[row, j]
        ws[row, i] = acc * m[i, i]   # the diagonal holds 1/U_ii


@njit(inline='always')
def _spin_substeps(x: np.ndarray, h: float, stats: np.ndarray) -> int:
    """Return 1, or 2, 4, ... 64 sub-steps when the body turns too far in one step."""
    n_sub = 1
    turn = abs(x[YAW_RATE]) * h
    if turn > SPIN_TURN_PER_STEP_RAD:
        while n_sub < 64 and turn > SPIN_TURN_PER_STEP_RAD * n_sub:
            n_sub *= 2
        stats[S_SPIN_STEPS] += 1
    return n_sub


@njit(inline='always')
def _stage_setup(ws: np.ndarray, bdf: bool, stage: int, hs: float, hg: float) -> None:
    """Set the stage's right-hand side ws[_W_RHS] and Newton's first guess ws[_W_Z]."""
    if bdf:
        # y1 = (4 y0 - y_-1)/3 + hg f(y1); guess: the parabola
        # through the last three states, at t + h
        for i in range(NX_DYN):
            y0 = ws[_W_Y0, i]
            ym1 = ws[_W_YN1, i]
            ws[_W_RHS, i] = (4.0 * y0 - ym1) / 3.0
            ws[_W_Z, i] = 3.0 * (y0 - ym1) + ws[_W_YN2, i]
    elif stage == 0:
        # Z1 = y0 + hg f(Z1); guess y0 + hg f(y0)
        for i in range(NX_DYN):
            ws[_W_RHS, i] = ws[_W_Y0, i]
            ws[_W_Z, i] = ws[_W_Y0, i] + hg * ws[_W_F0, i]
    else:
        # Z2 = y0 + h (1-g) K1 + hg f(Z2); guess: f at t + h
        # extrapolated from f(y0) (at t) and K1 (at t + g h)
        a21 = hs * (1.0 - GAMMA)
        for i in range(NX_DYN):
            k1 = ws[_W_K1, i]
            ws[_W_RHS, i] = ws[_W_Y0, i] + a21 * k1
            ws[_W_Z, i] = ws[_W_RHS, i] + hg * (
                ws[_W_F0, i] + (k1 - ws[_W_F0, i]) / GAMMA)


@njit(inline='always')
def _first_stage_rates(ws: np.ndarray, hg: float) -> None:
    """K1 = f(Z1) and the pose derivative at Z1, for the second SDIRK stage."""
    for i in range(NX_DYN):
        # f(Z1) from the stage equation: Newton error not amplified
        ws[_W_K1, i] = (ws[_W_Z, i] - ws[_W_Y0, i]) / hg
    # pose derivative of stage 1 (explicit given Z1)
    yaw1 = ws[_W_Y0, YAW] + hg * ws[_W_Z, YAW_RATE]
    c, s = math.cos(yaw1), math.sin(yaw1)
    ws[_W_PK1, X] = ws[_W_Z, VX] * c - ws[_W_Z, VY] * s
    ws[_W_PK1, Y] = ws[_W_Z, VX] * s + ws[_W_Z, VY] * c
    ws[_W_PK1, YAW] = ws[_W_Z, YAW_RATE]


@njit(inline='always')
def _finish_step(x: np.ndarray, ws: np.ndarray, bdf: bool, hs: float, hg: float) -> None:
    """Make x the new state: the solved z, and its pose, explicit given z."""
    vx1 = ws[_W_Z, VX]
    vy1 = ws[_W_Z, VY]
    if bdf:
        yaw = (4.0 * ws[_W_Y0, YAW] - ws[_W_YN1, YAW]) / 3.0 + hg * ws[_W_Z, YAW_RATE]
        c, s = math.cos(yaw), math.sin(yaw)
        x[X] = (4.0 * ws[_W_Y0, X] - ws[_W_YN1, X]) / 3.0 + hg * (vx1 * c - vy1 * s)
        x[Y] = (4.0 * ws[_W_Y0, Y] - ws[_W_YN1, Y]) / 3.0 + hg * (vx1 * s + vy1 * c)
    else:
        a21 = hs * (1.0 - GAMMA)
        yaw = ws[_W_Y0, YAW] + a21 * ws[_W_PK1, YAW] + hg * ws[_W_Z, YAW_RATE]
        c, s = math.cos(yaw), math.sin(yaw)
        x[X] = ws[_W_Y0, X] + a21 * ws[_W_PK1, X] + hg * (vx1 * c - vy1 * s)
        x[Y] = ws[_W_Y0, Y] + a21 * ws[_W_PK1, Y] + hg * (vx1 * s + vy1 * c)
    x[YAW] = yaw
    inv_hg = 1.0 / hg
    for i in range(NX_DYN):
        x[i] = ws[_W_Z, i]
        # f(y1) from the last stage equation (both methods are
        # stiffly accurate): the next SDIRK step's predictor
        ws[_W_F0, i] = (ws[_W_Z, i] - ws[_W_RHS, i]) * inv_hg
    ws[_W_UH, _U_F0] = 1.0


@njit(inline='always')
def _push_history(x: np.ndarray, h: float, history: int, ws: np.ndarray) -> None:
    """BDF2's history: the states at t - h, t and t + h (t + h is x)."""
    for i in range(NX):
        ws[_W_YN2, i] = ws[_W_YN1, i]
        ws[_W_YN1, i] = ws[_W_SAVE, i]
        ws[_W_YN, i] = x[i]
    ws[_W_META, _M_COUNT] = float(min(history + 1, _SDIRK_START + 1))
    ws[_W_META, _M_H] = h


@njit
def run(x: np.ndarray, u: np.ndarray, p: np.ndarray, h: float, n_steps: int,
        ws: np.ndarray, jac: np.ndarray, m: np.ndarray, piv: np.ndarray,
        stats: np.ndarray) -> bool:
    """
    Take n_steps fixed steps of size h with a constant (zero-order-held) input.

    False if a step failed to converge even in 64 sub-steps (x is then left
    at its value before that step). The step's parts (:data:`STEP_HELPERS`)
    are inlined by numba (``inline='always'``): as plain calls they run as
    fast (``benchmarks/bench_inlining.py`` measures both, run and compile
    time) but LLVM optimises the calls otherwise, and the closed loop's
    states changed in their last bits (``test/test_golden_outputs.py``). The
    input bookkeeping and the Newton iteration stay written out here: a call
    with array arguments costs atomic reference counting, and as helpers,
    inlined or not, they made a step 10 % and 48 % slower
    (``benchmarks/bench_core.py`` on that variant of this file).
    """
    pt = param_tuple(p)
    all_ok = True
    for _ in range(n_steps):
        stats[S_STEPS] += 1
        # -- bookkeeping: input, step size, state set from outside ----------
        history = int(ws[_W_META, _M_COUNT])
        same_input = True
        for j in range(NU):
            if ws[_W_UH, j] != u[j]:
                same_input = False
        if not same_input:
            for j in range(NU):
                ws[_W_UH, j] = u[j]
            ws[_W_UH, _U_CD] = math.cos(u[STEERING])
            ws[_W_UH, _U_SD] = math.sin(u[STEERING])
            ws[_W_UH, _U_F0] = 0.0
            if ws[_W_UH, _U_SMOOTH] != 1.0:
                stats[S_JAC_AGE] = _JAC_MAX_AGE
                history = 1       # restart: BDF2 never straddles an input step
            # else: an actuator's output, sampled at the step's end: continuous in time,
            # BDF2 (which evaluates f there) goes on, the Jacobian ages as usual
        if ws[_W_META, _M_H] != h:
            history = 1
        for i in range(NX):
            if x[i] != ws[_W_YN, i]:
                history = 1
                ws[_W_UH, _U_F0] = 0.0
        if history < 1:
            history = 1
        cd = ws[_W_UH, _U_CD]
        sd = ws[_W_UH, _U_SD]
        for i in range(NX):
            ws[_W_SAVE, i] = x[i]
        n_sub = _spin_substeps(x, h, stats)
        while True:
            ok = True
            for _sub in range(n_sub):
                # -- one BDF2 or SDIRK step of size hs from x ---------------
                hs = h / n_sub
                bdf = n_sub == 1 and history > _SDIRK_START
                for i in range(NX):
                    ws[_W_Y0, i] = x[i]
                if stats[S_JAC_AGE] >= _JAC_MAX_AGE:
                    _jacobian(ws, _W_Y0, _W_F0, u, cd, sd, pt, jac)
                    stats[S_JAC_EVALS] += 1
                    stats[S_JAC_AGE] = 0
                    ws[_W_UH, _U_F0] = 1.0
                    ws[_W_UH, _U_HG] = -1.0
                hg = hs * (_BDF2_G if bdf else GAMMA)
                if ws[_W_UH, _U_HG] != hg:
                    if not _newton_matrix(jac, m, piv, hg):
                        ws[_W_UH, _U_HG] = -1.0
                        ok = False
                        break
                    ws[_W_UH, _U_HG] = hg
                stats[S_JAC_AGE] += 1
                if not bdf and ws[_W_UH, _U_F0] != 1.0:
                    _eval_row(ws, _W_Y0, _W_F0, u, cd, sd, pt)
                ws[_W_UH, _U_F0] = 0.0
                for stage in range(1 if bdf else 2):
                    _stage_setup(ws, bdf, stage, hs, hg)
                    # -- simplified Newton on z = rhs + hg f(z) --------------
                    # Stops when the last correction is within tolerance, or
                    # when it is close (<= 10 tol) and the observed rate theta
                    # says the remaining error theta/(1 - theta)|dz| is
                    # (Hairer & Wanner IV.8). The rate rule alone is not
                    # trusted further: across the kinks of the friction law a
                    # sudden drop in |dz| does not mean linear convergence.
                    # In the halved sub-steps of the fallback, Newton is made
                    # robust: a fresh Jacobian whenever it converges slowly
                    # (close to full Newton) and a larger iteration budget.
                    robust = n_sub > 1
                    max_it = 3 * _NEWTON_MAX if robust else _NEWTON_MAX
                    max_refresh = max_it if robust else 1
                    refresh_rate = 0.2 if robust else 0.5
                    converged = False
                    last = 1e300
                    refreshes = 0
                    eta = 1e300
                    it = 0
                    while it < max_it:
                        fz = rates(ws[_W_Z, VX], ws[_W_Z, VY], ws[_W_Z, YAW_RATE],
                                   ws[_W_Z, OMEGA_FL], ws[_W_Z, OMEGA_FR], ws[_W_Z, OMEGA_RL],
                                   ws[_W_Z, OMEGA_RR], cd, sd, u[TAU_FL], u[TAU_FR],
                                   u[TAU_RL], u[TAU_RR], pt)
                        for i in range(NX_DYN):
                            ws[_W_D, i] = ws[_W_RHS, i] + hg * fz[i] - ws[_W_Z, i]
                        _lu_solve(m, piv, ws, _W_D)
                        err = 0.0
                        for i in range(NX_DYN):
                            zi = ws[_W_Z, i] + ws[_W_D, i]
                            ws[_W_Z, i] = zi
                            e = abs(ws[_W_D, i]) / (_ATOL + _RTOL * abs(zi))
                            if e > err:
                                err = e
                        stats[S_NEWTON_ITERS] += 1
                        if not math.isfinite(err):
                            break
                        theta = 0.0
                        if last < 1e300:
                            theta = err / last
                            eta = theta / (1.0 - theta) if theta < 0.5 else 1e301
                        if err <= 1.0 or (err <= 10.0 and eta * err <= 1.0):
                            if it + 1 >= _SLOW_NEWTON:
                                stats[S_JAC_AGE] = _JAC_MAX_AGE   # rebuild next step
                            converged = True
                            break
                        if theta >= refresh_rate:
                            if refreshes >= max_refresh:
                                break
                            # Newton stalls on a stale Jacobian (e.g. across
                            # the friction peak): refresh it at this iterate.
                            _jacobian(ws, _W_Z, _W_FB, u, cd, sd, pt, jac)
                            stats[S_JAC_EVALS] += 1
                            stats[S_JAC_AGE] = 0
                            ws[_W_UH, _U_HG] = -1.0
                            if not _newton_matrix(jac, m, piv, hg):
                                break
                            ws[_W_UH, _U_HG] = hg
                            refreshes += 1
                            eta = 1e300
                            last = 1e300   # no rate known on the new matrix
                            it += 1
                            continue
                        last = err
                        it += 1
                    if not converged:
                        ok = False
                        break
                    if not bdf and stage == 0:
                        _first_stage_rates(ws, hg)
                if not ok:
                    break
                _finish_step(x, ws, bdf, hs, hg)
            if ok:
                break
            # -- fallback: retry from the start in halved SDIRK sub-steps ------
            stats[S_JAC_AGE] = _JAC_MAX_AGE
            ws[_W_UH, _U_F0] = 0.0
            for i in range(NX):
                x[i] = ws[_W_SAVE, i]
            n_sub *= 2
            if n_sub > 64:
                break
            stats[S_SUBSTEPS] += 1
        if not ok:
            stats[S_FAILURES] += 1
            all_ok = False
            for i in range(NX):
                ws[_W_YN, i] = x[i]
            ws[_W_META, _M_COUNT] = 1.0
            continue
        _push_history(x, h, history, ws)
    return all_ok


@njit(inline='always')
def mark_input_smooth(ws: np.ndarray, smooth: bool) -> None:
    """Tell :func:`run` whether the next input change is continuous (no restart)."""
    ws[_W_UH, _U_SMOOTH] = 1.0 if smooth else 0.0


@njit(parallel=True)
def run_batch(xs: np.ndarray, us: np.ndarray, ps: np.ndarray, h: float, n_steps: int,
              ws: np.ndarray, jac: np.ndarray, m: np.ndarray, piv: np.ndarray,
              stats: np.ndarray) -> None:
    """n_steps for each of N vehicles (rows), in parallel over vehicles."""
    for k in prange(xs.shape[0]):
        run(xs[k], us[k], ps[k], h, n_steps, ws[k], jac[k], m[k], piv[k], stats[k])


class Workspace:
    """Preallocated scratch of one vehicle (or N with ``n``)."""

    def __init__(self, n: int | None = None) -> None:
        lead = () if n is None else (n,)
        self.ws = np.zeros(lead + (NWS, NX))
        # no input seen yet: the first step computes cos/sin and a Jacobian
        self.ws[..., _W_UH, :NU] = np.nan
        self.ws[..., _W_UH, _U_HG] = -1.0
        self.jac = np.zeros(lead + (NX_DYN, NX_DYN))
        self.m = np.zeros(lead + (NX_DYN, NX_DYN))
        self.piv = np.zeros(lead + (NX_DYN,), dtype=np.int64)
        self.stats = np.zeros(lead + (NSTATS,), dtype=np.int64)
        self.stats[..., S_JAC_AGE] = _JAC_MAX_AGE

    def invalidate(self, row: int | None = None) -> None:
        """Forget the Jacobian and the history (after a change of parameters or state)."""
        sel = Ellipsis if row is None else row
        self.stats[sel, S_JAC_AGE] = _JAC_MAX_AGE
        self.ws[sel, _W_META, _M_COUNT] = 0.0
        self.ws[sel, _W_UH, _U_F0] = 0.0


def check_step(dt_s: float) -> float:
    """Validate a fixed step size (s)."""
    if not (isinstance(dt_s, (int, float)) and math.isfinite(dt_s) and 0.0 < dt_s <= 0.05):
        raise InputError(f'dt_s: must be in (0, 0.05] s, got {dt_s!r}')
    return float(dt_s)


class Integrator:
    """
    Fixed-step simulation of one car: ``integ.step(u)`` advances ``dt_s``.

    Deterministic: the same initial state and inputs give bit-identical states.
    """

    def __init__(self, params: ModelParams, x0: np.ndarray, dt_s: float = 1e-3) -> None:
        self.dt_s = check_step(dt_s)
        self._work = Workspace()
        self.set_params(params)
        self.x = np.array(x0, dtype=np.float64)
        if self.x.shape != (NX,) or not np.all(np.isfinite(self.x)):
            raise InputError(f'x0: expected {NX} finite values, got {x0!r}')
        self.u = np.zeros(NU)
        self.t = 0.0
        self.steps = 0

    @property
    def stats(self) -> np.ndarray:
        """Counters: steps, Newton iterations, Jacobians, step halvings, failures."""
        return self._work.stats

    def set_params(self, params: ModelParams) -> None:
        """Swap parameters (e.g. the surface) between steps."""
        self.params = params
        self.p = param_array(params)
        self._work.invalidate()

    def set_input(self, u: np.ndarray) -> None:
        """Set the held input [steering, tau_fl, tau_fr, tau_rl, tau_rr]."""
        u = np.asarray(u, dtype=np.float64)
        if u.shape != (NU,) or not np.all(np.isfinite(u)):
            raise InputError(f'input: expected {NU} finite values, got {u!r}')
        self.u[:] = u

    def advance(self, n_steps: int = 1) -> bool:
        """Take n fixed steps with the held input; False if a step could not converge."""
        w = self._work
        ok = run(self.x, self.u, self.p, self.dt_s, n_steps, w.ws, w.jac, w.m, w.piv, w.stats)
        self.steps += n_steps
        self.t = self.steps * self.dt_s
        return bool(ok)


class BatchIntegrator:
    """
    N independent cars stepped together (sweeps, identification, the simulator's cars).

    ``parallel=True`` spreads the cars over numba's threads (long offline
    sweeps); ``parallel=False`` steps them one after the other with the very
    kernel :class:`Integrator` runs, bit for bit (the simulator node: short
    ticks, no thread pool competing with the other nodes for the cores).
    """

    def __init__(self, params: list[ModelParams] | ModelParams, x0: np.ndarray,
                 dt_s: float = 1e-3, parallel: bool = True) -> None:
        self.dt_s = check_step(dt_s)
        self.parallel = parallel
        self.x = np.array(x0, dtype=np.float64)
        if self.x.ndim != 2 or self.x.shape[1] != NX:
            raise InputError(f'x0: expected shape (N, {NX}), got {self.x.shape}')
        n = self.x.shape[0]
        if isinstance(params, ModelParams):
            self.p = np.tile(param_array(params), (n, 1))
        else:
            if len(params) != n:
                raise InputError(f'params: expected {n} entries, got {len(params)}')
            self.p = np.stack([param_array(q) for q in params])
        assert self.p.shape == (n, NP)
        self.u = np.zeros((n, NU))
        self._work = Workspace(n)

    @property
    def stats(self) -> np.ndarray:
        """Per-vehicle counters (see :class:`Integrator`)."""
        return self._work.stats

    def set_params(self, params: ModelParams, row: int | None = None) -> None:
        """Swap the parameters of one vehicle (None: all) between steps."""
        if row is None:
            self.p[:] = param_array(params)
        else:
            self.p[row] = param_array(params)
        self._work.invalidate(row)

    def set_state(self, row: int, x: np.ndarray) -> None:
        """Replace one vehicle's state (e.g. a reset); its step history restarts."""
        x = np.asarray(x, dtype=np.float64)
        if x.shape != (NX,) or not np.all(np.isfinite(x)):
            raise InputError(f'x: expected {NX} finite values, got {x!r}')
        self.x[row] = x
        self._work.invalidate(row)

    def advance(self, n_steps: int = 1) -> None:
        """Take n fixed steps for every vehicle with its held input row."""
        w = self._work
        if self.parallel:
            run_batch(self.x, self.u, self.p, self.dt_s, n_steps, w.ws, w.jac, w.m, w.piv,
                      w.stats)
            return
        for k in range(self.x.shape[0]):
            run(self.x[k], self.u[k], self.p[k], self.dt_s, n_steps, w.ws[k], w.jac[k], w.m[k],
                w.piv[k], w.stats[k])
