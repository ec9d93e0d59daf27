"""
The whole-scenario kernel: zero-order-held inputs, fixed steps, sampled output, one call.

Compiled by numba (JIT) and ahead of time (:mod:`.aot`) from this one source.
"""
from __future__ import annotations

import numpy as np

from .actuators import run_actuated
from .integrator import run
from ..model.jit import njit
from ..model.vehicle import dynamics, NU, NX


@njit
def simulate_kernel(x: np.ndarray, p: np.ndarray, h: float, change_steps: np.ndarray,
                    change_inputs: np.ndarray, steps_per_out: int, n_out: int,
                    out_x: np.ndarray, out_u: np.ndarray, out_d: np.ndarray,
                    ws: np.ndarray, jac: np.ndarray, m: np.ndarray, piv: np.ndarray,
                    stats: np.ndarray, u: np.ndarray, xdot: np.ndarray, c: np.ndarray,
                    act: np.ndarray, buf: np.ndarray, ua: np.ndarray,
                    actuated: bool) -> None:
    """
    Run the scenario; with ``actuated`` the commands ``u`` pass the actuators (into ``ua``).

    ``out_u`` gets the input the car sees: the command, or the actuators' output.
    """
    k_change = 0
    n_change = change_steps.shape[0]
    step_i = 0
    seen = ua if actuated else u
    for k in range(n_out):
        target = k * steps_per_out
        while step_i < target:
            # apply every input change due at or before this step
            while k_change < n_change and change_steps[k_change] <= step_i:
                for j in range(NU):
                    u[j] = change_inputs[k_change, j]
                k_change += 1
            nxt = target
            if k_change < n_change and change_steps[k_change] < nxt:
                nxt = change_steps[k_change]
            if actuated:
                run_actuated(x, u, p, c, act, buf, h, nxt - step_i, ws, jac, m, piv, stats, ua)
            else:
                run(x, u, p, h, nxt - step_i, ws, jac, m, piv, stats)
            step_i = nxt
        while k_change < n_change and change_steps[k_change] <= step_i:
            for j in range(NU):
                u[j] = change_inputs[k_change, j]
            k_change += 1
        for j in range(NX):
            out_x[k, j] = x[j]
        for j in range(NU):
            out_u[k, j] = seen[j]
        dynamics(x, seen, p, xdot, out_d[k], True)
