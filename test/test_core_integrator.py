"""Integrator: agreement with Radau, order of convergence, determinism, batch, pure path."""
from __future__ import annotations

import json
import os
import subprocess
import sys

from fourwd_sim.core.loop.scenario import parse_scenario, simulate
from fourwd_sim.core.model.vehicle import free_rolling_state, NX, OMEGA_FL, VX, VY, X, Y, YAW_RATE
from fourwd_sim.core.solver.integrator import BatchIntegrator, Integrator, S_SPIN_STEPS, S_SUBSTEPS
from fourwd_sim.errors import InputError
import golden
import numpy as np
from numpy.testing import assert_allclose, assert_array_equal
import pytest

SCENARIO = golden.RADAU_SCENARIOS['in_range']


@pytest.fixture(scope='module')
def reference():
    """Return the in-range manoeuvre and its Radau solution (rtol 1e-10; test/golden.py)."""
    sc = parse_scenario(SCENARIO)
    t_out = np.arange(0, 501) * 0.01
    return sc, t_out, golden.load('radau')['in_range']


def test_agrees_with_radau(chapter2_car, reference) -> None:
    sc, t_out, ref = reference
    tr = simulate(chapter2_car, sc, dt_s=1e-3)
    assert_allclose(tr.t, t_out, atol=1e-12)
    v = np.hypot(tr.x[:, VX], tr.x[:, VY])
    v_ref = np.hypot(ref[:, VX], ref[:, VY])
    assert np.max(np.abs(v - v_ref) / v_ref) < 1e-3
    r_scale = np.max(np.abs(ref[:, YAW_RATE]))
    assert np.max(np.abs(tr.x[:, YAW_RATE] - ref[:, YAW_RATE])) < 1e-3 * r_scale
    pos_err = np.hypot(tr.x[:, X] - ref[:, X], tr.x[:, Y] - ref[:, Y])
    assert pos_err.max() < 0.01
    # the manoeuvre is in range: slip stays on the rising part of mu(s)
    assert tr.diag[:, :, 0].max() < chapter2_car.tyre.peak_slip


def test_second_order_convergence(chapter2_car, reference) -> None:
    _, _, ref = reference
    sc = parse_scenario(SCENARIO | {'output_rate': 50})
    errs = []
    for h in (4e-3, 2e-3, 1e-3):
        tr = simulate(chapter2_car, sc, dt_s=h)
        errs.append(np.max(np.abs(tr.x[:, YAW_RATE] - ref[::2, YAW_RATE])))
    orders = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all((orders > 1.6) & (orders < 2.5)), (errs, orders)


def test_deterministic_bitwise(car) -> None:
    sc = parse_scenario(SCENARIO)
    a = simulate(car, sc)
    b = simulate(car, sc)
    assert_array_equal(a.x, b.x)


def test_batch_equals_single(car, rng) -> None:
    surfaces = ('dry_asphalt', 'wet_asphalt', 'snow', 'ice', 'dry_concrete', 'wet_cobblestones')
    n = len(surfaces)
    x0 = np.stack([free_rolling_state(car, v) for v in rng.uniform(0.0, 5.0, n)])
    u = np.column_stack([rng.uniform(-0.2, 0.2, n), rng.uniform(-0.1, 0.2, (n, 4))])
    batch = BatchIntegrator([car.with_surface(s) for s in surfaces], x0)
    batch.u[:] = u
    batch.advance(500)
    for k in range(n):
        single = Integrator(car.with_surface(surfaces[k]), x0[k])
        single.set_input(u[k])
        single.advance(500)
        assert_array_equal(batch.x[k], single.x)


def test_bad_step_and_state_are_rejected(car) -> None:
    with pytest.raises(InputError, match='dt_s'):
        Integrator(car, np.zeros(NX), dt_s=0.0)
    with pytest.raises(InputError, match='x0'):
        Integrator(car, np.full(NX, np.nan))
    with pytest.raises(InputError, match='input'):
        Integrator(car, np.zeros(NX)).set_input(np.zeros(3))


def test_pure_python_path_matches_compiled(car) -> None:
    """NUMBA_DISABLE_JIT=1 runs the same source uncompiled: results agree."""
    code = (
        'import json, numpy as np\n'
        'from fourwd_sim.params.files import default_params\n'
        'from fourwd_sim.core.solver.integrator import Integrator\n'
        'from fourwd_sim.core.model.vehicle import free_rolling_state\n'
        'from fourwd_sim.core.model import jit\n'
        'p = default_params(); i = Integrator(p, free_rolling_state(p, 2.0))\n'
        'i.set_input([0.1, 0.05, 0.1, 0.05, 0.1]); i.advance(200)\n'
        "print(json.dumps({'jit': jit.JIT_ENABLED, 'x': i.x.tolist()}))\n")
    env = dict(os.environ, NUMBA_DISABLE_JIT='1')
    res = subprocess.run([sys.executable, '-c', code], env=env, capture_output=True,
                         text=True, check=True)
    pure = json.loads(res.stdout)
    assert pure['jit'] is False
    integ = Integrator(car, free_rolling_state(car, 2.0))
    integ.set_input(np.array([0.1, 0.05, 0.1, 0.05, 0.1]))
    integ.advance(200)
    assert_allclose(pure['x'], integ.x, rtol=1e-10, atol=1e-12)
    assert integ.x[OMEGA_FL] > 0         # the wheels were driven: a state worth comparing


def test_hot_path_allocates_nothing_per_step() -> None:
    """Count allocations with numba's runtime: stepping must add none."""
    code = (
        'import json\n'
        'from numba.core.runtime import rtsys\n'
        'from fourwd_sim.params.files import default_params\n'
        'from fourwd_sim.core.solver.integrator import Integrator\n'
        'from fourwd_sim.core.model.vehicle import free_rolling_state\n'
        'p = default_params(); i = Integrator(p, free_rolling_state(p, 2.0))\n'
        'i.set_input([0.1, 0.05, 0.1, 0.05, 0.1]); i.advance(10)\n'
        'counts = []\n'
        'for n in (10, 10000):\n'
        '    a = rtsys.get_allocation_stats().alloc\n'
        '    i.advance(n)\n'
        '    counts.append(rtsys.get_allocation_stats().alloc - a)\n'
        'print(json.dumps(counts))\n')
    env = dict(os.environ, NUMBA_NRT_STATS='1')
    res = subprocess.run([sys.executable, '-c', code], env=env, capture_output=True, text=True,
                         check=True)
    few, many = json.loads(res.stdout)
    # the call itself boxes its arguments (a constant); 10,000 steps add nothing
    assert many == few, (few, many)


def test_state_set_from_outside_restarts_the_multistep_history(car) -> None:
    """BDF2 keeps past states: overwriting x must not mix two trajectories."""
    u = np.array([0.1, 0.05, 0.08, 0.05, 0.08])
    moved = Integrator(car, free_rolling_state(car, 3.0))
    moved.set_input(u)
    moved.advance(300)
    new_state = free_rolling_state(car, 1.5)
    new_state[YAW_RATE] = 0.4
    moved.x[:] = new_state
    moved.advance(200)
    fresh = Integrator(car, new_state)
    fresh.set_input(u)
    fresh.advance(200)
    # same solution up to the Newton tolerance (the reused Jacobian differs)
    assert_allclose(moved.x, fresh.x, rtol=1e-7, atol=1e-9)


def test_parameter_switch_restarts_like_a_fresh_integrator(car) -> None:
    u = np.array([0.08, 0.05, 0.05, 0.05, 0.05])
    switched = Integrator(car, free_rolling_state(car, 3.0))
    switched.set_input(u)
    switched.advance(400)
    x_mid = switched.x.copy()
    wet = car.with_surface('wet_asphalt')
    switched.set_params(wet)
    switched.advance(400)
    fresh = Integrator(wet, x_mid)
    fresh.set_input(u)
    fresh.advance(400)
    assert_array_equal(switched.x, fresh.x)


def test_converges_beyond_the_friction_limit_at_tiny_wheel_inertia(car, rng) -> None:
    """Full drive/brake torque above mu Fz r, J_w = 1e-5, from creeping speeds: no failed step."""
    from dataclasses import replace

    from fourwd_sim.core.solver.integrator import S_FAILURES

    stiff = replace(car, vehicle=replace(car.vehicle, wheel_inertia=1e-5))
    limit = stiff.tyre.peak_mu * stiff.front_wheel_load * stiff.front_static_radius
    n = 150
    x0 = np.stack([free_rolling_state(stiff, v) for v in rng.uniform(-0.3, 0.3, n)])
    x0[:, OMEGA_FL:OMEGA_FL + 4] += rng.uniform(-5.0, 5.0, (n, 4))
    batch = BatchIntegrator(stiff, x0)
    for _ in range(10):
        batch.u[:, 0] = rng.uniform(-0.5, 0.5, n)
        batch.u[:, 1:] = rng.uniform(-1.2 * limit, 1.2 * limit, (n, 4))
        batch.advance(100)
    assert np.all(np.isfinite(batch.x))
    assert int(batch.stats[:, S_FAILURES].sum()) == 0


def test_a_spinning_car_is_as_accurate_as_a_driven_one(chapter2_car) -> None:
    # Torque vectoring +-0.5 N m spins the car up to 110 rad/s (0.11 rad per 1 ms step):
    # before the spin sub-steps its speed was 1.9 % off and its position 0.16 m after 2 s.
    sc = parse_scenario(golden.RADAU_SCENARIOS['spinning'])
    ref = golden.load('radau')['spinning']
    tr = simulate(chapter2_car, sc)
    assert abs(ref[-1, YAW_RATE]) > 100.0                        # it does spin
    v, v_ref = np.hypot(tr.x[:, VX], tr.x[:, VY]), np.hypot(ref[:, VX], ref[:, VY])
    assert np.max(np.abs(v - v_ref)) < 2e-4 * np.max(v_ref)
    assert np.max(np.hypot(tr.x[:, X] - ref[:, X], tr.x[:, Y] - ref[:, Y])) < 1e-3
    assert tr.stats[S_SPIN_STEPS] > 1500


def test_driving_within_the_friction_peak_never_sub_steps_for_spin(chapter2_car) -> None:
    tr = simulate(chapter2_car, parse_scenario(SCENARIO))
    assert tr.stats[S_SPIN_STEPS] == 0 and tr.stats[S_SUBSTEPS] == 0
