"""The kernels compiled at set-up: the same numbers as the JIT, and no numba on simulate's path."""
from __future__ import annotations

import json
import subprocess
import sys

from fourwd_sim.core import aot
from fourwd_sim.core.scenario import parse_scenario, simulate
from numpy.testing import assert_array_equal


def test_the_ahead_of_time_kernel_gives_the_jits_numbers_bit_for_bit(car, rng) -> None:
    assert aot.load() is not None, 'set-up (make kernels) did not compile the simulate kernel'
    inputs = [{'t': 0.05 * k, 'steering': float(rng.uniform(-0.3, 0.3)),
               'torques': [float(v) for v in rng.uniform(-0.6, 0.6, 4)]} for k in range(100)]
    sc = parse_scenario({'duration': 5.0, 'initial_speed': 2.0, 'output_rate': 100,
                         'inputs': inputs})
    fast, jit = simulate(car, sc), simulate(car, sc, use_aot=False)
    assert_array_equal(fast.x, jit.x)
    assert_array_equal(fast.diag, jit.diag)
    assert_array_equal(fast.stats, jit.stats)
    assert fast.x[-1, 0] != jit.x[0, 0]      # it drove


def test_simulate_as_a_command_never_imports_numba(tmp_path) -> None:
    scenario = tmp_path / 's.json'
    doc = {'duration': 2.0, 'inputs': [{'t': 0.0, 'steering': 0.1, 'torques': [0.1] * 4}]}
    scenario.write_text(json.dumps(doc))
    code = ('import sys\n'
            'from fourwd_sim.cli import main\n'
            f'rc = main(["simulate", "--scenario", {str(scenario)!r}, "--out", '
            f'{str(tmp_path / "o.csv")!r}])\n'
            'print(rc, "numba" in sys.modules)\n')
    res = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                         timeout=300, check=True)
    assert res.stdout.split() == ['0', 'False']
    assert (tmp_path / 'o.csv').read_text().count('\n') == 2 * 100 + 2
