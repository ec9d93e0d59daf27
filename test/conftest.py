"""Shared fixtures: the default car, a seeded RNG, the config directory, a DDS harness."""
from __future__ import annotations

from pathlib import Path
import sys

from fourwd_sim.params.files import default_params
from fourwd_sim.params.model_params import ModelParams
import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
# the DDS test harness (test/ros_harness.py) is imported by the node tests
sys.path.insert(0, str(ROOT / 'test'))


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


@pytest.fixture(autouse=True)
def _node_processes_only_in_ros_tests(request, monkeypatch):
    """Forbid node processes to tests not marked ``ros``: ``-m "not ros"`` starts none."""
    if request.node.get_closest_marker('ros') is None:
        monkeypatch.setenv('FOURWD_NODES_FORBIDDEN', '1')
    else:
        monkeypatch.delenv('FOURWD_NODES_FORBIDDEN', raising=False)
    yield
