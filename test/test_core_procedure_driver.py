"""The standard procedures' driver (offline and ``path_driver``): its plan and its view."""
from __future__ import annotations

import json
import math

from fourwd_sim.core.loop.procedure_driver import (DriverSpec, DriverSpecError,
                                                   load_maneuver_file,
                                                   MAX_MANEUVER_FILE_BYTES, odom_view,
                                                   ProcedureDriver)
from fourwd_sim.core.model.vehicle import NX, VX, X, Y, YAW
import numpy as np
import pytest


def _lane_change(**kw) -> DriverSpec:
    return DriverSpec('double-lane-change', 2.0, 0.5, width_m=0.28, scale_length=0.122,
                      run_in_m=1.22, max_steering_rad=0.4, wheelbase_m=0.33, **kw)


def test_a_plan_goes_through_json_unchanged() -> None:
    spec = DriverSpec('slowly-increasing-steer', 7.5, math.inf, rate_rad_s=0.042,
                      max_steering_rad=0.4)
    again = DriverSpec.from_dict(json.loads(json.dumps(spec.to_dict())))
    assert again == spec and again.hold_until_s == math.inf


@pytest.mark.parametrize('doc, needle', [
    ({'maneuver': 'j-turn', 'speed_m_s': 1.0, 'hold_until_s': 0.0}, "'j-turn' is none of"),
    ({'maneuver': 'step-steer', 'speed_m_s': 'fast', 'hold_until_s': 0.0},
     "speed_m_s: expected a number, got 'fast'"),
    ({'maneuver': 'step-steer', 'speed_m_s': 1.0, 'hold_until_s': 0.0, 'gain': 2},
     "unknown field 'gain'"),
    ({'maneuver': 'step-steer', 'speed_m_s': 1.0}, 'hold_until_s'),
    ({'maneuver': 'double-lane-change', 'speed_m_s': 1.0, 'hold_until_s': 0.0},
     'width_m and wheelbase_m must be > 0'),
    ([1, 2], 'expected a mapping'),
])
def test_a_bad_plan_is_refused_naming_the_field(doc, needle) -> None:
    with pytest.raises(DriverSpecError, match=needle.replace('(', r'\(')):
        DriverSpec.from_dict(doc)


@pytest.mark.parametrize('text, needle', [
    ('{"plan": ', 'not valid JSON'),
    ('{"maneuver": "step-steer"}', 'no "plan" mapping'),
    ('{"plan": {"duration_s": -1, "driver": {}}}', 'plan.duration_s must be a time > 0'),
    ('[' * 100000 + ']' * 100000, 'not valid JSON'),
])
def test_a_hostile_maneuver_file_is_one_line(tmp_path, text, needle) -> None:
    path = tmp_path / 'm.json'
    path.write_text(text)
    with pytest.raises(DriverSpecError, match=needle) as err:
        load_maneuver_file(str(path))
    assert '\n' not in str(err.value)


def test_a_huge_maneuver_file_is_refused_unread(tmp_path) -> None:
    path = tmp_path / 'm.json'
    path.write_bytes(b' ' * (MAX_MANEUVER_FILE_BYTES + 1))
    with pytest.raises(DriverSpecError, match='larger than'):
        load_maneuver_file(str(path))


def test_the_driver_reads_the_yaw_as_the_quaternion_carries_it(rng) -> None:
    from geometry_msgs.msg import Quaternion

    from fourwd_sim.messages import set_yaw, yaw_of

    for yaw in rng.uniform(-7.0, 7.0, 200):
        x = np.zeros(NX)
        x[YAW] = yaw
        q = Quaternion()
        set_yaw(q, yaw)
        assert odom_view(0.0, x).yaw_rad == yaw_of(q)          # bit for bit
        assert math.isclose(math.remainder(odom_view(0.0, x).yaw_rad - yaw, math.tau), 0.0,
                            abs_tol=1e-12)


def test_the_speed_controller_holds_until_the_steer_then_lets_go() -> None:
    spec = DriverSpec('step-steer', 5.0, 1.0, start_s=1.0, amplitude_rad=0.02, rise_s=0.05)
    drv = ProcedureDriver(spec)
    x = np.zeros(NX)
    x[VX] = 4.5
    assert drv.at(odom_view(0.5, x)) == (0.0, pytest.approx(2.0 * 0.5))
    steering, accel = drv.at(odom_view(1.025, x))
    assert accel == 0.0 and steering == pytest.approx(0.01)
    assert drv.at(odom_view(3.0, x))[0] == 0.02


def test_the_lane_change_steers_toward_the_next_lane_and_ends_past_the_course() -> None:
    drv = ProcedureDriver(_lane_change())
    assert drv.course is not None
    end = drv.course.starts[-1]
    x = np.zeros(NX)
    x[VX] = 2.0
    x[X] = 1.22 + drv.course.starts[1]          # the start of the first transition
    steering, _ = drv.at(odom_view(1.0, x))
    assert steering > 0.0                       # lane 3 is to the left
    x[Y] = drv.course.centre(x[X] - 1.22 + 0.3)
    assert not drv.done(odom_view(2.0, x))
    x[X] = 1.22 + end
    assert drv.done(odom_view(9.0, x))
