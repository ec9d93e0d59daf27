"""
Today's code against the golden outputs of ``test/golden.py``.

Offline: ``fourwd-sim simulate``'s table (ahead of time and JIT), the acceptance loop, the
limits. Over DDS: the ``closed_loop`` node and the three nodes in lockstep, every odometry
message. The goldens were written on another machine, so they are held at
:data:`golden.RTOL` of each column's scale (glibc's libm differs between processors);
what is a promise on one machine is held bit for bit: the nodes' loops against each
other and against the offline loop, computed here.

The offline outputs are computed in a fresh process, which loads the kernels from the cache
as every node and command does: a kernel compiled in the process that calls it (here, after
another test compiled a signature the set-up does not warm) can differ in the last bits,
since fast-math reassociation depends on what LLVM inlines (measured: up to 4e-13 on the
realistic car's actuated path, on the commit before the split too).
"""
from __future__ import annotations

import os
from pathlib import Path
import subprocess
import sys

import golden
import numpy as np
import pytest

_RUN = ('import sys; sys.path.insert(0, sys.argv[1]); import golden, numpy as np; '
        'np.savez(sys.argv[3], **getattr(golden, sys.argv[2])())')


def fresh(what: str, tmp_path: Path, env: dict[str, str] | None = None
          ) -> dict[str, np.ndarray]:
    """Run ``golden.<what>`` in a new process; return its arrays."""
    out = tmp_path / f'{what}.npz'
    res = subprocess.run([sys.executable, '-c', _RUN, str(Path(__file__).parent), what,
                          str(out)], capture_output=True, text=True, timeout=600,
                         env=None if env is None else dict(os.environ, **env))
    assert res.returncode == 0, res.stdout + res.stderr
    with np.load(out) as z:
        return {k: z[k] for k in z.files}


def worst_deviation(actual: np.ndarray, expected: np.ndarray) -> float:
    """Return the largest |actual - expected| as a fraction of its column's largest |value|."""
    a = np.atleast_2d(actual.T).T if actual.ndim == 1 else actual
    e = np.atleast_2d(expected.T).T if expected.ndim == 1 else expected
    diff = np.abs(a - e)
    diff[np.isnan(a) & np.isnan(e)] = 0.0
    scale = np.nanmax(np.abs(e), axis=0, initial=0.0)
    scale = np.where(scale > 0.0, scale, 1.0)
    return float(np.max(diff / scale, initial=0.0))


def assert_matches(name: str, got: dict[str, np.ndarray], rtol: float = golden.RTOL) -> None:
    """Hold ``got`` to the golden ``name``: floats within ``rtol`` of scale, the rest equal."""
    want = golden.load(name)
    assert sorted(got) == sorted(want)
    for key, expected in want.items():
        actual = got[key]
        assert actual.shape == expected.shape, (name, key, actual.shape, expected.shape)
        if expected.dtype.kind == 'f':
            assert np.array_equal(np.isnan(actual), np.isnan(expected)), (
                f'{name}/{key}: NaN where the golden output has none, or none where it has')
            dev = worst_deviation(actual, expected)
            assert dev <= rtol, (f'{name}/{key}: differs from the golden output by '
                                 f"{dev:.3g} of a column's scale (allowed {rtol:g})")
        else:
            assert (actual == expected).all(), (name, key, actual, expected)


def test_simulate_matches_the_golden_table(tmp_path) -> None:
    got = fresh('simulate_outputs', tmp_path)
    assert_matches('simulate', got)
    for car in ('default', 'realistic'):     # one machine: both kernels, the same bits
        assert np.array_equal(got[f'{car}_aot'], got[f'{car}_jit'])


def test_the_offline_closed_loop_matches_the_golden_run(tmp_path) -> None:
    assert_matches('closed_loop', fresh('closed_loop_outputs', tmp_path))


def test_limits_match_the_golden_columns(tmp_path) -> None:
    assert_matches('limits', fresh('limits_outputs', tmp_path))


def test_a_change_beyond_the_tolerance_fails_the_comparison() -> None:
    want = golden.load('simulate')
    got = {k: v.copy() for k, v in want.items()}
    column = got['realistic_jit'][:, 1]
    got['realistic_jit'][-1, 1] += 3 * golden.RTOL * np.max(np.abs(column))
    with pytest.raises(AssertionError, match='realistic_jit: differs'):
        assert_matches('simulate', got)
    got['realistic_jit'] = want['realistic_jit'].copy()
    got['realistic_jit'][-1, 1] = np.nextafter(got['realistic_jit'][-1, 1], np.inf)
    assert_matches('simulate', got)         # a last bit is another machine's libm
    got['realistic_jit'][-1, 1] = np.nan
    with pytest.raises(AssertionError, match='realistic_jit: NaN'):
        assert_matches('simulate', got)


def _cpu_has_fma() -> bool:
    with open('/proc/cpuinfo', encoding='utf-8', errors='replace') as fh:
        return any(line.startswith('flags') and ' fma ' in f'{line} ' for line in fh)


def test_the_goldens_hold_with_the_libm_of_a_cpu_without_fma(tmp_path) -> None:
    # glibc picks its FMA or plain exp, sin, atan2 ... when it loads: hiding FMA from it
    # gives the numbers of a processor without FMA, which the tolerance has to cover
    no_fma = fresh('closed_loop_outputs', tmp_path,
                   env={'GLIBC_TUNABLES': 'glibc.cpu.hwcaps=-FMA,-AVX2'})
    assert_matches('closed_loop', no_fma)
    if _cpu_has_fma():      # else there is nothing to hide, and nothing to show
        here = golden.load('closed_loop')
        assert any(not np.array_equal(no_fma[k], here[k]) for k in here), (
            'GLIBC_TUNABLES did not change libm: this test would hold nothing')


def _odometry_columns(x: np.ndarray) -> np.ndarray:
    import math

    from fourwd_sim.core.model.vehicle import VX, VY, X, Y, YAW, YAW_RATE

    return np.column_stack([np.arange(len(x)) * 0.01, x[:, X], x[:, Y],
                            [math.sin(0.5 * y) for y in x[:, YAW]],
                            [math.cos(0.5 * y) for y in x[:, YAW]], x[:, VX], x[:, VY],
                            x[:, YAW_RATE]])


def one_process_odometry(car: str) -> np.ndarray:
    """Return ``core.loop.figure1``'s odometry columns on the golden driver script."""
    from fourwd_sim.core import load_params
    from fourwd_sim.core.loop.driver_script import parse_driver_script
    from fourwd_sim.core.loop.figure1 import run_script
    from fourwd_sim.params.files import load_sensors
    import yaml

    path = golden.CONFIG / car
    x = run_script(load_params(path), parse_driver_script(yaml.safe_load(golden.DRIVER_SCRIPT)),
                   golden.DRIVER_END_S, sensors=load_sensors(path))
    return _odometry_columns(x)


_RUNS = [('model_car.yaml', 'lockstep'), ('model_car_realistic.yaml', 'lockstep_sensors')]


@pytest.mark.ros
def test_closed_loop_node_and_lockstep_odometry_match_the_golden_runs(tmp_path) -> None:
    got = golden.ros_outputs(tmp_path)
    assert_matches('nodes', got)
    # one machine: the one-process node, the three nodes and the offline loop, bit for bit
    assert np.array_equal(got['lockstep'], got['closed_loop_node'])
    # the realistic car, its controller on the IMU and encoders (feedback: sensors)
    assert np.array_equal(got['lockstep_sensors'], got['closed_loop_node_sensors'])
    for car, run in _RUNS:
        offline = one_process_odometry(car)
        np.testing.assert_allclose(offline[:, 0], got[run][:, 0], atol=1e-9)
        np.testing.assert_array_equal(offline[:, 1:], got[run][:, 1:])


@pytest.mark.parametrize('car, run', _RUNS)
def test_the_one_process_loop_matches_the_nodes_golden_run(car, run) -> None:
    # the driver script of the golden node runs: closed_loop and the three nodes in
    # lockstep gave these states; core.loop.figure1 in this process gives them too, with
    # the realistic car's controller on its IMU and encoders as well (bit for bit against
    # the nodes on this machine: the DDS test above)
    want = golden.load('nodes')
    assert np.array_equal(want['closed_loop_node'], want['lockstep'])
    got = one_process_odometry(car)
    assert got.shape == want[run].shape
    np.testing.assert_allclose(got[:, 0], want[run][:, 0], atol=1e-9)
    assert worst_deviation(got[:, 1:], want[run][:, 1:]) <= golden.RTOL
