"""Three nodes in closed loop over DDS on sim time (the faults: test_soak_faults.py)."""
from __future__ import annotations

import math
import time

from fourwd_sim.messages import stamp_to_seconds
from geometry_msgs.msg import TwistStamped
from nav_msgs.msg import Odometry
import numpy as np
import pytest

from ros_harness import PARAMS
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float64


def speed(m: Odometry) -> float:
    return math.hypot(m.twist.twist.linear.x, m.twist.twist.linear.y)


def start_sim_time_loop(ros, initial_speed: float = 0.0, params=PARAMS):
    """Three nodes on sim time in lockstep; returns (odom, clock, ref, accel, steer)."""
    odom = ros.collect(Odometry, 'odom')
    clock = ros.collect(Clock, '/clock')
    ref = ros.collect(TwistStamped, 'reference')
    ros.start('simulator', '-p', 'publish_clock:=true', '-p', 'real_time_factor:=0.0',
              '-p', f'initial_speed:={initial_speed}', params=params)
    # the probe's plain driver topics are not part of the lockstep: on a loaded machine
    # its demands can be more than 0.5 s of sim time apart, which is not what this tests
    # (the driver timeout has its own tests)
    ros.start('reference_model', '-p', 'use_sim_time:=true', '-p',
              f'initial_speed:={initial_speed}', '-p', 'driver_timeout_s:=1000.0',
              params=params)
    ros.start('controller', '-p', 'use_sim_time:=true', params=params)
    accel = ros.publisher(Float64, 'driver/acceleration')
    steer = ros.publisher(Float64, 'driver/steering')
    ros.wait_for_subscribers(accel, 1)
    ros.wait_for_subscribers(steer, 1)
    # on sim time the reference starts with the driver's first demand
    assert ros.spin_until(lambda: clock and odom and ref, 30,
                          every=lambda: (accel.publish(Float64(data=0.0)),
                                         steer.publish(Float64(data=0.0))))
    return odom, clock, ref, accel, steer


@pytest.mark.ros
def test_sim_time_three_node_loop(ros) -> None:
    """/clock from the simulator; the others on use_sim_time; the car follows r_r."""
    odom, clock, ref, accel, steer = start_sim_time_loop(ros)

    def sim_now() -> float:
        return stamp_to_seconds(clock[-1][1].clock)

    # Lockstep runs as fast as the loop allows, so a wall-clock driver cannot
    # time phases in sim time; the phases follow what the reference shows.
    phase = {'name': 'accelerate', 'steer_t': math.inf, 'next': 0.0}

    def feed() -> None:
        now = time.monotonic()
        if now < phase['next']:
            return
        phase['next'] = now + 0.01          # a 100 Hz driver
        v_r = ref[-1][1].twist.linear.x
        if phase['name'] == 'accelerate' and v_r >= 3.0:
            phase['name'] = 'steer'
            phase['steer_t'] = sim_now()
        accel.publish(Float64(data=2.0 if phase['name'] == 'accelerate' else 0.0))
        steer.publish(Float64(data=0.1 if phase['name'] == 'steer' else 0.0))

    wall0 = time.monotonic()
    assert ros.spin_until(lambda: sim_now() - phase['steer_t'] > 4.0, 120, every=feed)
    print(f'sim-time loop: accelerated and turned in {time.monotonic() - wall0:.2f} s wall')
    # stamps follow /clock, 10 ms apart
    st = np.array([stamp_to_seconds(m.header.stamp) for _, m in odom[-100:]])
    np.testing.assert_allclose(np.diff(st), 0.01, atol=1e-6)
    last = odom[-1][1]
    r_r = ref[-1][1].twist.angular.z
    assert speed(last) > 2.0
    assert r_r > 0.3
    assert last.twist.twist.angular.z == pytest.approx(r_r, rel=0.1)


@pytest.mark.ros
def test_sim_time_loop_meets_step_steer_metric_within_twice_tolerance(ros) -> None:
    """Metric 1 (step steer 0.1 rad at 3 m/s) over DDS: yaw RMS <= 10 %, |beta err| <= 1 deg."""
    odom, clock, ref, accel, steer = start_sim_time_loop(ros, initial_speed=3.0)
    now = lambda: stamp_to_seconds(clock[-1][1].clock)  # noqa: E731
    t_step = now() + 1.0

    def feed() -> None:
        accel.publish(Float64(data=0.0))
        steer.publish(Float64(data=0.1 if now() >= t_step else 0.0))

    def turning() -> float | None:      # the stamp the reference took the step at
        on = next((m for _, m in ref if m.twist.angular.z > 1e-3), None)
        return None if on is None else stamp_to_seconds(on.header.stamp)

    # lockstep does not wait for the probe's plain topics: a starved probe's step comes
    # late (on a loaded machine after the 3 s of sim time this waited for): measured from
    # when the reference took it
    assert ros.spin_until(lambda: turning() is not None and now() > turning() + 3.0, 120,
                          every=feed)
    t_step = turning()
    refs = {stamp_to_seconds(m.header.stamp): m.twist for _, m in ref}
    rows = []
    for _, m in odom:
        t = stamp_to_seconds(m.header.stamp)
        key = min(refs, key=lambda s: abs(s - t))
        if t < t_step + 0.5 or abs(key - t) > 0.011:
            continue
        r_tw = refs[key]
        tw = m.twist.twist
        rows.append((tw.angular.z, r_tw.angular.z, math.atan2(tw.linear.y, tw.linear.x),
                     math.atan2(r_tw.linear.y, r_tw.linear.x)))
    a = np.array(rows)
    assert a.shape[0] > 200
    r_ss = a[-1, 1]
    assert r_ss > 0.5
    yaw_rms_pct = 100 * np.sqrt(np.mean((a[:, 0] - a[:, 1]) ** 2)) / r_ss
    beta_err = np.degrees(np.max(np.abs(a[:, 2] - a[:, 3])))
    print(f'DDS sim-time step steer: yaw RMS {yaw_rms_pct:.2f} %, '
          f'max |beta err| {beta_err:.3f} deg')
    assert yaw_rms_pct <= 10.0 and beta_err <= 1.0


def test_every_controller_gain_is_a_node_parameter() -> None:
    """A ControllerConfig field that the node does not declare could not be tuned over ROS."""
    from dataclasses import fields

    from fourwd_sim.params.controller_gains import ControllerConfig
    from fourwd_sim.params.node_settings import NODE_SPECS

    declared = {s.key for s in NODE_SPECS['controller']}
    # control_period_s is 1 / control_rate_hz
    missing = {f'controller.{f.name}' for f in fields(ControllerConfig)} - declared - {
        'controller.control_period_s'}
    assert not missing, missing
    assert {'reference.steering_mode', 'control_rate_hz'} <= declared


@pytest.mark.ros
def test_the_realistic_car_on_sensors_tracks_over_dds(ros) -> None:
    """
    The realistic car (servo, motors, load transfer), its controller on IMU and encoders.

    config/model_car_realistic.yaml sets feedback: sensors; the controller never reads the
    simulator's ground truth.
    """
    from pathlib import Path

    from fourwd_sim.params.files import load_params

    realistic = Path(__file__).resolve().parent.parent / 'config' / 'model_car_realistic.yaml'
    odom, clock, ref, accel, steer = start_sim_time_loop(ros, 3.0, realistic)
    now = lambda: stamp_to_seconds(clock[-1][1].clock)  # noqa: E731
    t_step = now() + 1.0

    def feed() -> None:
        accel.publish(Float64(data=0.0))
        steer.publish(Float64(data=0.1 if now() >= t_step else 0.0))

    assert ros.spin_until(lambda: now() > t_step + 3.0, 180, every=feed)
    # the controller listens to the sensors, not to the truth (once this probe has
    # discovered its endpoints: the loop runs without the probe knowing the controller)

    def subscribers(topic: str) -> set:
        return {i.node_name for i in ros.node.get_subscriptions_info_by_topic(topic)}
    assert ros.spin_until(lambda: 'controller' in subscribers('/imu'), 30), subscribers('/imu')
    assert 'controller' in subscribers('/wheel_encoders')
    assert 'controller' not in subscribers('/odom')
    assert ros.spin_until(lambda: 'feedback from imu and wheel_encoders'
                          in ros.log('controller'), 10.0)
    refs = {round(stamp_to_seconds(m.header.stamp), 3): m.twist for _, m in ref}
    err = []
    for _, m in odom:
        t = round(stamp_to_seconds(m.header.stamp), 3)
        if t >= t_step + 1.0 and t in refs:
            err.append(m.twist.twist.angular.z - refs[t].angular.z)
    r_ss = refs[max(refs)].angular.z
    assert len(err) > 150 and r_ss > 0.5
    yaw_rms_pct = 100 * float(np.sqrt(np.mean(np.square(err)))) / r_ss
    print(f'DDS realistic car on sensors: yaw RMS {yaw_rms_pct:.2f} % of r_ss {r_ss:.3f}')
    assert yaw_rms_pct <= 10.0
    assert load_params(realistic).steering_servo.time_constant > 0.0      # it was realistic
