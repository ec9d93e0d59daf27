"""Shared fixtures: the default car, a seeded RNG, the config directory, a DDS harness."""
from __future__ import annotations

import os
from pathlib import Path
import sys

from fourwd_sim.params.files import default_params
from fourwd_sim.params.model_params import ModelParams
import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
# the DDS test harness (test/ros_harness.py) is imported by the node tests
sys.path.insert(0, str(ROOT / 'test'))
# Every participant of the run (this process, the node processes it starts) announces
# itself more often, so that two processes started together meet within about 1 s rather
# than a 3 s announcement period (benchmarks/discovery.py, docs/benchmarks.md). Only
# discovery's timing changes; a profile file the environment names wins.
os.environ.setdefault('FASTRTPS_DEFAULT_PROFILES_FILE',
                      str(ROOT / 'test' / 'fastdds_test_profile.xml'))


def pytest_collection_modifyitems(config, items) -> None:
    """
    Run the long tests first: slow ones, then node tests, then the rest (stable within).

    With two workers (``--dist worksteal``: an idle worker takes half of the other's
    queue from its end), a long test started last is the run's tail; started first, the
    short ones fill in around it.
    """
    def rank(item) -> int:
        return (0 if item.get_closest_marker('slow') else
                1 if item.get_closest_marker('ros') else 2)
    items.sort(key=rank)


@pytest.fixture(scope='session')
def car() -> ModelParams:
    """Load the default car of config/model_car.yaml."""
    return default_params()


@pytest.fixture(scope='session')
def chapter2_car(car: ModelParams) -> ModelParams:
    """Return the default car with the extras off: the chapter 2 model exactly."""
    from dataclasses import replace

    return replace(car, vehicle=replace(car.vehicle, rolling_resistance=0.0))


@pytest.fixture
def rng() -> np.random.Generator:
    """Seeded generator: tests are reproducible."""
    return np.random.default_rng(20261213)


@pytest.fixture(scope='session')
def config_dir() -> Path:
    """Return the source tree's config/."""
    return ROOT / 'config'


@pytest.fixture
def ros():
    """Return a DDS test harness on its own ROS domain; its processes stop afterwards."""
    from ros_harness import Harness

    h = Harness()
    yield h
    h.close()


@pytest.fixture
def probe():
    """Return an rclpy node in this process on its own ROS domain (no node processes)."""
    from fourwd_sim.processes import Probe
    from ros_harness import next_domain, require_loopback_namespace

    require_loopback_namespace()
    p = Probe(next_domain())
    yield p
    p.close()


@pytest.fixture(autouse=True)
def _node_processes_only_in_ros_tests(request, monkeypatch):
    """Forbid node processes to tests not marked ``ros``: ``-m "not ros"`` starts none."""
    if request.node.get_closest_marker('ros') is None:
        monkeypatch.setenv('FOURWD_NODES_FORBIDDEN', '1')
    else:
        monkeypatch.delenv('FOURWD_NODES_FORBIDDEN', raising=False)
    yield
