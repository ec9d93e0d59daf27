"""The kernels compiled at set-up: the same numbers as the JIT, and no numba on simulate's path."""
from __future__ import annotations

import json
import os
from pathlib import Path
import subprocess
import sys

from fourwd_sim.core.loop.scenario import parse_scenario, simulate
from fourwd_sim.core.solver import aot
import numpy as np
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


def test_the_ahead_of_time_module_is_kept_per_cpu(monkeypatch) -> None:
    here = aot.aot_dir()
    monkeypatch.setenv('NUMBA_CPU_NAME', 'x86-64')
    assert aot.aot_dir() != here
    assert aot.aot_dir().name.split('-')[0] == here.name.split('-')[0]    # same sources


def test_without_a_c_compiler_simulate_gives_the_same_csv_through_the_jit(tmp_path) -> None:
    # numba.pycc is deprecated and needs a C compiler: the ahead-of-time build is optional
    from fourwd_sim.core.model import jit

    scenario = tmp_path / 's.json'
    scenario.write_text(json.dumps({'duration': 3.0, 'initial_speed': 2.0, 'inputs': [
        {'t': 0.0, 'steering': 0.1, 'torques': [0.2] * 4},
        {'t': 1.5, 'steering': -0.2, 'torques': [-0.1, 0.1, -0.1, 0.1]}]}))
    (tmp_path / 'bin').mkdir()           # PATH: no cc, gcc or clang
    no_cc = dict(os.environ, HOME=str(tmp_path / 'home'), PATH=str(tmp_path / 'bin'),
                 NUMBA_CACHE_DIR=jit.CACHE_DIR)   # the JIT kernels of this set-up
    setup = subprocess.run([sys.executable, '-m', 'fourwd_sim.core.kernels'], env=no_cc,
                           capture_output=True, text=True, timeout=600)
    assert setup.returncode == 0, setup.stderr
    assert 'simulate kernel not compiled ahead of time' in setup.stderr, setup.stderr
    assert not list((tmp_path / 'home').rglob('_fourwd_aot*.so'))

    def csv(env: dict, name: str) -> bytes:
        out = tmp_path / name
        subprocess.run([sys.executable, '-m', 'fourwd_sim.cli', 'simulate', '--scenario',
                        str(scenario), '--out', str(out)], env=env, check=True, timeout=600,
                       capture_output=True)
        return out.read_bytes()

    assert aot.load() is not None
    assert csv(no_cc, 'jit.csv') == csv(dict(os.environ), 'aot.csv')


_REPLAY = """
import sys
import numpy as np
from fourwd_sim.core import load_params
from fourwd_sim.core.loop.stepping import SteppingSession
params = load_params(sys.argv[1])
if sys.argv[2] == 'observer first':
    from fourwd_sim.core.control.observer import SideSlipObserver
    SideSlipObserver(params, vx0_m_s=1.0).update(0.01, 0.1, 0.5, 0.2, np.full(4, 20.0), 0.01)
s = SteppingSession(params, 1e-3, 0.0, 0.5)
rng = np.random.default_rng(3)
for k in range(60):
    s.set_steering(0, 0.1 * np.sin(0.2 * k))
    s.set_torques(0, rng.uniform(0.05, 0.3, 4), s.time_s)
    s.advance_to((k + 1) * 0.01)
np.save(sys.argv[3], s.state(0))
"""


def test_the_integrator_does_not_depend_on_what_the_process_ran_first(
        tmp_path, config_dir) -> None:
    # a compiled caller's call to dynamics resolved to whichever copy of it the process
    # loaded first: an IMU sample or the observer before the first step changed the car's
    # last bits (the realistic car on sensors: 8e-15 m/s offline against the nodes)
    script = tmp_path / 'replay.py'
    script.write_text(_REPLAY)
    out = {}
    for how in ('observer first', 'integrator first'):
        out[how] = tmp_path / f'{how.replace(" ", "_")}.npy'
        subprocess.run([sys.executable, str(script), str(config_dir / 'model_car_realistic.yaml'),
                        how, str(out[how])], check=True, timeout=300)
    a, b = (np.load(p) for p in out.values())
    assert np.array_equal(a, b)
    assert np.all(np.isfinite(a)) and a[0] > 0.5            # it drove (vx, m/s)


def test_a_set_up_is_kept_per_toolchain(monkeypatch) -> None:
    # make test-oldest's venv (another numba) shares the home with make test's: its set-up
    # must not find this one's kernels "up to date"
    from importlib import metadata

    from fourwd_sim.core.model import jit

    here = jit._toolchain_tag()
    real = metadata.version
    monkeypatch.setattr(metadata, 'version',
                        lambda dist: '0.58.1' if dist == 'numba' else real(dist))
    other = jit._toolchain_tag()
    assert other != here
    assert jit.BUILD_KEY.startswith(jit.SOURCE_DIGEST) and jit.BUILD_KEY.endswith(here)
    assert aot.aot_dir().name.startswith(jit.BUILD_KEY)
    assert Path(jit.CACHE_DIR).name == jit.BUILD_KEY
