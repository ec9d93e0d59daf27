"""
Steady cornering of the nonlinear model at held speed: root finding and continuation.

What `fourwd-sim limits` reports and what the reference model's torque-only bound
uses: one solver, so that the bound and the column are the same number.
"""
from __future__ import annotations

from dataclasses import dataclass
import math

import numpy as np

from ..model.kernel_layout import param_array
from ..model.vehicle import (dynamics, free_rolling_state, ND, NX, NX_DYN, OMEGA_FL, STEERING,
                             TAU_FL, VX, VY, YAW_RATE)
from ...params.model_params import ModelParams

#: Left/right sign of each wheel (FL, FR, RL, RR) for a torque difference: right
#: wheels get +diff, left wheels -diff, so a positive difference turns left.
SIDE = np.array([-1.0, 1.0, -1.0, 1.0])
#: Where a branch ends (CSV column ``limited_by``).
FOLD, UNSTABLE, SIDE_SLIP, COMMAND_LIMIT, TORQUE_LIMIT = (
    'fold', 'unstable', 'side_slip', 'steering_limit', 'torque_limit')
#: Scaled residual below which a state counts as steady (N, N m).
RESIDUAL_TOL = 1e-7
#: Largest real part of an eigenvalue of a stable state (1/s): a margin for round-off.
STABLE_EIG = -1e-6


def central_jacobian(fun, y: np.ndarray) -> np.ndarray:
    """
    Return d fun / d y (NX_DYN x y.size) by central differences.

    The steps have absolute floors: MINPACK's relative steps vanish for a side slip of
    1e-25 rad and stall the solver.
    """
    out = np.zeros((NX_DYN, y.size))
    for j in range(y.size):
        h = 1e-7 * max(1.0, abs(y[j]))
        yp, ym = y.copy(), y.copy()
        yp[j] += h
        ym[j] -= h
        out[:, j] = (fun(yp) - fun(ym)) / (2 * h)
    return out


@dataclass(frozen=True)
class SteadyState:
    """A steady state at held speed, and whether it is admissible."""

    z: np.ndarray          # [beta, r, omega x 4, tau0]
    stable: bool
    max_eig: float         # 1/s, largest real part (lateral and wheel modes)
    torques: np.ndarray    # N m per wheel

    @property
    def beta(self) -> float:
        return float(self.z[0])

    @property
    def yaw_rate(self) -> float:
        return float(self.z[1])


class SteadySolver:
    """
    Steady cornering at held speed V: root finding on the model itself.

    Unknowns z = [beta, r, omega_FL..RR, tau0]; the wheels get tau0 + SIDE *
    diff. Equations: the seven force-state derivatives vanish (residuals
    scaled to forces and torques). Stability: eigenvalues of the Jacobian of
    (vy, r, omega) at fixed vx and inputs.
    """

    def __init__(self, params: ModelParams, speed_m_s: float) -> None:
        self.params = params
        self.p = param_array(params)
        self.v = float(speed_m_s)
        veh = params.vehicle
        self.scale = np.array([veh.mass, veh.mass, veh.yaw_inertia] + [veh.wheel_inertia] * 4)
        self.tau_max = veh.max_wheel_torque
        self._x = np.zeros(NX)
        self._u = np.zeros(5)
        self._xd = np.zeros(NX)
        self._diag = np.zeros((4, ND))

    def initial(self) -> np.ndarray:
        """Straight driving: free rolling, the torque that holds the speed."""
        x = free_rolling_state(self.params, self.v)
        veh = self.params.vehicle
        tau0 = veh.rolling_resistance * veh.mass * veh.gravity * self.params.front_static_radius
        return np.concatenate([[0.0, 0.0], x[OMEGA_FL:OMEGA_FL + 4], [tau0 / 4.0]])

    def _set(self, z: np.ndarray, delta: float, diff: float) -> None:
        self._x[VX] = self.v * math.cos(z[0])
        self._x[VY] = self.v * math.sin(z[0])
        self._x[YAW_RATE] = z[1]
        self._x[OMEGA_FL:OMEGA_FL + 4] = z[2:6]
        self._u[STEERING] = delta
        self._u[TAU_FL:TAU_FL + 4] = z[6] + SIDE * diff

    def residual(self, z: np.ndarray, delta: float, diff: float) -> np.ndarray:
        """Scaled derivatives of the force states (zero at a steady state)."""
        self._set(z, delta, diff)
        dynamics(self._x, self._u, self.p, self._xd, self._diag, False)
        return self._xd[:NX_DYN] * self.scale

    def jacobian(self, z: np.ndarray, delta: float, diff: float) -> np.ndarray:
        """Return the residual's Jacobian (:func:`central_jacobian`)."""
        return central_jacobian(lambda q: self.residual(q, delta, diff), z)

    def max_eig(self, z: np.ndarray, delta: float, diff: float) -> float:
        """Largest real part of the lateral and wheel modes at held speed, 1/s."""
        self._set(z, delta, diff)
        x0 = self._x.copy()
        idx = [VY, YAW_RATE, OMEGA_FL, OMEGA_FL + 1, OMEGA_FL + 2, OMEGA_FL + 3]
        jac = np.zeros((6, 6))
        for j, k in enumerate(idx):
            h = 1e-6 * max(1.0, abs(x0[k]))
            cols = []
            for sgn in (1.0, -1.0):
                x = x0.copy()
                x[k] += sgn * h
                dynamics(x, self._u, self.p, self._xd, self._diag, False)
                cols.append(self._xd[idx].copy())
            jac[:, j] = (cols[0] - cols[1]) / (2 * h)
        return float(np.max(np.linalg.eigvals(jac).real))

    def solve(self, delta: float, diff: float, guess: np.ndarray) -> SteadyState | None:
        """Return the steady state nearest the guess, or None when none converges."""
        from scipy.optimize import root

        sol = root(self.residual, np.array(guess, dtype=float), args=(delta, diff),
                   method='hybr', jac=self.jacobian, options={'xtol': 1e-12, 'maxfev': 200})
        z = sol.x
        if not np.all(np.isfinite(z)) or np.max(np.abs(self.residual(z, delta, diff))) \
                > RESIDUAL_TOL:
            return None
        if abs(z[0]) >= math.pi / 2 or np.any(z[2:6] < 0.0):
            return None     # not driving forwards: not a cornering state
        eig = self.max_eig(z, delta, diff)
        return SteadyState(z, eig < STABLE_EIG, eig, z[6] + SIDE * diff)

    def solve_at_yaw_rate(self, yaw_rate: float, vary: str, guess: np.ndarray,
                          q_guess: float) -> tuple[float, SteadyState] | None:
        """
        Return (input, state) of the steady state at a given yaw rate (rad/s), or None.

        The input ``vary`` ('delta', rad, or 'diff', N m) is the unknown instead of r: at a
        fold of the input r is the well-conditioned parameter (the input has its maximum
        there, r rises on through it), so the fold's yaw rate is found to any resolution.
        """
        from scipy.optimize import root

        def unpack(y: np.ndarray) -> tuple[np.ndarray, float, float]:
            z = np.concatenate(([y[0], yaw_rate], y[1:6]))
            return (z, y[6], 0.0) if vary == 'delta' else (z, 0.0, y[6])

        def res(y: np.ndarray) -> np.ndarray:
            return self.residual(*unpack(y))

        y0 = np.concatenate(([guess[0]], guess[2:7], [q_guess]))
        sol = root(res, y0, method='hybr', jac=lambda y: central_jacobian(res, y),
                   options={'xtol': 1e-12, 'maxfev': 200})
        y = sol.x
        if not np.all(np.isfinite(y)) or np.max(np.abs(res(y))) > RESIDUAL_TOL:
            return None
        z, delta, diff = unpack(y)
        if abs(z[0]) >= math.pi / 2 or np.any(z[2:6] < 0.0):
            return None
        eig = self.max_eig(z, delta, diff)
        return float(y[6]), SteadyState(z, eig < STABLE_EIG, eig, z[6] + SIDE * diff)


#: Resolution of a fold's yaw rate, relative: the values reported there (a_y = v r, the
#: torque-only r) within 0.5 % (before, the input's own resolution left them 0.4-2.8 %
#: low, 20 % on ice at 8 m/s).
FOLD_RESOLUTION = 0.001


def steering_resolution(value: float) -> float:
    """Steering resolution (rad): 0.5 % or 0.001 rad, whichever is larger."""
    return max(0.005 * abs(value), 0.001)


def torque_resolution(value: float) -> float:
    """Torque-difference resolution (N m): 0.1 % or 1e-5 N m."""
    return max(0.001 * abs(value), 1e-5)


def branch_limit(solver: SteadySolver, vary: str, upper: float, max_side_slip: float,
                 tol=steering_resolution) -> tuple[float, SteadyState | None, float, str, list]:
    """
    Follow the main branch from 0 in ``vary`` ('delta' or 'diff') up to ``upper``.

    Returns (last admissible value, its state, first inadmissible value (NaN:
    none), why it is not admissible, every admissible (value, state) on the way).
    """
    def at(q: float, guess: np.ndarray) -> SteadyState | None:
        return solver.solve(q, 0.0, guess) if vary == 'delta' else solver.solve(0.0, q, guess)

    def why_not(st: SteadyState | None) -> str | None:
        if st is None:
            return FOLD
        if not st.stable:
            return UNSTABLE
        if abs(st.beta) > max_side_slip:
            return SIDE_SLIP
        if math.isfinite(solver.tau_max) and np.max(np.abs(st.torques)) > solver.tau_max:
            return TORQUE_LIMIT
        return None

    good_q, good = 0.0, at(0.0, solver.initial())
    if good is None or why_not(good) is not None:
        return math.nan, good, 0.0, why_not(good) or FOLD, []
    path = [(0.0, good)]
    prev_q: float | None = None
    prev: SteadyState | None = None
    h = min(0.002, upper / 20)
    bad_q, reason = math.nan, COMMAND_LIMIT if vary == 'delta' else TORQUE_LIMIT

    def predict(q: float) -> np.ndarray:
        assert good is not None
        if prev is None or prev_q is None:
            return good.z
        return good.z + (good.z - prev.z) * (q - good_q) / (good_q - prev_q)

    def continuous(st: SteadyState, guess: np.ndarray, q: float) -> bool:
        # the corrector stays near the predictor: no jump to another branch
        step = abs(q - good_q)
        return (abs(st.beta - guess[0]) <= 0.02 + 2.0 * step
                and abs(st.yaw_rate - guess[1]) <= 0.1 + 10.0 * step)

    while good_q < upper:
        q = min(good_q + h, upper)
        guess = predict(q)
        st = at(q, guess)
        w = why_not(st)
        if st is not None and w is None and not continuous(st, guess, q):
            w = FOLD
        if st is not None and w is None:
            prev_q, prev, good_q, good = good_q, good, q, st
            path.append((q, st))
            h = min(2.0 * h, 0.02)
            continue
        if h > tol(good_q):
            h *= 0.5          # refine: bisection toward where it ends
            continue
        bad_q, reason = q, w or FOLD
        break
    if reason == FOLD:
        good_q, good = _past_the_input_fold(solver, vary, upper, max_side_slip, path)
    return good_q, good, bad_q, reason, path


def _past_the_input_fold(solver: SteadySolver, vary: str, upper: float, max_side_slip: float,
                         path: list) -> tuple[float, SteadyState]:
    """
    Follow the branch on in the yaw rate from its last state up to where it ends.

    Near a fold of the input the yaw rate rises steeply, so the input's resolution leaves
    the last state's r short of the fold's. Stepping r (the input now an unknown) to the
    fold resolves it to :data:`FOLD_RESOLUTION`; every admissible state on the way joins
    ``path``. Returns the largest admissible input and its state.
    """
    q0, st0 = path[-1]
    r0 = st0.yaw_rate
    if abs(r0) < 1e-9:
        return q0, st0
    sign = math.copysign(1.0, r0)
    step = 0.01 * abs(r0)
    best_q, best = q0, st0
    prev: tuple[float, SteadyState] | None = path[-2] if len(path) > 1 else None
    q, st = q0, st0
    while step > FOLD_RESOLUTION * abs(r0) / 2:
        r = st.yaw_rate + sign * step
        guess, q_guess = st.z, q
        if prev is not None and prev[1].yaw_rate != st.yaw_rate:
            w = (r - st.yaw_rate) / (st.yaw_rate - prev[1].yaw_rate)
            guess, q_guess = st.z + w * (st.z - prev[1].z), q + w * (q - prev[0])
        found = solver.solve_at_yaw_rate(r, vary, guess, q_guess)
        ok = found is not None and found[1].stable and abs(found[1].beta) <= max_side_slip \
            and 0.0 <= found[0] * sign <= upper and not (
                math.isfinite(solver.tau_max)
                and np.max(np.abs(found[1].torques)) > solver.tau_max) \
            and abs(found[1].beta - st.beta) <= 0.02
        if not ok:
            step *= 0.5
            continue
        assert found is not None
        prev, (q, st) = (q, st), found
        path.append((q, st))
        if abs(q) > abs(best_q):
            best_q, best = q, st
    return best_q, best
