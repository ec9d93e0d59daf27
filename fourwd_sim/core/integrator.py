"""
Fixed-step, L-stable integrator for the stiff nonlinear model.

The wheel-spin modes have eigenvalues near -Fz c r^2/(J_w v) (about -6800/v
1/s for the default car), and near standstill the regularised tyre law is a
stiff viscous coupling of body and wheels. Explicit schemes at 1 ms are
unstable there. We use the two-stage, second-order, L-stable, stiffly accurate
SDIRK method of Alexander (1977), gamma = 1 - 1/sqrt(2):

    Z1 = y0 + h gamma f(Z1)
    Z2 = y0 + h (1 - gamma) f(Z1) + h gamma f(Z2),   y1 = Z2

on the seven force-generating states, solved by Newton with one LU of
(I - h gamma J) per step (J by finite differences at y0, refreshed when
Newton stalls, with step halving as a last resort). The pose does not feed
back into the forces, so its stage values follow explicitly from each solved
stage: the 10-state scheme is solved exactly, not split. L-stability means
stiff modes are damped, not ringing: no chattering at rest. Everything is
preallocated; a step allocates nothing.
"""
from __future__ import annotations

import math

import numpy as np

from .errors import InputError
from .jit import njit, prange
from .params import ModelParams, NP
from .vehicle import dynamics, NU, NX, NX_DYN, VX, VY, X, YAW, YAW_RATE

GAMMA = 1.0 - 1.0 / math.sqrt(2.0)

# Rows of the per-vehicle scratch array ``ws`` (NWS x NX).
_W_Y0, _W_Z, _W_K1, _W_F, _W_G, _W_D, _W_XP, _W_F0, _W_PK1, _W_SAVE, _W_RHS, _W_UH = range(12)
_W_DIAG = 12  # four rows of per-wheel diagnostics scratch
NWS = 16

_NEWTON_MAX = 12
_RTOL = 1e-9
_ATOL = 1e-9

# Newton statistics slots (``stats`` array of int64). S_JAC_AGE is state:
# steps since the Jacobian (and the LU of I - h gamma J) was formed.
S_STEPS, S_NEWTON_ITERS, S_JAC_EVALS, S_SUBSTEPS, S_FAILURES, S_JAC_AGE = 0, 1, 2, 3, 4, 5
NSTATS = 6
# The Jacobian is reused across steps, as stiff solvers do (Hairer & Wanner,
# IV.8): simplified Newton converges to the same tolerance with a stale
# matrix, so accuracy does not depend on it. It is rebuilt after this many
# steps, when the input or step size changes, or when Newton was slow.
_JAC_MAX_AGE = 16
_SLOW_NEWTON = 3


@njit
def _lu_factor(a: np.ndarray, piv: np.ndarray, n: int) -> bool:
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
    return True


@njit
def _lu_solve(a: np.ndarray, piv: np.ndarray, b: np.ndarray, n: int) -> None:
    for k in range(n):
        pk = piv[k]
        if pk != k:
            tmp = b[k]
            b[k] = b[pk]
            b[pk] = tmp
    for i in range(1, n):
        acc = b[i]
        for j in range(i):
            acc -= a[i, j] * b[j]
        b[i] = acc
    for i in range(n - 1, -1, -1):
        acc = b[i]
        for j in range(i + 1, n):
            acc -= a[i, j] * b[j]
        b[i] = acc / a[i, i]


@njit
def _jacobian(y: np.ndarray, u: np.ndarray, p: np.ndarray, f0: np.ndarray,
              jac: np.ndarray, xp: np.ndarray, fp: np.ndarray, diag: np.ndarray) -> None:
    """Forward-difference Jacobian of the NX_DYN force states at y (f0 = f(y))."""
    for k in range(NX_DYN):
        xp[k] = y[k]
    for k in range(NX_DYN):
        eps = 1e-7 * max(1.0, abs(y[k]))
        xp[k] = y[k] + eps
        dynamics(xp, u, p, fp, diag, False)
        inv = 1.0 / eps
        for i in range(NX_DYN):
            jac[i, k] = (fp[i] - f0[i]) * inv
        xp[k] = y[k]


@njit
def _newton_matrix(jac: np.ndarray, m: np.ndarray, piv: np.ndarray, hg: float) -> bool:
    for i in range(NX_DYN):
        for j in range(NX_DYN):
            m[i, j] = -hg * jac[i, j]
        m[i, i] += 1.0
    return _lu_factor(m, piv, NX_DYN)


@njit
def _solve_stage(rhs: np.ndarray, z: np.ndarray, u: np.ndarray, p: np.ndarray, hg: float,
                 ws: np.ndarray, jac: np.ndarray, m: np.ndarray, piv: np.ndarray,
                 stats: np.ndarray, fz: np.ndarray) -> bool:
    """
    Newton on z = rhs + hg f(z) (dynamic states only); z holds the guess.

    Stops when the last correction is within tolerance, or when it is close
    (<= 10 tol) and the observed contraction rate theta says the remaining
    error theta / (1 - theta) |dz| is (Hairer & Wanner IV.8). The rate rule
    alone is not trusted further: across the kinks of the friction law a
    sudden drop in |dz| does not mean linear convergence.
    """
    g = ws[_W_G]
    d = ws[_W_D]
    diag = ws[_W_DIAG:_W_DIAG + 4]
    last = 1e300
    refreshed = False
    eta = 1e300
    for it in range(_NEWTON_MAX):
        dynamics(z, u, p, fz, diag, False)
        for i in range(NX_DYN):
            g[i] = -(z[i] - rhs[i] - hg * fz[i])
            d[i] = g[i]
        _lu_solve(m, piv, d, NX_DYN)
        err = 0.0
        for i in range(NX_DYN):
            z[i] += d[i]
            e = abs(d[i]) / (_ATOL + _RTOL * abs(z[i]))
            if e > err:
                err = e
        stats[S_NEWTON_ITERS] += 1
        if not math.isfinite(err):
            return False
        if it > 0:
            theta = err / last
            if theta < 0.5:
                eta = theta / (1.0 - theta)
            else:
                eta = 1e301   # diverging or stalling
        if err <= 1.0 or (err <= 10.0 and eta * err <= 1.0):
            if it + 1 >= _SLOW_NEWTON:
                stats[S_JAC_AGE] = _JAC_MAX_AGE   # rebuild at the next step
            return True
        if it >= 1 and eta > 1e300:
            if refreshed:
                return False
            # Newton stalls on a stale Jacobian (e.g. across the friction
            # peak): refresh it at the current iterate once.
            dynamics(z, u, p, fz, diag, False)
            _jacobian(z, u, p, fz, jac, ws[_W_XP], ws[_W_G], diag)
            stats[S_JAC_EVALS] += 1
            if not _newton_matrix(jac, m, piv, hg):
                return False
            refreshed = True
            stats[S_JAC_AGE] = 0
            eta = 1e300
            last = 1e300
            continue
        last = err
    return False


@njit
def _sdirk_once(x: np.ndarray, u: np.ndarray, p: np.ndarray, h: float, ws: np.ndarray,
                jac: np.ndarray, m: np.ndarray, piv: np.ndarray, stats: np.ndarray) -> bool:
    """One SDIRK step of size h; x is overwritten only on success."""
    y0 = ws[_W_Y0]
    z = ws[_W_Z]
    k1 = ws[_W_K1]
    f0 = ws[_W_F0]
    pk1 = ws[_W_PK1]
    uh = ws[_W_UH]
    diag = ws[_W_DIAG:_W_DIAG + 4]
    hg = h * GAMMA
    for i in range(NX):
        y0[i] = x[i]
    same_input = uh[NU] == h
    for j in range(NU):
        if uh[j] != u[j]:
            same_input = False
    # f(y0) is the last stage derivative of the previous step (the method is
    # stiffly accurate), kept in f0 when x was not changed from outside.
    fresh = stats[S_JAC_AGE] >= _JAC_MAX_AGE or not same_input
    if fresh or uh[NU + 2] != 1.0:
        dynamics(y0, u, p, f0, diag, False)
    if fresh:
        _jacobian(y0, u, p, f0, jac, ws[_W_XP], ws[_W_G], diag)
        stats[S_JAC_EVALS] += 1
        stats[S_JAC_AGE] = 0
        for j in range(NU):
            uh[j] = u[j]
        uh[NU] = h
        if not _newton_matrix(jac, m, piv, hg):
            uh[NU] = -1.0
            return False
    stats[S_JAC_AGE] += 1
    # Stage 1: Z1 = y0 + h g f(Z1). Guess: f at t + g h extrapolated from the
    # previous step's stage-1 derivative (at t - h + g h) and f(y0) (at t),
    # when those belong to this input and step size.
    reuse = uh[NU + 2] == 1.0 and same_input
    ext = GAMMA / (1.0 - GAMMA)
    for i in range(NX_DYN):
        fg = f0[i] + ext * (f0[i] - k1[i]) if reuse else f0[i]
        z[i] = y0[i] + hg * fg
    uh[NU + 2] = 0.0
    if not _solve_stage(y0, z, u, p, hg, ws, jac, m, piv, stats, ws[_W_F]):
        return False
    for i in range(NX_DYN):
        k1[i] = (z[i] - y0[i]) / hg   # f(Z1) without re-amplifying Newton error
    # Pose of stage 1 (explicit given Z1).
    yaw1 = y0[YAW] + hg * z[YAW_RATE]
    c, s = math.cos(yaw1), math.sin(yaw1)
    pk1[X] = z[VX] * c - z[VY] * s
    pk1[X + 1] = z[VX] * s + z[VY] * c
    pk1[YAW] = z[YAW_RATE]
    # Stage 2: Z2 = y0 + h (1-g) K1 + h g f(Z2).
    rhs = ws[_W_RHS]
    a21 = h * (1.0 - GAMMA)
    for i in range(NX_DYN):
        rhs[i] = y0[i] + a21 * k1[i]
        # f at t + h extrapolated linearly from f(y0) (t) and K1 (t + g h)
        z[i] = rhs[i] + hg * (f0[i] + (k1[i] - f0[i]) / GAMMA)
    if not _solve_stage(rhs, z, u, p, hg, ws, jac, m, piv, stats, ws[_W_F]):
        return False
    yaw2 = y0[YAW] + a21 * pk1[YAW] + hg * z[YAW_RATE]
    c, s = math.cos(yaw2), math.sin(yaw2)
    x[X] = y0[X] + a21 * pk1[X] + hg * (z[VX] * c - z[VY] * s)
    x[X + 1] = y0[X + 1] + a21 * pk1[X + 1] + hg * (z[VX] * s + z[VY] * c)
    x[YAW] = yaw2
    for i in range(NX_DYN):
        x[i] = z[i]
        f0[i] = (z[i] - rhs[i]) / hg     # f(y1), the next step's f(y0)
    uh[NU + 2] = 1.0
    return True


@njit
def step(x: np.ndarray, u: np.ndarray, p: np.ndarray, h: float, ws: np.ndarray,
         jac: np.ndarray, m: np.ndarray, piv: np.ndarray, stats: np.ndarray) -> bool:
    """Advance the state in place by h, halving the step if Newton fails."""
    stats[S_STEPS] += 1
    if _sdirk_once(x, u, p, h, ws, jac, m, piv, stats):
        return True
    stats[S_JAC_AGE] = _JAC_MAX_AGE
    n = 2
    while n <= 64:
        stats[S_SUBSTEPS] += 1
        ok = True
        for i in range(NX):
            ws[_W_SAVE, i] = x[i]   # keep x to retry from
        for _ in range(n):
            if not _sdirk_once(x, u, p, h / n, ws, jac, m, piv, stats):
                stats[S_JAC_AGE] = _JAC_MAX_AGE
                ok = False
                break
        if ok:
            return True
        for i in range(NX):
            x[i] = ws[_W_SAVE, i]
        n *= 2
    stats[S_FAILURES] += 1
    return False


@njit
def run(x: np.ndarray, u: np.ndarray, p: np.ndarray, h: float, n_steps: int,
        ws: np.ndarray, jac: np.ndarray, m: np.ndarray, piv: np.ndarray,
        stats: np.ndarray) -> bool:
    """n_steps fixed steps with a constant (zero-order-held) input."""
    ok = True
    for _ in range(n_steps):
        if not step(x, u, p, h, ws, jac, m, piv, stats):
            ok = False
    return ok


@njit(parallel=True)
def run_batch(xs: np.ndarray, us: np.ndarray, ps: np.ndarray, h: float, n_steps: int,
              ws: np.ndarray, jac: np.ndarray, m: np.ndarray, piv: np.ndarray,
              stats: np.ndarray) -> None:
    """n_steps for each of N vehicles (rows), in parallel over vehicles."""
    for k in prange(xs.shape[0]):
        for _ in range(n_steps):
            step(xs[k], us[k], ps[k], h, ws[k], jac[k], m[k], piv[k], stats[k])


class Workspace:
    """Preallocated scratch of one vehicle (or N with ``n``)."""

    def __init__(self, n: int | None = None) -> None:
        lead = () if n is None else (n,)
        self.ws = np.zeros(lead + (NWS, NX))
        self.jac = np.zeros(lead + (NX_DYN, NX_DYN))
        self.m = np.zeros(lead + (NX_DYN, NX_DYN))
        self.piv = np.zeros(lead + (NX_DYN,), dtype=np.int64)
        self.stats = np.zeros(lead + (NSTATS,), dtype=np.int64)
        self.stats[..., S_JAC_AGE] = _JAC_MAX_AGE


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
        self.set_params(params)
        self.x = np.array(x0, dtype=np.float64)
        if self.x.shape != (NX,) or not np.all(np.isfinite(self.x)):
            raise InputError(f'x0: expected {NX} finite values, got {x0!r}')
        self.u = np.zeros(NU)
        self.t = 0.0
        self.steps = 0
        self._work = Workspace()

    @property
    def stats(self) -> np.ndarray:
        """Counters: steps, Newton iterations, Jacobians, step halvings, failures."""
        return self._work.stats

    def set_params(self, params: ModelParams) -> None:
        """Swap parameters (e.g. the surface) between steps."""
        self.params = params
        self.p = params.to_array()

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
    """N independent cars stepped together (sweeps, identification)."""

    def __init__(self, params: list[ModelParams] | ModelParams, x0: np.ndarray,
                 dt_s: float = 1e-3) -> None:
        self.dt_s = check_step(dt_s)
        self.x = np.array(x0, dtype=np.float64)
        if self.x.ndim != 2 or self.x.shape[1] != NX:
            raise InputError(f'x0: expected shape (N, {NX}), got {self.x.shape}')
        n = self.x.shape[0]
        if isinstance(params, ModelParams):
            self.p = np.tile(params.to_array(), (n, 1))
        else:
            if len(params) != n:
                raise InputError(f'params: expected {n} entries, got {len(params)}')
            self.p = np.stack([q.to_array() for q in params])
        assert self.p.shape == (n, NP)
        self.u = np.zeros((n, NU))
        self._work = Workspace(n)

    @property
    def stats(self) -> np.ndarray:
        """Per-vehicle counters (see :class:`Integrator`)."""
        return self._work.stats

    def advance(self, n_steps: int = 1) -> None:
        """Take n fixed steps for every vehicle with its held input row."""
        w = self._work
        run_batch(self.x, self.u, self.p, self.dt_s, n_steps, w.ws, w.jac, w.m, w.piv, w.stats)
