"""
The integrator's step helpers inlined against plain compiled calls: run and compile time.

:func:`fourwd_sim.core.solver.integrator.run` has numba inline its step helpers
(``integrator.STEP_HELPERS``, ``inline='always'``). This benchmark copies the package to
a temporary directory twice, once with the helpers inlined and once as plain compiled
calls, and in a fresh
process each (empty numba cache) times the compilation of the integrator and then 120 s
of driving through ``simulate`` (JIT, best of 5). Alternating rounds; medians and spread.

Run: ``tools/loopback-only .venv/bin/python benchmarks/bench_inlining.py [ROUNDS]``.
"""
from __future__ import annotations

import json
from pathlib import Path
import re
import shutil
import statistics
import subprocess
import sys
import tempfile

import fourwd_sim
from fourwd_sim.core.solver.integrator import STEP_HELPERS

PACKAGE = Path(fourwd_sim.__file__).parent
INTEGRATOR = Path('core') / 'solver' / 'integrator.py'

CHILD = r"""
import json, sys, time
t0 = time.perf_counter()
from fourwd_sim.params.files import default_params
from fourwd_sim.core.loop.scenario import parse_scenario, simulate
from fourwd_sim.core.solver.integrator import Integrator
from fourwd_sim.core.model.vehicle import free_rolling_state
sys.path.insert(0, sys.argv[1])
from bench_core import scenario_doc
p = default_params()
i = Integrator(p, free_rolling_state(p, 3.0))
t1 = time.perf_counter()
i.advance(1)                      # compiles the integrator (and the physics it calls)
compile_s = time.perf_counter() - t1
sc = parse_scenario(scenario_doc())
simulate(p, sc, use_aot=False)    # compiles the simulate kernel
best = float('inf')
for _ in range(5):
    t1 = time.perf_counter()
    simulate(p, sc, use_aot=False)
    best = min(best, time.perf_counter() - t1)
print(json.dumps({'compile_s': compile_s, 'simulate_120s_s': best}))
"""


def make_variant(root: Path, inline: bool) -> Path:
    """Copy the package below root, its step helpers inlined or plain calls."""
    dst = root / ('inline' if inline else 'calls')
    shutil.copytree(PACKAGE, dst / 'fourwd_sim',
                    ignore=shutil.ignore_patterns('__pycache__'))
    shutil.copytree(PACKAGE.parent / 'config', dst / 'config')
    src = dst / 'fourwd_sim' / INTEGRATOR
    text = src.read_text()
    for name in STEP_HELPERS:
        text, n = re.subn(rf"@njit(\(inline='always'\))?\ndef {name}\(",
                          (f"@njit(inline='always')\\ndef {name}(" if inline
                           else f'@njit\\ndef {name}('), text)
        if n != 1:
            raise SystemExit(f'bench_inlining: no @njit {name} in integrator.py')
    src.write_text(text)
    return dst


def measure(tree: Path, cache: Path) -> dict:
    shutil.rmtree(cache, ignore_errors=True)
    env = {'PYTHONPATH': str(tree), 'NUMBA_CACHE_DIR': str(cache), 'HOME': str(cache.parent),
           'PATH': '/usr/bin:/bin'}
    out = subprocess.run([sys.executable, '-c', CHILD, str(Path(__file__).parent)],
                         capture_output=True, text=True, env=env, cwd=tree)
    if out.returncode:
        raise SystemExit(f'bench_inlining: the {tree.name} run failed:\n{out.stderr}')
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    rounds = int(sys.argv[1]) if len(sys.argv) > 1 else 3
    with tempfile.TemporaryDirectory() as d:
        root = Path(d)
        trees = {'calls': make_variant(root, False), 'inline': make_variant(root, True)}
        res: dict[str, list[dict]] = {k: [] for k in trees}
        for r in range(rounds):
            for name, tree in trees.items():
                res[name].append(measure(tree, root / f'cache-{name}'))
                print(f'round {r + 1}/{rounds} {name}: {res[name][-1]}', flush=True)
    print(f'{"variant":8s} {"simulate 120 s (ms)":>22s} {"compile (s)":>14s}')
    for name, rows in res.items():
        sim = [1e3 * x['simulate_120s_s'] for x in rows]
        comp = [x['compile_s'] for x in rows]
        print(f'{name:8s} {statistics.median(sim):12.1f} +- {max(sim) - min(sim):5.1f}'
              f' {statistics.median(comp):8.1f} +- {max(comp) - min(comp):4.1f}')


if __name__ == '__main__':
    main()
