"""Standard command inputs, free of ROS: speed, yaw-rate and steering targets and their timeout."""
from __future__ import annotations

import math

from fourwd_sim.core.control.reference import ReferenceGenerator
from fourwd_sim.core.loop.reference_loop import ReferenceRunner, Target
from fourwd_sim.errors import InputError
from fourwd_sim.params.files import default_params
import numpy as np
import pytest

CAR = default_params()


def runner(**kw) -> ReferenceRunner:
    r = ReferenceRunner(ReferenceGenerator(CAR, 0.0), 0.01, timeout_s=0.5, **kw)
    r.advance(0.0)
    return r


def drive(r: ReferenceRunner, target: Target, seconds: float) -> list:
    """Send the target every period (a live driver); return the samples."""
    out = []
    t0 = r.t
    for k in range(int(round(seconds / 0.01))):
        r.demand_target(t0 + k * 0.01, target)
        out.append(r.advance(t0 + (k + 1) * 0.01))
    return out


def test_a_speed_target_is_reached_exactly_at_the_acceleration_limit() -> None:
    r = runner()
    s = drive(r, Target(2.0, accel_limit_m_s2=1.0), 3.0)
    v = np.array([x.v_r for x in s])
    np.testing.assert_allclose(np.diff(v[:150]) / 0.01, 1.0, rtol=1e-9)   # the limit
    assert v[-1] == 2.0                                # exactly: v_r integrates a_x
    # 0 = as fast as allowed: the road's bound (friction margin mu g), not 20 m/s^2
    r2 = runner()
    v2 = np.array([x.v_r for x in drive(r2, Target(3.0), 1.0)])
    a_road = CAR.reference.friction_margin * CAR.tyre.peak_mu * CAR.vehicle.gravity
    assert (v2[1] - v2[0]) / 0.01 == pytest.approx(a_road, rel=1e-9)


def test_a_negative_speed_brakes_to_standstill_and_holds() -> None:
    r = runner()
    drive(r, Target(1.0), 1.0)
    s = drive(r, Target(-1.0, yaw_rate_rad_s=0.5), 2.0)
    assert s[-1].v_r == 0.0 and s[-1].r_r == 0.0 and r.steering == 0.0


def test_a_yaw_rate_target_is_the_references_steady_yaw_rate() -> None:
    # (below 0.5 m/s the reference is kinematic; its side-slip bound caps |r| there)
    for v, yaw_rate in ((1.0, 0.4), (3.0, 0.8), (3.0, -0.5), (0.3, 0.1)):
        r = runner()
        s = drive(r, Target(v, yaw_rate_rad_s=yaw_rate), 6.0)
        assert s[-1].v_r == pytest.approx(v)
        assert s[-1].r_r == pytest.approx(yaw_rate, rel=1e-3)
    # beyond the friction bound: the bound (a_y = margin mu g), not the command
    r = runner()
    s = drive(r, Target(4.0, yaw_rate_rad_s=5.0), 6.0)
    a_max = CAR.reference.friction_margin * CAR.tyre.peak_mu * CAR.vehicle.gravity
    assert s[-1].v_r * s[-1].r_r == pytest.approx(a_max, rel=1e-3)
    # at (nearly) standstill a yaw-rate target does not steer: no division by zero
    r = runner()
    drive(r, Target(0.05, yaw_rate_rad_s=1.0), 0.5)
    assert r.steering == 0.0


def test_a_steering_target_moves_at_its_rate_and_is_clamped() -> None:
    r = runner()
    drive(r, Target(1.0, steering_rad=0.2, steering_rate_rad_s=0.5), 0.2)
    assert r.steering == pytest.approx(0.1)            # 0.5 rad/s for 0.2 s
    drive(r, Target(1.0, steering_rad=5.0), 0.01)      # at once, within the limit
    assert r.steering == CAR.vehicle.max_steering_angle


def test_a_target_times_out_like_every_driver_source() -> None:
    r = runner()
    drive(r, Target(2.0), 2.0)
    t_last = r.t
    samples = [r.advance(t_last + k * 0.01) for k in range(1, 150)]
    v = np.array([x.v_r for x in samples])
    assert v[40] == pytest.approx(2.0)                  # held for driver_timeout_s
    assert v[-1] < 2.0 - 0.5 * 2.0 * 0.8                # then braking at 2 m/s^2
    with pytest.raises(InputError, match='speed_m_s: must be finite'):
        r.demand_target(r.t, Target(math.nan))
    r.demand(r.t, accel=0.5)
    assert r.target is None                             # the newest source is in charge


def test_a_speed_target_beyond_reference_max_speed_is_clamped_to_it() -> None:
    from dataclasses import replace

    from fourwd_sim.core.loop.driver_inputs import target_clamp_note

    car = replace(CAR, reference=replace(CAR.reference, max_speed=2.5))
    r = ReferenceRunner(ReferenceGenerator(car, 0.0), 0.01, timeout_s=0.5)
    r.advance(0.0)
    s = drive(r, Target(8.0, accel_limit_m_s2=2.0), 3.0)
    assert s[-1].v_r == 2.5 and max(x.v_r for x in s) == 2.5
    assert target_clamp_note(Target(8.0), 2.5) == ('speed target 8.0 m/s clamped to '
                                                   'reference.max_speed 2.5 m/s')
    assert target_clamp_note(Target(2.0), 2.5) is None
