"""
Today's code against the golden outputs of ``test/golden.py``, bit for bit.

Offline: ``fourwd-sim simulate``'s table (ahead of time and JIT), the acceptance loop, the
limits. Over DDS: the ``closed_loop`` node and the three nodes in lockstep, every odometry
message. A change of any last bit fails here: a move of code must not change the physics.

The offline outputs are computed in a fresh process, which loads the kernels from the cache
as every node and command does: a kernel compiled in the process that calls it (here, after
another test compiled a signature the set-up does not warm) can differ in the last bits,
since fast-math reassociation depends on what LLVM inlines (measured: up to 4e-13 on the
realistic car's actuated path, on the commit before the split too).
"""
from __future__ import annotations

from pathlib import Path
import subprocess
import sys

import golden
import numpy as np
import pytest

_RUN = ('import sys; sys.path.insert(0, sys.argv[1]); import golden, numpy as np; '
        'np.savez(sys.argv[3], **getattr(golden, sys.argv[2])())')


def fresh(what: str, tmp_path: Path) -> dict[str, np.ndarray]:
    """Run ``golden.<what>`` in a new process; return its arrays."""
    out = tmp_path / f'{what}.npz'
    res = subprocess.run([sys.executable, '-c', _RUN, str(Path(__file__).parent), what,
                          str(out)], capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stdout + res.stderr
    with np.load(out) as z:
        return {k: z[k] for k in z.files}


def assert_bitwise(name: str, got: dict[str, np.ndarray]) -> None:
    want = golden.load(name)
    assert sorted(got) == sorted(want)
    for key, expected in want.items():
        actual = got[key]
        assert actual.shape == expected.shape, (name, key, actual.shape, expected.shape)
        if expected.dtype.kind == 'f':
            same = np.array_equal(actual, expected, equal_nan=True)
            diff = np.nanmax(np.abs(actual - expected)) if not same else 0.0
            assert same, f'{name}/{key}: differs from the golden output by up to {diff:.3g}'
        else:
            assert (actual == expected).all(), (name, key, actual, expected)


def test_simulate_is_bit_identical_to_the_golden_table(tmp_path) -> None:
    assert_bitwise('simulate', fresh('simulate_outputs', tmp_path))


def test_the_offline_closed_loop_is_bit_identical_to_the_golden_run(tmp_path) -> None:
    assert_bitwise('closed_loop', fresh('closed_loop_outputs', tmp_path))


def test_limits_are_bit_identical_to_the_golden_columns(tmp_path) -> None:
    assert_bitwise('limits', fresh('limits_outputs', tmp_path))


def test_a_changed_last_bit_fails_the_comparison() -> None:
    want = golden.load('simulate')
    got = {k: v.copy() for k, v in want.items()}
    got['realistic_jit'][-1, 1] = np.nextafter(got['realistic_jit'][-1, 1], np.inf)
    with pytest.raises(AssertionError, match='realistic_jit: differs'):
        assert_bitwise('simulate', got)


@pytest.mark.ros
def test_closed_loop_node_and_lockstep_odometry_are_bit_identical_to_the_golden_runs(
        tmp_path) -> None:
    got = golden.ros_outputs(tmp_path)
    assert_bitwise('nodes', got)
    assert np.array_equal(got['lockstep'], got['closed_loop_node'])
    # the realistic car, its controller on the IMU and encoders (feedback: sensors)
    assert np.array_equal(got['lockstep_sensors'], got['closed_loop_node_sensors'])


def _odometry_columns(x: np.ndarray) -> np.ndarray:
    import math

    from fourwd_sim.core.model.vehicle import VX, VY, X, Y, YAW, YAW_RATE

    return np.column_stack([np.arange(len(x)) * 0.01, x[:, X], x[:, Y],
                            [math.sin(0.5 * y) for y in x[:, YAW]],
                            [math.cos(0.5 * y) for y in x[:, YAW]], x[:, VX], x[:, VY],
                            x[:, YAW_RATE]])


@pytest.mark.parametrize('car, run', [('model_car.yaml', 'lockstep'),
                                      ('model_car_realistic.yaml', 'lockstep_sensors')])
def test_the_one_process_loop_is_the_nodes_loop_bit_for_bit(car, run) -> None:
    # the driver script of the golden node runs: closed_loop and the three nodes in
    # lockstep gave these states; core.loop.figure1 in this process gives them too, with
    # the realistic car's controller on its IMU and encoders as well
    from fourwd_sim.core import load_params
    from fourwd_sim.core.loop.driver_script import parse_driver_script
    from fourwd_sim.core.loop.figure1 import run_script
    from fourwd_sim.params.files import load_sensors
    import yaml

    want = golden.load('nodes')
    assert np.array_equal(want['closed_loop_node'], want['lockstep'])
    path = golden.CONFIG / car
    x = run_script(load_params(path), parse_driver_script(yaml.safe_load(golden.DRIVER_SCRIPT)),
                   golden.DRIVER_END_S, sensors=load_sensors(path))
    got = _odometry_columns(x)
    assert got.shape == want[run].shape
    np.testing.assert_allclose(got[:, 0], want[run][:, 0], atol=1e-9)
    np.testing.assert_array_equal(got[:, 1:], want[run][:, 1:])
