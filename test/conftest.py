"""Shared fixtures: the default car, seeded RNG, per-test ROS_DOMAIN_ID."""
from __future__ import annotations

import os
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "test"))

from fourwd_sim.core.params import ModelParams, default_params  # noqa: E402


@pytest.fixture(scope="session")
def car() -> ModelParams:
    """The default car of config/model_car.yaml."""
    return default_params()


@pytest.fixture(scope="session")
def chapter2_car(car: ModelParams) -> ModelParams:
    """The default car with the optional extras off: the chapter 2 model exactly."""
    from dataclasses import replace

    return replace(car, vehicle=replace(car.vehicle, rolling_resistance=0.0))


@pytest.fixture
def rng() -> np.random.Generator:
    """Seeded generator: tests are reproducible."""
    return np.random.default_rng(20261213)


@pytest.fixture(scope="session")
def config_dir() -> Path:
    """The source tree's config/."""
    return ROOT / "config"
