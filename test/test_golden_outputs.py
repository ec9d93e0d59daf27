"""
Today's code against the golden outputs of ``test/golden.py``, bit for bit.

Offline: ``fourwd-sim simulate``'s table (ahead of time and JIT), the acceptance loop, the
limits. Over DDS: the ``closed_loop`` node and the three nodes in lockstep, every odometry
message. A change of any last bit fails here: a move of code must not change the physics.
"""
from __future__ import annotations

import golden
import numpy as np
import pytest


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


def test_simulate_is_bit_identical_to_the_golden_table() -> None:
    assert_bitwise('simulate', golden.simulate_outputs())


def test_the_offline_closed_loop_is_bit_identical_to_the_golden_run() -> None:
    assert_bitwise('closed_loop', golden.closed_loop_outputs())


def test_limits_are_bit_identical_to_the_golden_columns() -> None:
    assert_bitwise('limits', golden.limits_outputs())


@pytest.mark.ros
def test_closed_loop_node_and_lockstep_odometry_are_bit_identical_to_the_golden_runs(
        tmp_path) -> None:
    got = golden.ros_outputs(tmp_path)
    assert_bitwise('nodes', got)
    assert np.array_equal(got['lockstep'], got['closed_loop_node'])
