"""Standard command inputs and tools, free of ROS: speed targets, the URDF's kinematics, teleop."""
from __future__ import annotations

import math

from fourwd_sim.bringup import check_namespace, stack
from fourwd_sim.core.control.reference import ReferenceGenerator
from fourwd_sim.core.loop.reference_loop import ReferenceRunner, Target
from fourwd_sim.description import (DescriptionError, joint_positions, joint_transform,
                                    parse_joints, quaternion_from_rpy, tyre_force_geometry, urdf)
from fourwd_sim.errors import FourWDError, InputError
from fourwd_sim.nodes.teleop_keys import apply_key, split_keys, TeleopCommand, TeleopLimits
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


# -- robot description ---------------------------------------------------------------------
def test_joint_transforms_rotate_about_their_axes_and_mimic_their_leader() -> None:
    joints = {j.name: j for j in parse_joints(urdf(CAR.vehicle))}
    t, q = joint_transform(joints['steering_joint'], 0.3)
    np.testing.assert_allclose(t, [CAR.vehicle.cog_to_front_axle, CAR.vehicle.half_track,
                                   CAR.vehicle.wheel_radius])
    np.testing.assert_allclose(q, [0.0, 0.0, math.sin(0.15), math.cos(0.15)], atol=1e-15)
    _, q = joint_transform(joints['wheel_rr_joint'], 1.0)
    np.testing.assert_allclose(q, [0.0, math.sin(0.5), 0.0, math.cos(0.5)], atol=1e-15)
    pos = joint_positions(list(joints.values()), ['steering_joint', 'wheel_fl_joint'],
                          [0.2, 3.0])
    assert pos == {'steering_joint': 0.2, 'steering_fr_joint': 0.2, 'wheel_fl_joint': 3.0}
    # URDF rpy is fixed-axis roll, pitch, yaw: a pure yaw is a rotation about z
    np.testing.assert_allclose(quaternion_from_rpy(0.0, 0.0, 1.0),
                               [0.0, 0.0, math.sin(0.5), math.cos(0.5)])


@pytest.mark.parametrize('doc, needle', [
    ('not xml', 'not XML'), ('<robots/>', 'not <robot>'),
    ('<robot><joint name="j" type="ball"/></robot>', "joint 'j'"),
    ('<robot><joint name="j" type="fixed"><parent link="a"/><child link="b"/>'
     '<origin xyz="1 2"/></joint></robot>', 'is not three'),
])
def test_a_bad_robot_description_is_refused_naming_what(doc, needle) -> None:
    with pytest.raises(DescriptionError, match=needle):
        parse_joints(doc)


def test_tyre_force_arrows_turn_with_the_front_wheels() -> None:
    fx, fy = np.array([1.0, 1.0, 1.0, 1.0]), np.zeros(4)
    arrows, circles = tyre_force_geometry(CAR.vehicle, 0.5, fx, fy, np.full(4, 10.0), scale=1.0)
    d = arrows[:, 1] - arrows[:, 0]
    np.testing.assert_allclose(d[0, :2], [math.cos(0.5), math.sin(0.5)])
    np.testing.assert_allclose(d[2, :2], [1.0, 0.0])
    r = np.hypot(circles[1, :, 0] - arrows[1, 0, 0], circles[1, :, 1] - arrows[1, 0, 1])
    np.testing.assert_allclose(r, 10.0)


# -- teleop and bring-up -------------------------------------------------------------------
def test_teleop_keys_step_and_clamp_the_command() -> None:
    lim = TeleopLimits(speed_step=0.5, steering_step=0.1, max_speed=1.0, max_steering=0.15)
    cmd = TeleopCommand()
    for key in split_keys('www\x1b[D\x1b[Dx'):
        cmd = apply_key(cmd, key, lim)
    assert cmd == TeleopCommand(1.0, 0.15)              # clamped; unknown 'x' ignored
    assert apply_key(cmd, 's', lim).speed_m_s == 0.5
    assert apply_key(cmd, ' ', lim) == TeleopCommand()
    assert apply_key(cmd, 'S', lim).speed_m_s == 0.5     # caps lock
    assert apply_key(cmd, 'q', lim) is None


def test_namespaces_and_the_stack() -> None:
    assert check_namespace('car1') == '/car1' and check_namespace('/a/b/') == '/a/b'
    assert check_namespace('') == ''
    with pytest.raises(FourWDError, match="'1car' is not a ROS namespace"):
        check_namespace('1car')
    names = [n.executable for n in stack(True, record='')]
    assert names == ['simulator', 'reference_model', 'controller', 'state_publisher',
                     'recorder']
    args = stack(True)[0].ros_args('p.yaml', '/car1')
    assert args == ['--params-file', 'p.yaml', '-r', '__ns:=/car1', '-p', 'publish_clock:=true']
