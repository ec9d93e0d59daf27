"""
The ROS 2 tools people already use, with the simulator's nodes.

TF (REP 105), the robot description, markers, standard command messages, /initialpose,
/diagnostics, teleop, launch and bag info.

Nodes run as processes on real DDS, each test on its own domain in the loopback namespace.
"""
from __future__ import annotations

import ast
import math
import os
from pathlib import Path
import pty
import re
import select
import subprocess
import sys
import time

from ackermann_msgs.msg import AckermannDriveStamped
from diagnostic_msgs.msg import DiagnosticArray
from fourwd_sim.bag.reader import read_bag
from fourwd_sim.messages import stamp_to_seconds
from fourwd_sim.nodes.recorder import topic_status
from geometry_msgs.msg import PoseWithCovarianceStamped, Twist, TwistStamped
from nav_msgs.msg import Odometry
import numpy as np
import pytest
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from ros_harness import BIN, PARAMS
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, Float64MultiArray, String
from tf2_msgs.msg import TFMessage
from visualization_msgs.msg import MarkerArray

ROOT = Path(__file__).resolve().parent.parent
LATCHED = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
JAZZY_HASHES = {
    'tf2_msgs/msg/TFMessage':
        'RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087',
    'ackermann_msgs/msg/AckermannDriveStamped':
        'RIHS01_48ca7612a08d3bb72744fd98b71b7cf2ea24c6ad50fa4e1aa0bbad963c90d8cf',
}


def t_of(m) -> float:
    return stamp_to_seconds(m.header.stamp)


def yaw_of(q) -> float:
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


def speed(m: Odometry) -> float:
    return math.hypot(m.twist.twist.linear.x, m.twist.twist.linear.y)


def test_interface_packages_have_jazzys_type_hashes(probe) -> None:
    for msg_type, topic in ((TFMessage, '/hash_tf'), (AckermannDriveStamped, 'hash_drive')):
        probe.node.create_publisher(msg_type, topic, 10)
    got = {}
    assert probe.spin_until(lambda: got.update({
        i.topic_type: str(i.topic_type_hash) for t in ('/hash_tf', '/hash_drive')
        for i in probe.node.get_publishers_info_by_topic(t)}) or len(got) == 2, 10)
    assert got == JAZZY_HASHES


# -- TF and the robot description ----------------------------------------------------------
@pytest.mark.ros
def test_tf_odom_to_base_link_is_the_odometry_pose_with_its_stamp(ros) -> None:
    odom = ros.collect(Odometry, 'odom')
    tf = ros.collect(TFMessage, '/tf')
    ros.start('simulator', '-p', 'initial_speed:=1.0')
    steer = ros.publisher(Float64, 'cmd/steering')
    assert ros.spin_until(lambda: len(odom) > 150 and len(tf) > 150, 60,
                          every=lambda: steer.publish(Float64(data=0.2)))
    by_stamp = {t_of(m): m for _, m in odom}
    matched = 0
    for _, msg in tf:
        assert len(msg.transforms) == 1
        tr = msg.transforms[0]
        assert (tr.header.frame_id, tr.child_frame_id) == ('odom', 'base_link')
        o = by_stamp.get(t_of(tr))
        if o is None:
            continue
        matched += 1
        p = o.pose.pose
        np.testing.assert_allclose(
            [tr.transform.translation.x, tr.transform.translation.y, tr.transform.translation.z,
             tr.transform.rotation.z, tr.transform.rotation.w],
            [p.position.x, p.position.y, 0.0, p.orientation.z, p.orientation.w], atol=0.0)
    assert matched > 100
    # it turned: the transform carries a yaw, not only a translation
    assert abs(yaw_of(tf[-1][1].transforms[0].transform.rotation)) > 0.05


@pytest.mark.ros
def test_several_cars_have_their_own_frames_and_a_static_map(ros) -> None:
    tf = ros.collect(TFMessage, '/tf')
    static = ros.collect(TFMessage, '/tf_static', LATCHED)
    ros.start('simulator', '-p', 'cars:=[car1, car2]', '-p', 'publish_map_odom_tf:=true')
    assert ros.spin_until(lambda: tf and static, 60)
    frames = {(t.header.frame_id, t.child_frame_id) for t in tf[-1][1].transforms}
    assert frames == {('car1/odom', 'car1/base_link'), ('car2/odom', 'car2/base_link')}
    st = {(t.header.frame_id, t.child_frame_id): t for t in static[-1][1].transforms}
    assert set(st) == {('map', 'car1/odom'), ('map', 'car2/odom')}
    assert all(t.transform.rotation.w == 1.0 for t in st.values())
    # the second car stands 1 m to the side in the shared frame
    car2 = [t for t in tf[-1][1].transforms if t.child_frame_id == 'car2/base_link'][0]
    assert car2.transform.translation.y == 1.0


def test_urdf_is_read_by_urdfdom_with_wheels_on_the_ground(tmp_path) -> None:
    from urdf_parser_py.urdf import URDF

    from fourwd_sim.params.files import load_params

    params = load_params(PARAMS)
    out = subprocess.run([str(BIN / 'fourwd-sim'), 'urdf', '--params', str(PARAMS), '--prefix',
                          'car1/'], capture_output=True, text=True, check=True, timeout=120)
    robot = URDF.from_xml_string(out.stdout)
    links = {link.name for link in robot.links}
    for w in ('fl', 'fr', 'rl', 'rr'):
        assert f'car1/wheel_{w}_link' in links
    assert {'car1/base_link', 'car1/imu_link', 'car1/steering_fl_link',
            'car1/steering_fr_link'} <= links
    joints = robot.joint_map
    veh = params.vehicle
    r0 = veh.wheel_radius
    expected = {'steering_joint': (veh.cog_to_front_axle, veh.track_width / 2, r0),
                'steering_fr_joint': (veh.cog_to_front_axle, -veh.track_width / 2, r0),
                'wheel_rl_joint': (-veh.cog_to_rear_axle, veh.track_width / 2, r0),
                'wheel_rr_joint': (-veh.cog_to_rear_axle, -veh.track_width / 2, r0)}
    for name, xyz in expected.items():
        np.testing.assert_allclose(joints[name].origin.xyz, xyz, rtol=1e-9)
    for w in ('fl', 'fr', 'rl', 'rr'):
        j = joints[f'wheel_{w}_joint']
        assert j.type == 'continuous' and list(j.axis) == [0.0, 1.0, 0.0]
        radius = robot.link_map[f'car1/wheel_{w}_link'].visual.geometry.radius
        assert radius == pytest.approx(r0)   # centre at r0 above base_link: on the ground
    assert joints['steering_fr_joint'].mimic.joint == 'steering_joint'
    assert joints['steering_joint'].limit.upper == pytest.approx(veh.max_steering_angle)
    bad = subprocess.run([str(BIN / 'fourwd-sim'), 'urdf', '--prefix', 'car1'],
                         capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and 'must end with "/"' in bad.stderr


@pytest.mark.ros
def test_state_publisher_turns_the_achieved_joint_angles_into_tf(ros) -> None:
    joints = ros.collect(JointState, 'joint_states')
    tf = ros.collect(TFMessage, '/tf')
    static = ros.collect(TFMessage, '/tf_static', LATCHED)
    desc = ros.collect(String, 'robot_description', LATCHED)
    ros.start('simulator', '-p', 'initial_speed:=2.0')
    ros.start('state_publisher')
    steer = ros.publisher(Float64, 'cmd/steering')
    wheels = {}

    def moving_joints() -> bool:
        for _, msg in tf:
            for t in msg.transforms:
                if t.header.frame_id != 'odom':
                    wheels.setdefault(t_of(t), {})[t.child_frame_id] = t
        # this probe may match the joint states later than the TF (discovery): wait
        # for 30 instants it has both of
        stamps = {t_of(m) for _, m in joints}
        both = [s for s, frames in wheels.items() if s in stamps and len(frames) >= 6]
        return len(both) > 30 and bool(static) and bool(desc)
    assert ros.spin_until(moving_joints, 60, every=lambda: steer.publish(Float64(data=0.15)))
    assert '<robot name="fourwd_car">' in desc[-1][1].data
    fixed = {t.child_frame_id: t for t in static[-1][1].transforms}
    assert set(fixed) == {'imu_link'} and fixed['imu_link'].header.frame_id == 'base_link'
    by_stamp = {t_of(m): m for _, m in joints}
    checked = 0
    for stamp_s, frames in wheels.items():
        js = by_stamp.get(stamp_s)
        if js is None or len(frames) < 6:
            continue
        pos = dict(zip(js.name, js.position))
        # steering hinge: a rotation about z by the achieved angle, both sides alike
        for hinge in ('steering_fl_link', 'steering_fr_link'):
            assert yaw_of(frames[hinge].transform.rotation) == pytest.approx(
                pos['steering_joint'], abs=1e-9)
        # wheel: a rotation about y by its angle
        q = frames['wheel_rl_link'].transform.rotation
        angle = 2.0 * math.atan2(q.y, q.w)
        assert math.remainder(angle - pos['wheel_rl_joint'], 2 * math.pi) == pytest.approx(
            0.0, abs=1e-9)
        assert frames['wheel_fl_link'].header.frame_id == 'steering_fl_link'
        checked += 1
    assert checked > 30
    assert pos['steering_joint'] == pytest.approx(0.15)


@pytest.mark.ros
def test_markers_only_while_watched_and_the_path_kept_meanwhile(ros) -> None:
    def simulator_takes_reference() -> bool:
        return any(i.node_name == 'simulator'
                   for i in ros.node.get_subscriptions_info_by_topic('/reference'))

    odom = ros.collect(Odometry, 'odom')
    ros.start('simulator', '-p', 'initial_speed:=2.0')
    ref = ros.publisher(TwistStamped, 'reference')
    # nobody watches: no markers are built, the reference (for its arrow) is not taken
    assert ros.spin_until(lambda: len(odom) > 100, 60)
    assert not simulator_takes_reference()
    markers = ros.collect(MarkerArray, 'visualization')
    tyres = ros.collect(Float64MultiArray, 'tyre_states')     # also sent only when read
    msg = TwistStamped()
    msg.twist.linear.x = 1.5
    assert ros.spin_until(lambda: len(markers) > 5 and len(tyres) > 5, 30,
                          every=lambda: ref.publish(msg))
    assert all(len(m.data) == 24 and np.all(np.isfinite(m.data)) for _, m in tyres)
    assert simulator_takes_reference()
    t_first = t_of(markers[0][1].markers[0])
    first_path = next(m for m in markers[0][1].markers if m.ns == 'path')
    # the trail was kept while nobody watched: it reaches back before the first markers
    assert len(first_path.points) > 10
    x0 = [o for _, o in odom if t_of(o) < t_first - 0.4][0].pose.pose.position.x
    assert min(p.x for p in first_path.points) <= x0 + 1e-9
    arrow = next(m for _, a in markers[-3:] for m in a.markers if m.ns == 'reference_velocity'
                 and m.color.a == 1.0)
    assert arrow.points[1].x == pytest.approx(0.1 * 1.5)     # 0.1 m per m/s
    # the viewer leaves: the simulator lets the reference go again
    ros.node.destroy_subscription(ros.subscriptions.pop('visualization'))
    assert ros.spin_until(lambda: not simulator_takes_reference(), 30)


@pytest.mark.ros
def test_markers_draw_the_tyre_forces_of_tyre_states(ros) -> None:
    from fourwd_sim.params.files import load_params
    from fourwd_sim.core.model.vehicle import D_FX, D_FY, D_FZ, ND
    from fourwd_sim.description import FORCE_SCALE_M_PER_N

    params = load_params(PARAMS)
    tyres = ros.collect(Float64MultiArray, 'tyre_states')
    markers = ros.collect(MarkerArray, 'visualization')
    ros.start('simulator', '-p', 'initial_speed:=2.0')
    steer = ros.publisher(Float64, 'cmd/steering')
    # coasting in a steady turn: the forces change slowly between two publishes
    assert ros.spin_until(lambda: len(markers) > 40, 60,
                          every=lambda: steer.publish(Float64(data=0.1)))
    times = np.array([t for t, _ in markers])
    rates = 1.0 / np.diff(times[10:])
    assert np.median(rates) <= 21.0      # <= 20 Hz
    t_rx, last = markers[-1]
    before = [m for t, m in tyres if t <= t_rx]
    d = np.array(before[-1].data).reshape(4, ND)
    arrows = [m for m in last.markers if m.ns == 'tyre_force']
    circles = [m for m in last.markers if m.ns == 'friction_circle']
    assert len(arrows) == 4 and len(circles) == 4
    assert {m.ns for m in last.markers} >= {'velocity', 'reference_velocity', 'path'}
    pos = params.vehicle.wheel_positions()
    for k in range(4):
        a0, a1 = arrows[k].points
        assert (a0.x, a0.y) == pytest.approx(tuple(pos[k]))
        delta = 0.1 if k < 2 else 0.0
        fx, fy = d[k, D_FX], d[k, D_FY]
        body = np.array([fx * math.cos(delta) - fy * math.sin(delta),
                         fx * math.sin(delta) + fy * math.cos(delta)])
        drawn = np.array([a1.x - a0.x, a1.y - a0.y]) / FORCE_SCALE_M_PER_N
        np.testing.assert_allclose(drawn, body, rtol=0.03, atol=0.05)
        radius = math.hypot(circles[k].points[0].x - pos[k, 0], circles[k].points[0].y - pos[k, 1])
        assert radius / FORCE_SCALE_M_PER_N == pytest.approx(params.tyre.peak_mu * d[k, D_FZ],
                                                             rel=0.02)
    assert np.sum(d[:, D_FY]) > 0.5, d    # it really corners: lateral forces to draw


# -- standard commands ---------------------------------------------------------------------
def start_loop(ros, *extra: str) -> tuple[list, list]:
    odom = ros.collect(Odometry, 'odom')
    ref = ros.collect(TwistStamped, 'reference')
    ros.start('simulator')
    ros.start('reference_model', *extra)
    ros.start('controller')
    assert ros.spin_until(lambda: odom and ros.node.count_subscribers('/cmd_vel') > 0
                          and ros.node.count_subscribers('/drive') > 0, 60)
    return odom, ref


def settle(ros, odom, publish, seconds: float, until=None) -> None:
    """Publish a command at 20 Hz for ``seconds``, then on until ``until(odom)`` (<= 30 s)."""
    t0 = time.monotonic()
    state = {'next': 0.0}

    def feed() -> None:
        if time.monotonic() >= state['next']:
            state['next'] = time.monotonic() + 0.05
            publish()
    assert ros.spin_until(lambda: time.monotonic() - t0 > seconds, seconds + 30, every=feed)
    if until is not None:
        ros.spin_until(lambda: until(odom), 30, every=feed)


def steady_at(value: float, rel: float, quantity=speed, n: int = 50):
    """Predicate: the last n odometry messages all within rel of value (a settled car)."""
    return lambda odom: len(odom) >= n and all(
        abs(quantity(m) - value) <= rel * abs(value) for _, m in odom[-n:])


@pytest.mark.ros
def test_cmd_vel_reaches_the_commanded_speed_and_yaw_rate(ros) -> None:
    odom, ref = start_loop(ros)
    pub = ros.publisher(TwistStamped, 'cmd_vel')
    cmd = TwistStamped()
    cmd.twist.linear.x, cmd.twist.angular.z = 2.0, 0.6
    v_ok, r_ok = steady_at(2.0, 0.01), steady_at(0.6, 0.025, lambda m: m.twist.twist.angular.z)
    settle(ros, odom, lambda: pub.publish(cmd), 4.0, lambda o: v_ok(o) and r_ok(o))
    v = np.array([speed(m) for _, m in odom[-50:]])
    r = np.array([m.twist.twist.angular.z for _, m in odom[-50:]])
    assert np.mean(v) == pytest.approx(2.0, rel=0.02)
    assert np.mean(r) == pytest.approx(0.6, rel=0.05)
    # backwards: a negative target speed brakes to standstill and holds, no division by zero
    cmd.twist.linear.x, cmd.twist.angular.z = -1.0, 0.6
    settle(ros, odom, lambda: pub.publish(cmd), 4.0)
    assert speed(odom[-1][1]) < 0.05 and ref[-1][1].twist.linear.x == 0.0
    assert abs(ref[-1][1].twist.angular.z) < 1e-9
    assert ros.procs['reference_model'].poll() is None


@pytest.mark.ros
def test_unstamped_twist_when_asked_for(ros) -> None:
    odom, _ = start_loop(ros, '-p', 'cmd_vel_type:=plain')
    pub = ros.publisher(Twist, 'cmd_vel')
    cmd = Twist()
    cmd.linear.x = 1.5
    settle(ros, odom, lambda: pub.publish(cmd), 3.0, steady_at(1.5, 0.01))
    assert speed(odom[-1][1]) == pytest.approx(1.5, rel=0.02)


@pytest.mark.ros
def test_cmd_vel_takes_the_type_of_its_first_publisher(ros) -> None:
    # Jazzy's teleop_twist_keyboard publishes a plain Twist unless stamped:=true: by
    # default (cmd_vel_type auto) it drives the car, and the other type is warned about
    odom, _ = start_loop(ros)
    pub = ros.publisher(Twist, 'cmd_vel')
    cmd = Twist()
    cmd.linear.x = 1.5
    settle(ros, odom, lambda: pub.publish(cmd), 3.0, steady_at(1.5, 0.01))
    assert speed(odom[-1][1]) == pytest.approx(1.5, rel=0.02)
    log = ros.log('reference_model')
    assert 'cmd_vel_type auto' in log and 'geometry_msgs/msg/Twist' in log, log
    assert 'its messages are ignored' not in log       # no warning about the one it took


@pytest.mark.ros
def test_the_deprecated_cmd_vel_stamped_still_works_and_says_so(ros) -> None:
    odom, _ = start_loop(ros, '-p', 'cmd_vel_stamped:=false')
    pub = ros.publisher(Twist, 'cmd_vel')
    cmd = Twist()
    cmd.linear.x = 1.0
    settle(ros, odom, lambda: pub.publish(cmd), 3.0, steady_at(1.0, 0.01))
    assert 'cmd_vel_stamped is deprecated' in ros.log('reference_model')


@pytest.mark.ros
def test_ackermann_drive_speed_steering_and_acceleration_limit(ros) -> None:
    odom, ref = start_loop(ros)
    pub = ros.publisher(AckermannDriveStamped, 'drive')
    cmd = AckermannDriveStamped()
    cmd.drive.speed, cmd.drive.steering_angle, cmd.drive.acceleration = 2.5, 0.1, 1.0
    n0 = len(ref)
    settle(ros, odom, lambda: pub.publish(cmd), 3.0, steady_at(2.5, 0.01))
    v_r = np.array([math.hypot(m.twist.linear.x, m.twist.linear.y) for _, m in ref[n0:]])
    t_r = np.array([t_of(m) for _, m in ref[n0:]])
    ramp = (v_r > 0.5) & (v_r < 2.0)
    slope = np.polyfit(t_r[ramp], v_r[ramp], 1)[0]
    assert slope == pytest.approx(1.0, rel=0.05)         # the acceleration limit asked for
    assert speed(odom[-1][1]) == pytest.approx(2.5, rel=0.02)
    assert odom[-1][1].twist.twist.angular.z > 0.3        # it turns left
    # the newest valid source is in charge, and the switch is logged
    accel = ros.publisher(Float64, 'driver/acceleration')
    settle(ros, odom, lambda: accel.publish(Float64(data=-1.0)), 1.0)
    assert ros.spin_until(lambda: "now following 'driver/*' (was 'drive')"
                          in ros.log('reference_model'), 10)


@pytest.mark.ros
def test_wrong_type_and_incompatible_qos_are_named_never_silent(ros) -> None:
    ros.start('simulator')
    ros.start('reference_model')
    odom = ros.collect(Odometry, 'odom')
    assert ros.spin_until(lambda: odom, 60)
    ros.publisher(String, 'cmd_vel')              # a String where a TwistStamped belongs
    best_effort = QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT)
    ros.publisher(Float64, 'cmd/steering', best_effort)
    t0 = time.monotonic()
    assert ros.spin_until(lambda: 'expects geometry_msgs/msg/TwistStamped' in
                          ros.log('reference_model'), 20), ros.log('reference_model')
    # the latency (the watch period, 1 s, plus discovery) is printed, not asserted: no
    # absolute timing thresholds in tests on a shared machine
    print(f'wrong type on cmd_vel named after {time.monotonic() - t0:.2f} s')
    line = [ln for ln in ros.log('reference_model').splitlines() if 'expects' in ln][0]
    assert 'std_msgs/msg/String' in line and '/cmd_vel' in line
    assert ros.spin_until(lambda: 'incompatible' in ros.log('simulator'), 20), \
        ros.log('simulator')
    line = [ln for ln in ros.log('simulator').splitlines() if 'incompatible' in ln][0]
    assert '/cmd/steering' in line and 'reliability' in line


@pytest.mark.ros
def test_initialpose_places_the_car_at_rest_and_restarts_the_loop(ros) -> None:
    odom, ref = start_loop(ros, '-p', 'initial_speed:=2.0')
    pose = ros.publisher(PoseWithCovarianceStamped, 'initialpose')
    ros.wait_for_subscribers(pose)
    msg = PoseWithCovarianceStamped()
    msg.header.frame_id = 'odom'
    msg.pose.pose.position.x, msg.pose.pose.position.y = 3.0, -2.0
    msg.pose.pose.orientation.z, msg.pose.pose.orientation.w = math.sin(0.4), math.cos(0.4)
    accel = ros.publisher(Float64, 'driver/acceleration')
    settle(ros, odom, lambda: accel.publish(Float64(data=0.0)), 1.0)
    n = len(odom)
    pose.publish(msg)
    assert ros.spin_until(lambda: abs(odom[-1][1].pose.pose.position.x - 3.0) < 0.05, 20)
    o = [m for _, m in odom[n:] if abs(m.pose.pose.position.x - 3.0) < 0.05][0]   # placed
    assert o.pose.pose.position.y == pytest.approx(-2.0, abs=0.05)
    assert yaw_of(o.pose.pose.orientation) == pytest.approx(0.8, abs=0.01)
    assert speed(o) < 0.05
    assert ros.spin_until(lambda: 'placed at x 3.000 m, y -2.000 m, yaw 0.800 rad' in
                          ros.log('simulator'), 10), ros.log('simulator')
    # the loop restarts from rest too: the reference at standstill, the car stays there
    ros.spin_for(1.0)
    assert ref[-1][1].twist.linear.x == 0.0 and speed(odom[-1][1]) < 0.05
    # a pose in a frame the car does not know is refused, named
    msg.header.frame_id = 'somewhere'
    pose.publish(msg)
    assert ros.spin_until(lambda: "in frame 'somewhere'" in ros.log('simulator'), 10)


@pytest.mark.ros
def test_diagnostics_on_the_absolute_topic_with_the_achieved_real_time_factor(ros) -> None:
    diag = ros.collect(DiagnosticArray, '/diagnostics')
    ros.start('simulator', '-r', '__ns:=/car7')
    ros.start('reference_model', '-r', '__ns:=/car7')

    def names() -> set:
        return {s.name for _, m in diag for s in m.status}
    # named with the namespace: another car's statuses on /diagnostics are not these
    assert ros.spin_until(lambda: {'car7/simulator: simulation', 'car7/reference_model: reference'}
                          <= names() and len(diag) > 4, 30)
    sim = [s for _, m in diag for s in m.status if s.name == 'car7/simulator: simulation'][-1]
    values = {kv.key: kv.value for kv in sim.values}
    assert float(values['real_time_factor_achieved']) == pytest.approx(1.0, abs=0.2)


# -- teleop, launch, bring-up ---------------------------------------------------------------
def read_until(fd: int, pattern: str, timeout: float) -> str:
    out, end = '', time.monotonic() + timeout
    while time.monotonic() < end and pattern not in out:
        if select.select([fd], [], [], 0.1)[0]:
            try:
                out += os.read(fd, 4096).decode(errors='ignore')
            except OSError:
                break
    return out


@pytest.mark.ros
def test_teleop_drives_from_a_terminal(ros) -> None:
    drive = ros.collect(AckermannDriveStamped, 'drive')
    leader, follower = pty.openpty()
    proc = subprocess.Popen([str(BIN / 'teleop')], stdin=follower, stdout=follower,
                            stderr=follower, env=ros.env, close_fds=True)
    os.close(follower)
    try:
        assert 'speed  0.00 m/s' in read_until(leader, 'speed  0.00 m/s', 60)
        os.write(leader, b'www')
        os.write(leader, b'\x1b[D')                     # left arrow
        screen = read_until(leader, 'speed  0.75 m/s   steering +0.050 rad', 20)
        assert 'speed  0.75 m/s   steering +0.050 rad' in screen
        assert ros.spin_until(lambda: drive and drive[-1][1].drive.speed == 0.75, 20)
        assert drive[-1][1].drive.steering_angle == pytest.approx(0.05)
        os.write(leader, b' ')
        assert ros.spin_until(lambda: drive[-1][1].drive.speed == 0.0, 20)
        os.write(leader, b'd')
        os.write(leader, b'q')
        assert proc.wait(20) == 0
        assert drive[-1][1].drive.speed == 0.0 and drive[-1][1].drive.steering_angle == 0.0
    finally:
        if proc.poll() is None:
            proc.kill()
        os.close(leader)
    no_tty = subprocess.run([str(BIN / 'teleop')], stdin=subprocess.DEVNULL, env=ros.env,
                            capture_output=True, text=True, timeout=60)
    assert no_tty.returncode == 2 and 'needs a terminal' in no_tty.stderr


def test_launch_file_names_only_what_is_installed() -> None:
    """`launch` is not on PyPI: check the file statically, and its node set is stack()'s."""
    from fourwd_sim.bringup import stack

    text = (ROOT / 'launch' / 'sim.launch.py').read_text()
    tree = ast.parse(text)
    setup = (ROOT / 'setup.py').read_text()
    scripts = set(re.findall(r"'([a-z_\-]+) = fourwd_sim", setup))
    args = {n.args[0].value for n in ast.walk(tree) if isinstance(n, ast.Call)
            and getattr(n.func, 'id', '') == 'DeclareLaunchArgument'}
    assert args == {'params_file', 'namespace', 'use_sim_time', 'rviz', 'record'}
    assert 'generate_launch_description' in {n.name for n in tree.body
                                             if isinstance(n, ast.FunctionDef)}
    for node in stack(True, record=''):
        assert node.executable in scripts
    # files it names exist and setup.py installs them
    assert (ROOT / 'config' / 'model_car.yaml').is_file()
    assert (ROOT / 'rviz' / 'fourwd_sim.rviz').is_file()
    assert "glob('launch/*.launch.py')" in setup and "glob('rviz/*.rviz')" in setup
    import yaml
    rviz = yaml.safe_load((ROOT / 'rviz' / 'fourwd_sim.rviz').read_text())
    vm = rviz['Visualization Manager']
    assert vm['Global Options']['Fixed Frame'] == 'odom'
    classes = {d['Class'] for d in vm['Displays']}
    assert {'rviz_default_plugins/RobotModel', 'rviz_default_plugins/TF',
            'rviz_default_plugins/Odometry', 'rviz_default_plugins/MarkerArray'} <= classes
    for name in ('robot_state_publisher', 'rviz2', 'launch_ros'):
        assert name in (ROOT / 'package.xml').read_text()
    # namespace:=car1: RViz runs in it (its relative topics are the car's) on the car's
    # odom; robot_state_publisher prefixes the URDF's links as the simulator its frames
    nodes = [n for n in ast.walk(tree) if isinstance(n, ast.Call)
             and getattr(n.func, 'id', '') == 'Node']
    rviz_node = next(n for n in nodes if any(
        k.arg == 'executable' and getattr(k.value, 'value', '') == 'rviz2' for k in n.keywords))
    assert any(k.arg == 'namespace' for k in rviz_node.keywords)
    assert "'--fixed-frame', default_frame_prefix(namespace) + 'odom'" in text
    assert "'frame_prefix': default_frame_prefix(namespace)" in text
    relative = [d['Topic']['Value'] for d in vm['Displays'] if isinstance(d.get('Topic'), dict)]
    assert relative and not any(t.startswith('/') for t in relative), relative


def test_up_waits_until_the_recorder_is_matched_with_every_publisher_seen() -> None:
    from fourwd_sim.bringup import unmatched

    seen = {'/tf': 2, '/car3/odom': 1, '/car3/drive': 0}.get
    assert unmatched({'/tf': 2, '/car3/odom': 1, '/car3/drive': 0}, seen) == []
    # the probe saw the state publisher's /tf before the recorder did
    assert unmatched({'/tf': 1, '/car3/odom': 1, '/car3/drive': 0}, seen) == [
        '/tf (1 of 2 publishers)']
    # matched with more than the probe has seen yet (it discovered one first): fine
    assert unmatched({'/tf': 3, '/car3/odom': 1, '/car3/drive': 1}, seen) == []


@pytest.mark.ros
def test_fourwd_sim_up_starts_a_connected_stack_that_drives(ros, tmp_path) -> None:
    odom = ros.collect(Odometry, '/car3/odom')
    desc = ros.collect(String, '/car3/robot_description', LATCHED)
    diag = ros.collect(DiagnosticArray, '/diagnostics')
    bag = tmp_path / 'bag'
    proc = subprocess.Popen([str(BIN / 'fourwd-sim'), 'up', '--params', str(PARAMS),
                             '--namespace', 'car3', '--record', str(bag)], env=ros.env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        line = ''
        fd = proc.stdout.fileno()
        end = time.monotonic() + 120
        while 'connected' not in line and time.monotonic() < end and proc.poll() is None:
            if select.select([fd], [], [], 0.1)[0]:
                line += proc.stdout.readline()
            ros.spin_for(0.01)
        assert 'simulator, reference_model, controller, state_publisher, recorder connected' \
            in line, line
        t_connected = time.time()     # wall time: the odometry's stamps
        pub = ros.publisher(AckermannDriveStamped, '/car3/drive')

        def recorder_drive_publishers() -> int:
            status = [s for _, m in diag for s in m.status if s.name == 'car3/recorder: recording']
            values = {kv.key: kv.value for kv in status[-1].values} if status else {}
            return topic_status(values).get('/car3/drive', (0, 0))[0]
        # what a user does before driving a recorded run: wait until the recorder has it
        assert ros.spin_until(lambda: recorder_drive_publishers() == 1, 30), diag[-1:]
        cmd = AckermannDriveStamped()
        cmd.drive.speed = 1.0
        settle(ros, odom, lambda: pub.publish(cmd), 2.0, steady_at(1.0, 0.01))
        assert speed(odom[-1][1]) == pytest.approx(1.0, rel=0.02)
        # latched: it reaches this late joiner once discovery matched it (bounded wait)
        assert ros.spin_until(lambda: desc, 30) and '<robot' in desc[-1][1].data
    finally:
        proc.send_signal(2)
        out, _ = proc.communicate(timeout=60)
    assert proc.returncode == 0, out
    # "connected" promises the recorder is matched: every odometry message published from
    # then on is in the bag, up to the last 0.5 s (which may be in flight at Ctrl-C)
    bag_odom = [m for _, m in read_bag(bag, ['/car3/odom'])['/car3/odom']]
    recorded = {(m.header.stamp.sec, m.header.stamp.nanosec) for m in bag_odom}
    last = max(stamp_to_seconds(m.header.stamp) for _, m in odom)
    # (this probe may have received them late: then fewer are in the window)
    seen = [(m.header.stamp.sec, m.header.stamp.nanosec) for _, m in odom
            if t_connected < stamp_to_seconds(m.header.stamp) < last - 0.5]
    assert [s for s in seen if s not in recorded] == []
    # and the bag has the drive: the settled 1 m/s this probe saw
    assert sum(1 for m in bag_odom if abs(speed(m) - 1.0) <= 0.01) >= 50
    info = subprocess.run([str(BIN / 'fourwd-sim'), 'bag', 'info', str(bag)],
                          capture_output=True, text=True, timeout=120)
    assert info.returncode == 0, info.stderr
    for topic, kind in (('/tf', 'tf2_msgs/msg/TFMessage'),
                        ('/car3/robot_description', 'std_msgs/msg/String'),
                        ('/tf_static', 'tf2_msgs/msg/TFMessage'),
                        ('/car3/drive', 'ackermann_msgs/msg/AckermannDriveStamped')):
        row = [ln for ln in info.stdout.splitlines() if f'Topic: {topic} |' in ln]
        assert row and f'Type: {kind}' in row[0], info.stdout
        count = int(re.search(r'Count: (\d+)', row[0]).group(1))
        assert count >= 1
    latched = [ln for ln in info.stdout.splitlines() if 'robot_description' in ln][0]
    assert 'transient_local' in latched
    assert re.search(r'Duration:\s+\d+\.\d+s', info.stdout)
    # Foxglove decodes MCAP by the schemas in the file: every channel has one
    from fourwd_sim.bag.reader import mcap_schemas
    schemas = mcap_schemas(next(bag.glob('*.mcap')))
    assert schemas['/tf'][0] == 'ros2msg'
    assert 'geometry_msgs/TransformStamped[] transforms' in schemas['/tf'][1]
    assert 'float32 steering_angle' in schemas['/car3/drive'][1]


def _up_until_connected(ros, *args: str, env: dict | None = None) -> subprocess.Popen:
    """Start ``fourwd-sim up ARGS`` in a process group of its own; return once connected."""
    proc = subprocess.Popen([str(BIN / 'fourwd-sim'), 'up', '--params', str(PARAMS), *args],
                            env=ros.env | (env or {}), stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT,
                            text=True, start_new_session=True)     # a terminal's group
    out, fd, end = '', proc.stdout.fileno(), time.monotonic() + 120
    while 'connected' not in out and time.monotonic() < end and proc.poll() is None:
        if select.select([fd], [], [], 0.1)[0]:
            out += proc.stdout.readline()
    assert 'recorder connected' in out, out
    return proc


@pytest.mark.ros
@pytest.mark.parametrize('how', ['ctrl-c at the terminal', 'sigint to up', 'sigterm to up'])
def test_every_way_of_stopping_up_leaves_a_complete_bag_and_no_traceback(
        ros, tmp_path, how) -> None:
    import signal

    bag, logs = tmp_path / 'bag', tmp_path / 'logs'
    logs.mkdir()
    # `up` keeps its nodes' logs under TMPDIR
    proc = _up_until_connected(ros, '--namespace', 'car4', '--record', str(bag),
                               env={'TMPDIR': str(logs)})
    odom = ros.collect(Odometry, '/car4/odom')
    assert ros.spin_until(lambda: len(odom) >= 50, 30)      # half a second recorded
    if how == 'ctrl-c at the terminal':
        os.killpg(proc.pid, signal.SIGINT)      # the group: up and every node at once
    else:
        proc.send_signal(signal.SIGINT if how == 'sigint to up' else signal.SIGTERM)
    out, _ = proc.communicate(timeout=60)
    assert proc.returncode == 0, out
    assert 'uncleanly' not in out, out
    assert (bag / 'metadata.yaml').is_file(), sorted(p.name for p in bag.iterdir())
    info = subprocess.run([str(BIN / 'fourwd-sim'), 'bag', 'info', str(bag)],
                          capture_output=True, text=True, timeout=120)
    assert info.returncode == 0 and 'cut short' not in info.stdout + info.stderr, info
    assert len(read_bag(bag, ['/car4/odom'])['/car4/odom']) >= 50
    node_logs = list(logs.rglob('*.log'))
    assert len(node_logs) == 5, node_logs
    for log in node_logs:
        assert 'Traceback' not in log.read_text(), (log.name, log.read_text()[-3000:])


@pytest.mark.ros
def test_fourwd_sim_up_on_sim_time_connects_before_any_demand_and_drives(ros) -> None:
    """On sim time the reference is silent until the first demand: up must not wait for it."""
    odom = ros.collect(Odometry, '/car4/odom')
    ref = ros.collect(TwistStamped, '/car4/reference')
    proc = subprocess.Popen([str(BIN / 'fourwd-sim'), 'up', '--params', str(PARAMS),
                             '--namespace', 'car4', '--use-sim-time'], env=ros.env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        line = read_until(proc.stdout.fileno(), 'connected', 120)
        assert 'connected' in line and 'sim time' in line, line
        assert ref == []
        pub = ros.publisher(AckermannDriveStamped, '/car4/drive')
        cmd = AckermannDriveStamped()
        cmd.drive.speed = 1.0
        settle(ros, odom, lambda: pub.publish(cmd), 2.0, steady_at(1.0, 0.01))
        assert speed(odom[-1][1]) == pytest.approx(1.0, rel=0.02)
        # sim time: the stamps count from the simulator's start, not the epoch
        assert 0.0 < t_of(odom[-1][1]) < 600.0 and ref and t_of(ref[-1][1]) < 600.0
    finally:
        proc.send_signal(2)
        out, _ = proc.communicate(timeout=60)
    assert proc.returncode == 0, out


@pytest.mark.ros
def test_fourwd_sim_node_runs_a_node_by_name(ros) -> None:
    odom = ros.collect(Odometry, 'odom')
    proc = subprocess.Popen([str(BIN / 'fourwd-sim'), 'node', 'simulator', '--ros-args',
                             '--params-file', str(PARAMS)], env=ros.env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        assert ros.spin_until(lambda: len(odom) > 5, 60)
    finally:
        proc.send_signal(2)
        assert proc.wait(30) == 0
    bad = subprocess.run([str(BIN / 'fourwd-sim'), 'node', 'simulatr'], capture_output=True,
                         text=True, timeout=60, env=ros.env)
    assert bad.returncode == 2 and 'expected one of simulator' in bad.stderr


def test_bag_info_refuses_what_is_not_a_bag(tmp_path) -> None:
    res = subprocess.run([sys.executable, '-m', 'fourwd_sim.cli', 'bag', 'info', str(tmp_path)],
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 2 and 'no metadata.yaml' in res.stderr


@pytest.mark.ros
def test_the_recorder_records_cmd_vel_as_it_is_published(ros, tmp_path) -> None:
    """cmd_vel as a plain Twist (cmd_vel_stamped false): recorded as a Twist, not dropped."""
    bag = tmp_path / 'bag'
    ros.start('recorder', '-p', f'output:={bag}', params=None)
    pub = ros.publisher(Twist, 'cmd_vel')
    msg = Twist()
    msg.linear.x = 1.25
    assert ros.spin_until(lambda: pub.get_subscription_count() > 0, 30,
                          every=lambda: pub.publish(msg))
    ros.spin_until(lambda: False, 1.0, every=lambda: pub.publish(msg))
    assert ros.stop('recorder') == 0
    from fourwd_sim.bag.reader import read_bag
    got = read_bag(bag, ['/cmd_vel'])['/cmd_vel']
    assert len(got) > 10 and got[-1][1].linear.x == 1.25


@pytest.mark.ros
def test_fourwd_sim_up_says_which_node_failed(ros, tmp_path) -> None:
    """A node that cannot start ends the bring-up: one line naming it, exit code 1."""
    bad = tmp_path / 'bad.yaml'
    bad.write_text('/**:\n  ros__parameters:\n    vehicle:\n      mass: -2.0\n')
    res = subprocess.run([str(BIN / 'fourwd-sim'), 'up', '--params', str(bad)], env=ros.env,
                         capture_output=True, text=True, timeout=180)
    # a bad value is the file's fault: found before anything starts, as the CLI finds it
    assert res.returncode == 2 and res.stderr.count('\n') == 1, res.stdout + res.stderr
    assert 'vehicle.mass' in res.stderr and '-2.0' in res.stderr, res.stderr
    # one a node alone refuses (the rates must divide): the bring-up ends, naming it
    odd = tmp_path / 'odd.yaml'
    odd.write_text('simulator:\n  ros__parameters:\n    publish_rate_hz: 300\n')
    res = subprocess.run([str(BIN / 'fourwd-sim'), 'up', '--params', str(odd)], env=ros.env,
                         capture_output=True, text=True, timeout=180)
    assert res.returncode == 1, res.stdout + res.stderr
    lines = [ln for ln in res.stderr.splitlines() if ln.startswith('fourwd-sim up: error:')]
    assert len(lines) == 1 and 'simulator' in lines[0] and 'exited' in lines[0], res.stderr
    assert 'publish_rate_hz' in lines[0], lines[0]
    missing = subprocess.run([str(BIN / 'fourwd-sim'), 'up', '--params', str(tmp_path / 'no')],
                             env=ros.env, capture_output=True, text=True, timeout=60)
    assert missing.returncode == 2 and 'no such parameters file' in missing.stderr


@pytest.mark.ros
def test_set_param_sets_a_key_on_every_node_of_the_car_that_declares_it(ros) -> None:
    # ros2 param set /simulator tyre.surface ice changed the simulator alone: the reference
    # model and the controller went on with dry asphalt
    import subprocess

    from std_msgs.msg import String

    from fourwd_sim.nodes.common import LATCHED_QOS

    for exe in ('simulator', 'reference_model', 'controller'):
        ros.start(exe, '-r', '__ns:=/car1')
    cars = ros.collect(String, '/car1/model_parameters', LATCHED_QOS)
    assert ros.spin_until(lambda: cars, 30)
    # the three are up (a node that starts later than set-param looks is not set)
    up = lambda: {n for n, ns in ros.node.get_node_names_and_namespaces()  # noqa: E731
                  if ns == '/car1'}
    assert ros.spin_until(lambda: {'simulator', 'reference_model', 'controller'} <= up(), 60)
    res = subprocess.run([str(BIN / 'fourwd-sim'), 'set-param', '--namespace', 'car1',
                          'tyre.surface', 'ice'], env=ros.env, capture_output=True, text=True,
                         timeout=60)
    assert res.returncode == 0, res.stdout + res.stderr
    lines = res.stdout.splitlines()
    assert sorted(lines) == [f"/car1/{n}: tyre.surface = 'ice'"
                             for n in ('controller', 'reference_model', 'simulator')], lines
    assert ros.spin_until(lambda: 'surface: ice' in cars[-1][1].data, 10)
    bad = subprocess.run([str(BIN / 'fourwd-sim'), 'set-param', '--namespace', 'car1',
                          'vehicle.mass', '-3.0'], env=ros.env, capture_output=True, text=True,
                         timeout=60)
    assert bad.returncode == 1 and bad.stdout.count('refused') == 3, bad.stdout
    none = subprocess.run([str(BIN / 'fourwd-sim'), 'set-param', '--namespace', 'car2',
                           '--timeout', '1', 'tyre.surface', 'ice'], env=ros.env,
                          capture_output=True, text=True, timeout=60)
    assert none.returncode == 2 and none.stderr.count('\n') == 1, none.stderr


@pytest.mark.ros
def test_fourwd_sim_up_prints_the_nodes_warnings(ros, tmp_path) -> None:
    import subprocess

    params = tmp_path / 'deprecated.yaml'
    params.write_text((PARAMS.read_text() + '\nreference_model:\n  ros__parameters:\n'
                       '    cmd_vel_stamped: false\n'))
    res = subprocess.run([str(BIN / 'fourwd-sim'), 'up', '--params', str(params),
                          '--run-for', '1.0'], env=ros.env, capture_output=True, text=True,
                         timeout=180)
    assert res.returncode == 0, res.stdout + res.stderr
    assert 'connected' in res.stdout
    warned = [ln for ln in res.stderr.splitlines() if ln.startswith('reference_model: ')]
    assert any('cmd_vel_stamped is deprecated' in ln for ln in warned), res.stderr


@pytest.mark.ros
def test_two_namespaced_cars_share_no_frame_but_map(ros) -> None:
    # base_link jumped between two cars of `fourwd-sim up --namespace car1` / `car2`: both
    # published odom -> base_link unprefixed into the one TF tree
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from tf2_msgs.msg import TFMessage

    latched = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)   # every publisher's
    tf = ros.collect(TFMessage, '/tf')
    static = ros.collect(TFMessage, '/tf_static', latched)
    for car in ('car1', 'car2'):
        ns = ('-r', f'__ns:=/{car}')
        ros.start('simulator', *ns, '-p', 'publish_map_odom_tf:=true', key=f'sim_{car}')
        ros.start('state_publisher', *ns, key=f'state_{car}')

    def frames() -> dict[str, set[str]]:
        out: dict[str, set[str]] = {}
        for _, m in tf + static:
            for t in m.transforms:
                for f in (t.header.frame_id, t.child_frame_id):
                    out.setdefault(f.split('/')[0] if '/' in f else '', set()).add(f)
        return out
    want = {'car1/odom', 'car1/base_link', 'car1/wheel_fl_link', 'car1/imu_link'}
    assert ros.spin_until(lambda: want <= frames().get('car1', set()) and
                          {'car2/odom', 'car2/base_link'} <= frames().get('car2', set())
                          and 'map' in frames().get('', set()), 30), frames()
    assert frames().get('', set()) == {'map'}                  # the only shared frame

    def parents() -> set:
        return {(t.header.frame_id, t.child_frame_id) for _, m in static for t in m.transforms}
    assert ros.spin_until(lambda: {('map', 'car1/odom'), ('map', 'car2/odom')} <= parents(),
                          10), parents()
