"""The torque-only limit map's disk store: read back exactly, recomputed when unreadable."""
from __future__ import annotations

import json

from fourwd_sim.core.control import torque_only
from fourwd_sim.core.model import jit
from fourwd_sim.params.files import default_params
import pytest


@pytest.fixture
def store(tmp_path, monkeypatch):
    monkeypatch.setattr(jit, 'CACHE_ROOT', tmp_path)
    return tmp_path / 'torque_only'


def test_a_stored_map_reads_back_equal_and_says_where_from(store) -> None:
    load = torque_only.torque_only_map.__wrapped__      # past the in-process cache
    p = default_params()
    first = load(p)
    assert first.origin.startswith('computed in ') and f'stored in {store}' in first.origin
    (path,) = store.glob('*.json')
    assert 'origin' not in json.loads(path.read_text())
    again = load(p)
    assert again.origin == f'read from {path}'
    assert again == first                               # every float exactly
    assert again.limits == first.limits and again.moments == first.moments
    assert max(first.limits) > 0.0


def test_an_unreadable_store_is_recomputed_and_replaced(store) -> None:
    load = torque_only.torque_only_map.__wrapped__
    p = default_params()
    good = load(p)
    (path,) = store.glob('*.json')
    path.write_text('{"speeds": [1.0')                  # cut off mid-write by a crash
    redone = load(p)
    assert redone.origin.startswith('computed in ')
    assert redone == good
    assert load(p).origin == f'read from {path}'


def test_the_store_is_keyed_by_the_car(store) -> None:
    from dataclasses import replace

    load = torque_only.torque_only_map.__wrapped__
    p = default_params()
    heavy = replace(p, vehicle=replace(p.vehicle, mass=p.vehicle.mass * 1.5))
    assert load(p) != load(heavy)
    assert len(list(store.glob('*.json'))) == 2
