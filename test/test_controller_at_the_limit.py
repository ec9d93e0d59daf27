"""
The controller on the realistic car at the limit: on its sensors as on the truth.

A sine-steer lane change at 4 m/s up to 0.8 of the road's grip, offline (the loop the
nodes run, bit for bit) and one case through the nodes; a real loss of grip is still
caught.
"""
from __future__ import annotations

from dataclasses import replace
import math
import re

from fourwd_sim.analysis.acceptance import metric_surface_jump
from fourwd_sim.core.loop.manoeuvres import constant_input, lane_change, Manoeuvre, run, step_input
from fourwd_sim.params.controller_gains import ControllerConfig
from fourwd_sim.params.files import load_params, load_sensors
from fourwd_sim.params.surfaces import surface
import numpy as np
import pytest

FRACTIONS = (0.4, 0.5, 0.6, 0.7, 0.8)


@pytest.fixture(scope='module')
def realistic(config_dir):
    path = config_dir / 'model_car_realistic.yaml'
    return load_params(path), load_sensors(path)


@pytest.mark.parametrize('road', ['dry_asphalt', 'wet_asphalt', 'snow'])
def test_a_lane_change_on_sensors_ends_where_the_one_on_the_truth_does(realistic, road) -> None:
    # the friction-deficit detector read a_y from differences of the observer's estimate
    # and took the reference's own reversal for a loss of grip: at 0.7 of dry grip the car
    # turned -190 deg under the stabiliser, at 0.5 it ended 27 deg and 5.8 m off
    params, sensors = realistic
    p = replace(params, tyre=surface(road))
    for f in FRACTIONS:
        man = lane_change(p, f)
        truth, sensed = run(p, man), run(p, man, sensors=sensors)
        heading = math.degrees(sensed.yaw[-1] - truth.yaw[-1])
        lateral = sensed.y[-1] - truth.y[-1]
        assert abs(heading) < 2.0 and abs(lateral) < 0.3, (road, f, heading, lateral)
        assert abs(math.degrees(truth.yaw[-1])) < 2.0        # the lane change itself: straight on
        assert np.ptp(truth.y) > 0.1                          # ... after moving over


def test_on_sensors_a_real_loss_of_grip_is_still_caught(realistic) -> None:
    params, sensors = realistic
    limit = math.degrees(ControllerConfig().max_side_slip)
    for feed in (None, sensors):
        m = metric_surface_jump(params, 'closed', sensors=feed)
        assert m['beta_max_deg'] < limit, (feed is not None, m['beta_max_deg'])
        assert abs(m['heading_change_deg']) < 150.0           # it did not spin


@pytest.mark.ros
def test_the_lane_change_through_the_nodes_on_sensors(realistic, config_dir, tmp_path) -> None:
    """The three nodes in lockstep on the IMU and encoders, at 0.7 of dry grip."""
    from fourwd_sim.core.loop.driver_script import parse_driver_script
    from fourwd_sim.core.loop.figure1 import run_script
    from fourwd_sim.core.model.vehicle import Y, YAW
    from fourwd_sim.messages import stamp_to_seconds, yaw_of
    from nav_msgs.msg import Odometry
    from ros_harness import Harness
    import yaml

    params, sensors = realistic
    man = lane_change(params, 0.7)
    rows = [{'t': round(0.01 * k, 2), 'steering': man.steering(0.01 * k), 'acceleration': 0.0}
            for k in range(451)]
    drive = tmp_path / 'lane_change.yaml'
    drive.write_text(yaml.safe_dump({'inputs': rows}))
    script = parse_driver_script(yaml.safe_load(drive.read_text()))
    truth = run_script(params, script, 4.5, initial_speed_m_s=4.0)
    sensed = run_script(params, script, 4.5, initial_speed_m_s=4.0, sensors=sensors)
    h = Harness()
    try:
        odom = h.collect(Odometry, 'odom')
        path = config_dir / 'model_car_realistic.yaml'
        fast = ('-p', 'initial_speed:=4.0')
        h.start('simulator', '-p', 'publish_clock:=true', '-p', 'real_time_factor:=0.0',
                '-p', 'end_time_s:=4.5', *fast, params=path)
        for exe in ('reference_model', 'controller'):
            h.start(exe, '-p', 'use_sim_time:=true', *fast, params=path)
        assert h.spin_until(lambda: odom, 60), h.log('simulator')
        h.start('driver', '-p', 'use_sim_time:=true', '-p', f'scenario:={drive}', '-p',
                'hold_s:=0.0', params=None)
        done = lambda: odom and stamp_to_seconds(odom[-1][1].header.stamp) >= 4.5 - 1e-9  # noqa
        assert h.spin_until(done, 120), h.log('simulator')
    finally:
        h.close()
    last = odom[-1][1]
    # the nodes are the offline loop on sensors, bit for bit ...
    assert last.pose.pose.position.y == sensed[-1, Y]
    # ... which ends where the car on the truth does
    assert abs(math.degrees(yaw_of(last.pose.pose.orientation) - truth[-1, YAW])) < 2.0
    assert abs(last.pose.pose.position.y - truth[-1, Y]) < 0.3


def _unknown_road(params, sensors, road: str, end_s: float = 8.0):
    """cmd_vel 2 m/s + 0.6 rad/s; at 3 s the car's road becomes ``road``, nobody is told."""
    from fourwd_sim.core.loop.figure1 import Figure1Loop, LoopCar
    from fourwd_sim.core.loop.reference_loop import Target
    from fourwd_sim.core.loop.sensors import car_sensors
    from fourwd_sim.core.loop.stepping import SteppingSession
    from fourwd_sim.core.model.vehicle import speed_and_side_slip, VX, VY, YAW_RATE

    session = SteppingSession(params, 1e-3, 0.0, 0.5)
    car = LoopCar(params, ControllerConfig(), 0, 0.0, 0.01, 0.5, 2.0, 20.0, 100.0, 0.3,
                  sensors=sensors is not None)
    pipeline = None if sensors is None else car_sensors(params, sensors, 0, 1, 1, 0.01)
    loop = Figure1Loop(session, [car], 0.01)
    r, beta = [], []
    for k in range(int(round(end_s / 0.01))):
        t = loop.t
        if k == 300:
            session.set_params(replace(params, tyre=surface(road)))
        car.runner.demand_target(t, Target(2.0, yaw_rate_rad_s=0.6))
        sample = car.reference(t, False)
        if pipeline is None:
            car.close(session, sample, t)
        else:
            car.close_on_sensors(session, sample, t, pipeline.sample(session, 0, t, t))
        x = session.state(0)
        r.append(x[YAW_RATE])
        beta.append(speed_and_side_slip(x[VX], x[VY])[1])
        loop.advance()
    return np.array(r), np.array(beta)


@pytest.mark.parametrize('road', ['wet_asphalt', 'snow', 'ice'])
def test_a_road_the_controller_does_not_know_gives_no_oscillation(realistic, road) -> None:
    # on ice the turn asked (1.2 m/s^2) is impossible (about 0.49 there): the yaw rate swung
    # between -0.19 and 0.59 rad/s for as long as watched, the friction estimate cycling
    # into the limit and out; now it holds what the road gives
    params, sensors = realistic
    limit = ControllerConfig().max_side_slip
    for feed in (None, sensors):
        r, beta = _unknown_road(params, feed, road)
        settled = r[500:]                                   # from 2 s after the switch
        swing = max(np.ptp(settled[i:i + 100]) for i in range(len(settled) - 100))
        assert swing < 0.05, (road, feed is not None, swing)
        assert np.max(np.abs(beta[300:])) < limit, (road, feed is not None)
        assert 0.1 < r[-1] < 0.65                           # it still turns


@pytest.mark.ros
def test_ice_under_the_simulator_alone_over_dds(config_dir) -> None:
    """The README's run-time surface change, on the simulator only, the car on sensors."""
    import time

    from geometry_msgs.msg import TwistStamped
    from nav_msgs.msg import Odometry
    from ros_harness import Harness
    from std_msgs.msg import Float64MultiArray

    h = Harness()
    try:
        odom = h.collect(Odometry, 'odom')
        torques = h.collect(Float64MultiArray, 'cmd/wheel_torques')
        path = config_dir / 'model_car_realistic.yaml'
        # already at 2 m/s: what is tested is the surface change (the start from rest on
        # sensors on the wall clock: test_a_start_from_rest_on_sensors_on_the_wall_clock)
        for exe in ('simulator', 'reference_model', 'controller'):
            h.start(exe, *(('-p', 'initial_speed:=2.0') if exe != 'controller' else ()),
                    params=path)
        pub = h.publisher(TwistStamped, 'cmd_vel')
        h.wait_for_subscribers(pub)
        assert h.spin_until(lambda: odom, 30)

        def drive(seconds: float, until=lambda: False) -> None:
            t0 = time.monotonic()
            while time.monotonic() - t0 < seconds and not until():
                m = TwistStamped()
                m.header.stamp = h.node.get_clock().now().to_msg()
                m.twist.linear.x, m.twist.angular.z = 2.0, 0.6
                pub.publish(m)
                h.spin_for(0.05)

        # in the corner, steady, on dry before the switch: on the wall clock two new
        # processes can take one 3 s DDS announcement period to discover each other, the
        # controller sends no torque without its reference, and the car coasted that long
        def steady() -> bool:
            now = time.monotonic()
            last = [m.twist.twist for t, m in odom if t > now - 1.0]
            r = [w.angular.z for w in last]
            return any(np.any(m.data) for _, m in torques) and len(last) > 50 and \
                abs(np.mean(r) - 0.6) < 0.05 and np.ptp(r) < 0.02 and \
                abs(math.hypot(last[-1].linear.x, last[-1].linear.y) - 2.0) < 0.1
        drive(60.0, until=steady)
        assert steady(), h.log('controller')
        assert [r.successful for r in h.set_params('simulator', **{'tyre.surface': 'ice'})] \
            == [True]
        switched = time.monotonic()
        drive(5.0)
    finally:
        h.close()
    late = [(t, m.twist.twist.angular.z, math.atan2(m.twist.twist.linear.y,
                                                    m.twist.twist.linear.x))
            for t, m in odom if t > switched + 2.0]
    t = np.array([q[0] for q in late])
    r = np.array([q[1] for q in late])
    swing = max(np.ptp(r[(t >= a) & (t < a + 1.0)]) for a in t[t < t[-1] - 1.0])
    assert swing < 0.05, swing
    assert max(abs(q[2]) for q in late) < ControllerConfig().max_side_slip


@pytest.mark.parametrize('road', ['dry_asphalt', 'wet_asphalt'])
def test_torque_only_cornering_reaches_most_of_what_limits_says_the_car_can(realistic,
                                                                            road) -> None:
    # the reference was capped at 0.7 of a linear estimate: 0.356 rad/s at 3 m/s on dry
    # where limits' max_torque_only_yaw_rate is 0.876; a linear feed-forward then drove
    # the car past the fold, and a braking wheel's slip read the road as ice
    from fourwd_sim.analysis.limits import compute_limits

    params, _ = realistic
    p = replace(params, tyre=surface(road),
                reference=replace(params.reference, steering_mode='torque_only'))
    speeds = np.array([2.0, 3.0, 5.0])
    lim = compute_limits(p, p.reference.max_side_slip, speeds, show_progress=False)
    for v, r_max in zip(speeds, lim.max_torque_only_yaw_rate):
        res = run(p, Manoeuvre(8.0, float(v), step_input(0.5, 0.4), constant_input(0.0)))
        tail = res.t >= 6.0
        r, r_r = res.yaw_rate[tail], res.ref[tail, 2]
        assert np.mean(r_r) >= 0.8 * r_max, (road, v, np.mean(r_r), r_max)
        np.testing.assert_allclose(r, r_r, rtol=0.01, err_msg=f'{road} at {v} m/s')
        assert np.ptp(r) < 0.01                                   # steady, not cycling
        assert np.max(np.abs(res.steering)) == 0.0
        assert np.max(np.abs(res.beta)) < p.reference.max_side_slip
        assert res.v[-1] == pytest.approx(v, rel=0.02)


@pytest.mark.ros
def test_a_torque_only_reference_reads_the_limit_the_set_up_stored(ros, tmp_path) -> None:
    """The nonlinear limit costs a node no start-up time: the set-up stored it."""
    from geometry_msgs.msg import TwistStamped

    from fourwd_sim.core.model.jit import CACHE_DIR

    # a first arrival can lag by one 3 s DDS announcement period, so the start is judged
    # by what the node says it did, not by when its first message arrived
    ref = ros.collect(TwistStamped, 'steer/reference')
    tv = ros.collect(TwistStamped, 'tv/reference')
    ros.start('reference_model', '-r', '__ns:=/steer', key='steer')
    ros.start('reference_model', '-r', '__ns:=/tv', '-p', 'reference.steering_mode:=torque_only',
              key='tv')
    assert ros.spin_until(lambda: ref and tv, 60), ros.log('tv')
    assert ros.spin_until(lambda: 'torque-only limit map' in ros.log('tv'), 10), ros.log('tv')
    assert 'torque-only limit map read from' in ros.log('tv'), ros.log('tv')
    assert 'torque-only' not in ros.log('steer'), ros.log('steer')

    # a car the set-up never saw: computed once, said so, stored; the next start reads it
    home = {'HOME': str(tmp_path), 'NUMBA_CACHE_DIR': CACHE_DIR}
    for key in ('cold', 'warm'):
        box = ros.collect(TwistStamped, f'{key}/reference')
        ros.start('reference_model', '-r', f'__ns:=/{key}', '-p',
                  'reference.steering_mode:=torque_only', '-p', 'vehicle.mass:=2.1', key=key,
                  env=home)
        assert ros.spin_until(lambda: bool(box), 60), ros.log(key)
        ros.stop(key)
    assert re.search(r'torque-only limit map computed in [0-9.]+ s, stored in '
                     + re.escape(str(tmp_path)), ros.log('cold')), ros.log('cold')
    assert 'torque-only limit map read from ' + str(tmp_path) in ros.log('warm'), ros.log('warm')
    assert len(list(tmp_path.glob('.cache/fourwd_sim/torque_only/*.json'))) == 1


@pytest.mark.parametrize('fraction', [0.6, 0.8])
def test_side_slip_and_yaw_rate_are_tracked_better_than_with_no_controller(config_dir,
                                                                           fraction) -> None:
    # at 0.8 of the grip beta was tracked worse than open loop (0.58 against 0.38 deg
    # RMS): the linear reference asked a side slip the car cannot have there and the
    # linear feed-forward answered the lane change late and short
    p = load_params(config_dir / 'model_car.yaml')
    man = lane_change(p, fraction)
    rms = {}
    for mode in ('open', 'closed'):
        res = run(p, man, mode)
        rms[mode] = (np.sqrt(np.mean((res.beta - res.ref[:, 1]) ** 2)),
                     np.sqrt(np.mean((res.yaw_rate - res.ref[:, 2]) ** 2)))
    assert rms['closed'][0] <= 0.5 * rms['open'][0], rms
    assert rms['closed'][1] <= 0.5 * rms['open'][1], rms
    assert math.degrees(np.max(np.abs(res.ref[:, 1]))) > 1.5        # a real lane change


@pytest.mark.ros
def test_a_start_from_rest_on_sensors_on_the_wall_clock(config_dir) -> None:
    """cmd_vel from rest, realistic car on its IMU and encoders, wall clock: it drives."""
    import time

    from geometry_msgs.msg import TwistStamped
    from nav_msgs.msg import Odometry
    from ros_harness import Harness

    # the controller loaded the observer's model kernel at its first sample fast enough
    # to use it: 0.4 s without an answer while the simulator held a full-throttle command
    # (the car reached 2.6-3.8 m/s and spun)
    h = Harness()
    try:
        odom = h.collect(Odometry, 'odom')
        path = config_dir / 'model_car_realistic.yaml'
        for exe in ('simulator', 'reference_model', 'controller'):
            h.start(exe, params=path)
        pub = h.publisher(TwistStamped, 'cmd_vel')
        h.wait_for_subscribers(pub)
        assert h.spin_until(lambda: odom, 30)
        # on sensors (its start-up line can come after the simulator's first odom)
        assert h.spin_until(lambda: 'imu and wheel_encoders' in h.log('controller'), 30)

        def moving() -> list:
            return [o for _, o in odom if math.hypot(o.twist.twist.linear.x,
                                                     o.twist.twist.linear.y) > 0.05]

        def stamp(o) -> float:
            return o.header.stamp.sec + o.header.stamp.nanosec * 1e-9

        t0 = time.monotonic()      # cmd_vel until 2.6 s of driving are seen (bounded)
        while time.monotonic() - t0 < 30.0 and not (
                moving() and stamp(odom[-1][1]) - stamp(moving()[0]) > 2.6):
            m = TwistStamped()
            m.header.stamp = h.node.get_clock().now().to_msg()
            m.twist.linear.x, m.twist.angular.z = 2.0, 0.6
            pub.publish(m)
            h.spin_for(0.02)
        moving = moving()
        assert moving, 'the car never moved'
        t_start = stamp(moving[0])

        def t_of(o):
            return o.header.stamp.sec + o.header.stamp.nanosec * 1e-9 - t_start

        speeds = [math.hypot(o.twist.twist.linear.x, o.twist.twist.linear.y) for o in moving]
        assert max(speeds) < 2.0 * 1.1, max(speeds)                  # no runaway
        late = [o for o in moving if 1.5 <= t_of(o) <= 2.5]
        assert late, 'less than 2.5 s of driving seen'
        r = np.array([o.twist.twist.angular.z for o in late])
        v = np.array([math.hypot(o.twist.twist.linear.x, o.twist.twist.linear.y) for o in late])
        np.testing.assert_allclose(v, 2.0, rtol=0.05)
        np.testing.assert_allclose(r, 0.6, rtol=0.1)                 # turning, not spinning
    finally:
        h.close()
