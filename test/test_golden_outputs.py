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
