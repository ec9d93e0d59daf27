"""
Core speed, side by side in one run (no timed assertions anywhere else).

1. ``fourwd-sim simulate`` as a whole command on 120 s of driving at 1 ms:
   real-time factor.
2. The same inputs through scipy's LSODA (rtol 1e-6), restarted at every
   input change, with the same compiled right-hand side: ratio of times.
3. The batch integrator: vehicle-steps per second.
4. The pure-Python path (NUMBA_DISABLE_JIT=1) for scale.

Run: ``tools/loopback-only .venv/bin/python benchmarks/bench_core.py`` (make bench).
"""
from __future__ import annotations

import json
import os
from pathlib import Path
import subprocess
import sys
import tempfile
import time

from fourwd_sim.core.loop.scenario import parse_scenario, simulate
from fourwd_sim.core.model.kernel_layout import param_array
from fourwd_sim.core.model.vehicle import dynamics, free_rolling_state, ND, NX
from fourwd_sim.core.solver.integrator import BatchIntegrator, S_JAC_EVALS, S_NEWTON_ITERS, S_STEPS
from fourwd_sim.params.files import default_params
import numpy as np
from scipy.integrate import solve_ivp

DURATION = 120.0


def scenario_doc(seed: int = 7, period_s: float = 0.5) -> dict:
    """Seeded driving: a new steering/torque command every period_s, in range."""
    rng = np.random.default_rng(seed)
    inputs = []
    for k in range(int(round(DURATION / period_s))):
        tq = float(rng.uniform(-0.05, 0.08))
        diff = float(rng.uniform(-0.02, 0.02))
        inputs.append({'t': period_s * k, 'steering': float(rng.uniform(-0.15, 0.15)),
                       'torques': [tq - diff, tq + diff, tq - diff, tq + diff]})
    return {'initial_speed': 3.0, 'duration': DURATION, 'output_rate': 100, 'inputs': inputs}


def time_cli(doc: dict, suffix: str = '.json') -> float:
    """Best of three runs of the whole ``fourwd-sim simulate`` command, s."""
    import yaml

    with tempfile.TemporaryDirectory() as d:
        sc = Path(d) / f's{suffix}'
        sc.write_text(json.dumps(doc) if suffix == '.json' else yaml.safe_dump(doc))
        cmd = [sys.executable, '-m', 'fourwd_sim.cli', 'simulate', '--scenario', str(sc),
               '--out', str(Path(d) / 'o.csv')]
        subprocess.run(cmd, check=True)          # warm the numba cache
        best = float('inf')
        for _ in range(3):
            t0 = time.perf_counter()
            subprocess.run(cmd, check=True)
            best = min(best, time.perf_counter() - t0)
    return best


def time_lsoda(params, sc) -> tuple[float, int]:
    p = param_array(params)
    diag = np.empty((4, ND))
    x = free_rolling_state(params, sc.initial_speed)
    bounds = list(sc.times) + [sc.duration]
    n_f = 0
    t0 = time.perf_counter()
    for k in range(len(sc.times)):
        u = sc.inputs[k].copy()

        def rhs(t, y, u=u):
            xd = np.empty(NX)
            dynamics(y, u, p, xd, diag, False)
            return xd
        sol = solve_ivp(rhs, (bounds[k], bounds[k + 1]), x, method='LSODA', rtol=1e-6,
                        atol=1e-8, t_eval=np.arange(bounds[k], bounds[k + 1] - 1e-12, 0.01))
        x = sol.y[:, -1] if sol.t[-1] == bounds[k + 1] else solve_ivp(
            rhs, (sol.t[-1], bounds[k + 1]), sol.y[:, -1], method='LSODA', rtol=1e-6,
            atol=1e-8).y[:, -1]
        n_f += sol.nfev
    return time.perf_counter() - t0, n_f


def time_batch(params, n: int = 2000, steps: int = 500) -> float:
    rng = np.random.default_rng(3)
    x0 = np.stack([free_rolling_state(params, v) for v in rng.uniform(0.5, 6.0, n)])
    b = BatchIntegrator(params, x0)
    b.u[:, 0] = rng.uniform(-0.2, 0.2, n)
    b.u[:, 1:] = rng.uniform(-0.05, 0.1, (n, 1))
    b.advance(2)                                   # compile / load cache
    t0 = time.perf_counter()
    b.advance(steps)
    return n * steps / (time.perf_counter() - t0)


def time_pure(seconds: float = 1.0) -> float:
    code = ('import time\nfrom fourwd_sim.params.files import default_params\n'
            'from fourwd_sim.core.solver.integrator import Integrator\n'
            'from fourwd_sim.core.model.vehicle import free_rolling_state\n'
            'p = default_params(); i = Integrator(p, free_rolling_state(p, 3.0))\n'
            'i.set_input([0.1, 0.03, 0.03, 0.03, 0.03]); t0 = time.perf_counter()\n'
            f'i.advance({int(seconds * 1000)}); print(time.perf_counter() - t0)\n')
    out = subprocess.run([sys.executable, '-c', code], check=True, capture_output=True,
                         text=True, env=dict(os.environ, NUMBA_DISABLE_JIT='1')).stdout
    return seconds / float(out)


def time_torque_only_map(params) -> tuple[float, float]:
    """Seconds to compute one car's torque-only map, and to read it from the cache."""
    from fourwd_sim.core.control.torque_only import compute_torque_only_map, torque_only_map

    compute_torque_only_map(params)                 # warm: the solver's first call
    t0 = time.perf_counter()
    compute_torque_only_map(params)
    t_compute = time.perf_counter() - t0
    torque_only_map(params)                         # stored
    torque_only_map.cache_clear()
    t0 = time.perf_counter()
    torque_only_map(params)
    return t_compute, time.perf_counter() - t0


def main() -> None:
    params = default_params()
    doc = scenario_doc()
    sc = parse_scenario(doc)
    t_cli = time_cli(doc)
    doc20 = scenario_doc(period_s=0.05)
    t_cli20 = {s: time_cli(doc20, s) for s in ('.json', '.yaml')}
    simulate(params, sc)                           # warm
    t_core = t_lsoda = float('inf')
    for _ in range(3):                             # best of 3, interleaved
        t0 = time.perf_counter()
        stats = simulate(params, sc).stats
        t_core = min(t_core, time.perf_counter() - t0)
        t, nfev = time_lsoda(params, sc)
        t_lsoda = min(t_lsoda, t)
    # the same comparison when the inputs change at 20 Hz (a driver or a
    # planner at 20 Hz): LSODA restarts 2400 times
    sc20 = parse_scenario(scenario_doc(period_s=0.05))
    simulate(params, sc20)
    t_core20 = t_lsoda20 = float('inf')
    for _ in range(3):
        t0 = time.perf_counter()
        simulate(params, sc20)
        t_core20 = min(t_core20, time.perf_counter() - t0)
        t, nfev20 = time_lsoda(params, sc20)
        t_lsoda20 = min(t_lsoda20, t)
    vsps = time_batch(params)
    rtf_pure = time_pure()
    t_map, t_map_read = time_torque_only_map(params)
    print(f'scenario: {DURATION:.0f} s of driving, {len(sc.times)} input changes, 1 ms steps')
    print(f'fourwd-sim simulate (whole command):  {t_cli:7.3f} s  -> '
          f'{DURATION / t_cli:7.1f}x real time')
    for suffix, t in t_cli20.items():
        print(f'  inputs at 20 Hz ({len(doc20["inputs"])}), {suffix[1:]:4s} scenario:  '
              f'{t:7.3f} s  -> '
              f'{DURATION / t:7.1f}x real time')
    print(f'core simulate() in process:           {t_core:7.3f} s  -> '
          f'{DURATION / t_core:7.1f}x real time')
    steps = stats[S_STEPS]
    print(f'  per step: {1e9 * t_core / steps:5.0f} ns, {stats[S_NEWTON_ITERS] / steps:.2f} '
          f'Newton iterations, {stats[S_JAC_EVALS] / steps:.3f} Jacobians')
    print(f'scipy LSODA rtol 1e-6, restarted:     {t_lsoda:7.3f} s  ({nfev} f-evals)')
    print(f'  speed-up of the fixed-step core over LSODA: {t_lsoda / t_core:6.1f}x')
    print(f'inputs at 20 Hz ({len(sc20.times)} changes): core {t_core20:.3f} s, LSODA '
          f'{t_lsoda20:.3f} s ({nfev20} f-evals) -> {t_lsoda20 / t_core20:.1f}x')
    print(f'  the whole simulate command vs LSODA alone at 20 Hz: '
          f'{t_lsoda20 / t_cli20[".json"]:.1f}x (JSON), '
          f'{t_lsoda20 / t_cli20[".yaml"]:.1f}x (YAML)')
    print(f'batch integrator (2000 cars):         {vsps:10.3e} vehicle-steps/s')
    print(f'pure-Python path (NUMBA_DISABLE_JIT): {rtf_pure:7.2f}x real time')
    print(f'torque-only map, one car and surface: {t_map:7.3f} s to compute, '
          f'{1e3 * t_map_read:.2f} ms from the cache')


if __name__ == '__main__':
    main()
