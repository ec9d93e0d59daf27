"""The side-slip observer and the controller on sensors: the realistic car still tracks."""
from __future__ import annotations

import math

from fourwd_sim.analysis.acceptance import metric_step_steer, metric_surface_jump
from fourwd_sim.core.control.observer import ObserverConfig, SideSlipObserver
from fourwd_sim.core.loop.manoeuvres import constant_input, Manoeuvre, run, step_input
from fourwd_sim.core.model.vehicle import f, free_rolling_state, OMEGA_FL, VX, VY, YAW_RATE
from fourwd_sim.core.solver.integrator import Integrator
from fourwd_sim.errors import InputError
from fourwd_sim.params.files import load_params, load_sensors
import numpy as np
from numpy.testing import assert_allclose, assert_array_equal
import pytest


@pytest.fixture(scope='module')
def realistic(config_dir):
    path = config_dir / 'model_car_realistic.yaml'
    return load_params(path), load_sensors(path)


def test_the_observer_finds_the_side_slip_of_a_steady_circle_from_clean_sensors(car) -> None:
    integ = Integrator(car, free_rolling_state(car, 3.0))
    u = np.array([0.08, 0.01, 0.01, 0.01, 0.01])
    obs = SideSlipObserver(car, vx0_m_s=3.0)
    for _ in range(300):             # 3 s at 100 Hz, the observer told only what the car measures
        integ.set_input(u)
        integ.advance(10)
        x = integ.x
        xd = f(0.0, x, u, car)
        a_x, a_y = xd[VX] - x[YAW_RATE] * x[VY], xd[VY] + x[YAW_RATE] * x[VX]
        vx, vy = obs.update(0.01, x[YAW_RATE], a_x, a_y, x[OMEGA_FL:OMEGA_FL + 4], u[0],
                            u[1:])
    assert abs(x[VY]) > 0.005
    assert_allclose(vx, x[VX], rtol=2e-3)
    assert_allclose(vy, x[VY], rtol=5e-3)     # the model is the car's: exact when right
    assert obs.model_weight == pytest.approx(1.0)


def test_the_realistic_car_on_sensors_tracks_a_step_steer(realistic) -> None:
    params, sensors = realistic
    m = metric_step_steer(params, 'closed', sensors=sensors)
    res = m['result']
    late = res.t >= 1.0
    # what the controller believed: within a few tenths of a degree of the truth
    assert np.max(np.abs(res.seen[late, 1] - res.beta[late])) < math.radians(0.3)
    assert np.max(np.abs(res.seen[late, 0] - res.v[late])) < 0.05
    assert m['yaw_rms_pct'] < 5.0 and m['beta_err_max_deg'] < 0.5


def test_on_sensors_a_jump_to_ice_does_not_spin_the_car(realistic) -> None:
    params, sensors = realistic
    m = metric_surface_jump(params, 'closed', sensors=sensors)
    assert m['beta_max_deg'] < 10.0


def test_the_sensor_noise_is_seeded(realistic) -> None:
    from dataclasses import replace

    params, sensors = realistic
    man = Manoeuvre(1.0, 3.0, step_input(0.2, 0.1), constant_input(0.0))
    a = run(params, man, sensors=sensors)
    b = run(params, man, sensors=sensors)
    c = run(params, man, sensors=replace(sensors, seed=sensors.seed + 1))
    assert_array_equal(a.torques, b.torques)
    assert not np.array_equal(a.torques, c.torques)


def test_observer_settings_are_checked() -> None:
    with pytest.raises(InputError, match='speed_gain: must be > 0'):
        ObserverConfig(speed_gain=0.0)
    with pytest.raises(InputError, match='mismatch_start, mismatch_end'):
        ObserverConfig(mismatch_start=0.6, mismatch_end=0.5)


# -- the observer feed: IMU and encoder samples to the states the law answers ------------
def _feed_run(realistic, order: str, sim_time: bool = True) -> list:
    """Hand a fixed set of samples over in one of two orders per state; the estimates."""
    from fourwd_sim.core.control.observer import SideSlipObserver
    from fourwd_sim.core.loop.observer_feed import ObserverFeed

    feed = ObserverFeed(SideSlipObserver(realistic[0]), sim_time)
    rng = np.random.default_rng(7)
    out = []
    for k in range(40):
        t = k * 0.01
        enc = (lambda t=t, w=20.0 + 0.1 * k: feed.encoders(t, [w, w + 0.05, w, w + 0.05]))
        imu = (lambda t=t, r=rng.normal(0.2, 0.01), ay=rng.normal(0.8, 0.03):
               feed.imu(t, r, 0.1, ay, ident=t))
        got = enc() + imu() if order == 'encoders first' else imu() + enc()
        out += [(e.t, e.state, tuple(e.omega), e.ident) for e in got]
        feed.commanded(0.01, [0.1] * 4)
    return out


def test_the_feed_gives_the_same_estimates_in_either_order_of_the_topics(realistic) -> None:
    a = _feed_run(realistic, 'encoders first')
    b = _feed_run(realistic, 'imu first')
    assert len(a) == 40 and a == b                                # bit for bit
    assert [e[0] for e in a] == [k * 0.01 for k in range(40)]     # each IMU sample once
    assert a[3][2] == (20.3, 20.35, 20.3, 20.35)                  # the wheels of its own time


def test_the_feed_waits_for_the_wheels_of_an_imu_sample_on_sim_time_only(realistic) -> None:
    from fourwd_sim.core.control.observer import SideSlipObserver
    from fourwd_sim.core.loop.observer_feed import ObserverFeed

    for sim_time, due in ((True, 0), (False, 1)):
        feed = ObserverFeed(SideSlipObserver(realistic[0]), sim_time)
        assert feed.encoders(0.0, [20.0] * 4) == [] and not feed.started
        assert len(feed.imu(0.0, 0.0, 0.0, 0.0)) == 1 and feed.started
        assert len(feed.imu(0.01, 0.0, 0.0, 0.0)) == due       # wheels of 0.01 not in yet
        assert len(feed.imu(0.01, 0.0, 0.0, 0.0)) == 0         # a repeat is not taken again
        assert len(feed.encoders(0.01, [20.0] * 4)) == 1 - due
        assert feed.encoders(0.01, [20.0] * 4) == []           # a re-announced sample
