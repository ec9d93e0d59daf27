"""
What the ROS loop promises, as a user runs it: nodes as processes, real DDS, own domain each.

Driver timeout, a stalled simulator, lockstep determinism in any start order
and under load, several cars on one clock, the controller at full rate,
run-time parameters, loop resets, throttled warnings.
"""
from __future__ import annotations

import math
from pathlib import Path
import signal
import subprocess
import sys
import time

from fourwd_sim.messages import stamp_to_seconds
from geometry_msgs.msg import TwistStamped, Vector3Stamped
from nav_msgs.msg import Odometry
import numpy as np
import pytest
from ros_harness import Harness, PARAMS, window_s
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float64, Float64MultiArray

pytestmark = pytest.mark.ros

LOCKSTEP = ('-p', 'publish_clock:=true', '-p', 'real_time_factor:=0.0')
SIM_TIME = ('-p', 'use_sim_time:=true')


def t_of(m) -> float:
    return stamp_to_seconds(m.header.stamp)


def speed(m: Odometry) -> float:
    return math.hypot(m.twist.twist.linear.x, m.twist.twist.linear.y)


def ref_speed(m: TwistStamped) -> float:
    return math.hypot(m.twist.linear.x, m.twist.linear.y)


def script(tmp_path: Path, body: str, name: str = 'drive.yaml') -> Path:
    path = tmp_path / name
    path.write_text(body)
    return path


#: accelerate, cruise, step steer: the determinism and reset runs
DRIVE = ('inputs:\n  - {t: 0.0, steering: 0.0, acceleration: 1.5}\n'
         '  - {t: 1.5, acceleration: 0.0}\n  - {t: 2.0, steering: 0.12}\n')


# -- 1. driver timeout ------------------------------------------------------------------
def test_a_dead_driver_brakes_the_reference_and_the_controller_has_no_driver_input(ros) -> None:
    ref = ros.collect(TwistStamped, 'reference')
    ros.start('reference_model')
    ros.start('controller')
    accel = ros.publisher(Float64, 'driver/acceleration')
    ros.wait_for_subscribers(accel, 1)
    assert ros.spin_until(lambda: ref, 30)
    # feed-forward comes from the reference alone: only the reference model listens
    ros.spin_for(1.0)
    assert ros.node.count_subscribers('/driver/acceleration') == 1
    assert ros.node.count_subscribers('/driver/steering') == 1
    t_end = time.monotonic() + 1.0
    while time.monotonic() < t_end:            # a driver: 2 m/s^2 for 1 s, then it dies
        accel.publish(Float64(data=2.0))
        ros.spin_for(0.02)
    n = len(ref)
    assert ros.spin_until(lambda: len(ref) > n + 350, 30)   # 3.5 s more
    v = np.array([ref_speed(m) for _, m in ref[n:]])
    t = np.array([t_of(m) for _, m in ref[n:]])
    v_peak = v.max()
    assert 2.4 < v_peak < 3.3, v_peak          # held for driver_timeout_s, then it brakes
    down = (v < v_peak - 0.2) & (v > 0.2) & (np.arange(len(v)) > np.argmax(v))
    slope = np.polyfit(t[down], v[down], 1)[0]
    assert slope == pytest.approx(-2.0, rel=0.05)           # driver_timeout_deceleration
    assert v[-1] == 0.0 and np.all(v[-50:] == 0.0)          # at standstill, it stays
    log = ros.log('reference_model')
    assert log.count('braking to standstill') == 1, log
    accel.publish(Float64(data=1.0))                          # a fresh demand: it drives again
    assert ros.spin_until(lambda: ref_speed(ref[-1][1]) > 0.05, 10)
    assert ros.spin_until(lambda: 'driver demands again' in ros.log('reference_model'), 5)


# -- 2. a stalled simulator --------------------------------------------------------------
def test_after_a_sigstop_the_held_torque_acts_only_until_the_command_timeout(ros) -> None:
    from sensor_msgs.msg import JointState

    odom = ros.collect(Odometry, 'odom')
    joints = ros.collect(JointState, 'joint_states')
    # wall clock, command_timeout_s 0.5; no rolling resistance: the speed holds once coasting
    sim = ros.start('simulator', '-p', 'vehicle.rolling_resistance:=0.0')
    assert ros.spin_until(lambda: odom, 30)
    tq = ros.publisher(Float64MultiArray, 'cmd/wheel_torques')
    ros.wait_for_subscribers(tq)
    n = len(joints)
    tq.publish(Float64MultiArray(data=[0.05] * 4))       # one command, then silence
    assert ros.spin_until(lambda: any(m.effort[0] == 0.05 for _, m in joints[n:]), 10)
    sim.send_signal(signal.SIGSTOP)                       # stalled while the torque is held
    time.sleep(3.0)                            # the stall itself (not a wait for a result)
    sim.send_signal(signal.SIGCONT)
    n = len(odom)
    assert ros.spin_until(lambda: len(odom) > n + 100, 20)
    v = speed(odom[-1][1])
    # 4 x 0.05 N m / 0.05 m on 3.5 kg: 1.14 m/s^2 for the 0.5 s timeout -> ~0.57 m/s;
    # the whole 3 s stall with torque would be > 3 m/s
    assert 0.45 < v < 0.8, v


# -- 3. deterministic lockstep -------------------------------------------------------------
def _lockstep_run(tmp_path: Path, order: tuple[str, ...], load: bool = False) -> np.ndarray:
    """Four nodes in lockstep, started in ``order``; the odometry of the whole run."""
    drive = script(tmp_path, DRIVE)
    h = Harness()
    burner = None
    try:
        if load:   # a busy process competing for the two cores
            burner = subprocess.Popen([sys.executable, '-c', 'while True: pass'])
        odom = h.collect(Odometry, 'odom')
        args = {'simulator': LOCKSTEP, 'reference_model': SIM_TIME, 'controller': SIM_TIME,
                'driver': SIM_TIME + ('-p', f'scenario:={drive}', '-p', 'hold_s:=0.5')}
        for exe in order:
            h.start(exe, *args[exe], params=None if exe == 'driver' else PARAMS)
            if exe == 'simulator':
                # the probe sees the run from t = 0: the simulator re-announces its
                # state until the loop is complete (this only times the next start)
                assert h.spin_until(lambda: odom, 30), h.log('simulator')
        assert h.spin_until(lambda: h.procs['driver'].poll() is not None, 120), h.log('driver')
        assert h.procs['driver'].returncode == 0, h.log('driver')
        # the run ends 0.5 s of sim time after the driver: its last input plus the hold
        assert h.spin_until(lambda: odom and t_of(odom[-1][1]) >= 2.5 - 1e-9, 30)
        seen: dict[float, tuple] = {}
        for _, m in odom:
            tw, p = m.twist.twist, m.pose.pose
            seen.setdefault(t_of(m), (t_of(m), p.position.x, p.position.y, p.orientation.z,
                                      tw.linear.x, tw.linear.y, tw.angular.z))
        return np.array([seen[t] for t in sorted(seen) if t <= 2.5 + 1e-9])
    finally:
        if burner is not None:
            burner.kill()
            burner.wait()
        h.close()


def test_lockstep_with_driver_is_bit_identical_in_any_start_order_and_under_load(tmp_path) -> None:
    a = _lockstep_run(tmp_path, ('simulator', 'reference_model', 'controller', 'driver'))
    b = _lockstep_run(tmp_path, ('driver', 'controller', 'simulator', 'reference_model'),
                      load=True)
    c = _lockstep_run(tmp_path, ('controller', 'driver', 'simulator', 'reference_model'))
    assert a.shape == (251, 7), a.shape                     # 0 .. 2.5 s, every 10 ms, from 0
    np.testing.assert_allclose(np.diff(a[:, 0]), 0.01, atol=1e-9)
    assert np.array_equal(a, b) and np.array_equal(a, c)    # bitwise
    v = np.hypot(a[:, 4], a[:, 5])
    assert v[150] > 1.8 and a[-1, 6] > 0.3                  # it accelerated, then turned


REALISTIC = PARAMS.parent / 'model_car_realistic.yaml'


def _sensor_lockstep(tmp_path: Path, order: tuple[str, ...], params: Path = REALISTIC,
                     sim: tuple[str, ...] = (), ctl: tuple[str, ...] = ()) -> np.ndarray:
    """Run the four nodes in lockstep, the controller on the IMU and encoders, to 5 s."""
    drive = script(tmp_path, DRIVE)
    h = Harness()
    try:
        odom = h.collect(Odometry, 'odom')
        args = {'simulator': LOCKSTEP + ('-p', 'end_time_s:=5.0') + sim,
                'reference_model': SIM_TIME, 'controller': SIM_TIME + ctl,
                'driver': SIM_TIME + ('-p', f'scenario:={drive}', '-p', 'hold_s:=3.0')}
        for exe in order:
            h.start(exe, *args[exe], params=None if exe == 'driver' else params)
            if exe == 'simulator':
                assert h.spin_until(lambda: odom, 30), h.log('simulator')
        reached = h.spin_until(lambda: odom and t_of(odom[-1][1]) >= 5.0 - 1e-9, 120)
        assert reached, (f'stopped at t = {t_of(odom[-1][1]) if odom else None}: '
                         + h.log('simulator')[-600:])
        # it waited for the others only at the start, never once the loop ran
        waits = [ln for ln in h.log('simulator').splitlines() if 'waiting for' in ln]
        assert all('t = 0.000 s' in ln for ln in waits), waits
        seen: dict[float, tuple] = {}
        for _, m in odom:
            tw, p = m.twist.twist, m.pose.pose
            seen.setdefault(t_of(m), (t_of(m), p.position.x, p.position.y, p.orientation.z,
                                      tw.linear.x, tw.linear.y, tw.angular.z))
        return np.array([seen[t] for t in sorted(seen)])
    finally:
        h.close()


def test_lockstep_on_sensors_runs_in_any_start_order_bit_for_bit(tmp_path) -> None:
    # the realistic car: IMU at 100 Hz behind 5 ms, encoders at 100 Hz, noise, bias walk;
    # its controller answers each IMU sample, the simulator steps the states without one
    first = _sensor_lockstep(tmp_path, ('simulator', 'reference_model', 'controller', 'driver'))
    # the simulator after the loop's nodes (the driver after it, so that this probe is
    # matched before the loop can run)
    last = _sensor_lockstep(tmp_path, ('reference_model', 'controller', 'simulator', 'driver'))
    driver = _sensor_lockstep(tmp_path, ('driver', 'controller', 'simulator', 'reference_model'))
    assert first.shape == (501, 7), first.shape
    assert np.array_equal(first, last) and np.array_equal(first, driver)
    v = np.hypot(first[:, 4], first[:, 5])
    assert v[150] > 1.8 and first[-1, 6] > 0.3             # it accelerated, then turned


def test_lockstep_on_sensors_without_a_dead_time_runs_too(tmp_path) -> None:
    # the default car with its sensors switched on: the IMU sample of a state comes with it
    got = _sensor_lockstep(tmp_path, ('driver', 'simulator', 'controller', 'reference_model'),
                           PARAMS, ('-p', 'sensors.imu.rate_hz:=100.0', '-p',
                                    'sensors.encoder.rate_hz:=100.0'),
                           ('-p', 'feedback:=sensors'))
    assert got.shape == (501, 7)
    assert np.hypot(got[150, 4], got[150, 5]) > 1.8 and got[-1, 6] > 0.3


def test_a_controller_matched_late_gets_the_references_sent_before_it(ros) -> None:
    # discovery between two new processes can take one 3 s announcement period: a
    # controller matched after the reference model's first lockstep samples went out never
    # had them, and answered its first state with a later reference
    from builtin_interfaces.msg import Time
    from sensor_msgs.msg import JointState

    ref = ros.collect(TwistStamped, 'reference')
    ros.start('reference_model', *SIM_TIME, '-p', 'initial_speed:=1.0')
    ros.wait_for_publishers('reference')
    clock, accel = ros.publisher(Clock, '/clock'), ros.publisher(Float64, 'driver/acceleration')
    stamps = lambda box: {t_of(m) for _, m in box}          # noqa: E731
    for k in (0, 1):
        # until the reference model has the tick (its two /clock readers may match apart)
        tick = Clock(clock=Time(nanosec=10_000_000 * k))
        for _ in range(60):
            accel.publish(Float64(data=1.0))
            clock.publish(tick)
            if ros.spin_until(lambda: 0.01 * k in stamps(ref), 0.5):
                break
        assert 0.01 * k in stamps(ref), ros.log('reference_model')
    v0, v1 = (next(m.twist.linear.x for _, m in ref if t_of(m) == t) for t in (0.0, 0.01))
    assert v1 - v0 == pytest.approx(0.01, rel=1e-9)   # the two references differ

    err = ros.collect(Vector3Stamped, 'tracking_error')
    ros.start('controller', *SIM_TIME)
    ros.wait_for_publishers('tracking_error')
    odom, joints = ros.publisher(Odometry, 'odom'), ros.publisher(JointState, 'joint_states')
    js = JointState(velocity=[1.0 / 0.05] * 4)
    state = Odometry()
    state.twist.twist.linear.x = v0
    for _ in range(60):                               # the same state of t = 0 until answered
        joints.publish(js)
        odom.publish(state)
        if ros.spin_until(lambda: bool(err), 0.5):
            break
    assert err, ros.log('controller')
    (_, e), = err
    assert t_of(e) == 0.0
    assert e.vector.x == 0.0           # the state of t = 0 with the reference of t = 0


def _accelerating_lockstep(ros, tmp_path: Path, pace: tuple[str, ...] = LOCKSTEP
                           ) -> tuple[list, list]:
    odom = ros.collect(Odometry, 'odom')
    ref = ros.collect(TwistStamped, 'reference')
    drive = script(tmp_path, 'inputs:\n  - {t: 0.0, acceleration: 1.0}\n  - {t: 20.0}\n')
    ros.start('simulator', *pace)
    ros.start('reference_model', *SIM_TIME)
    ros.start('controller', *SIM_TIME)
    assert ros.spin_until(lambda: odom, 30)
    # the probe's reference subscription is matched before the run starts (under load
    # it can match well after odom's, and the test reads both)
    ros.wait_for_publishers('odom', 'reference')
    ros.start('driver', *SIM_TIME, '-p', f'scenario:={drive}', params=None)
    assert ros.spin_until(lambda: speed(odom[-1][1]) >= 1.0, 60), ros.log('simulator')
    return odom, ref


def test_lockstep_waits_for_a_restarted_controller_and_resumes(ros, tmp_path) -> None:
    torques = ros.collect(Float64MultiArray, 'cmd/wheel_torques')
    odom, _ = _accelerating_lockstep(ros, tmp_path)     # stopped at once at 1 m/s: no wait
    step_s = float(np.median(np.diff([t for t, _ in odom[-50:]])))   # wall time per step
    assert ros.stop('controller') == 0                      # SIGINT: a clean stop
    ros.spin_for(1.0)
    t_stop = t_of(odom[-1][1])
    assert speed(odom[-1][1]) < 1.5                          # lockstep waits for it
    v_stop = speed(odom[-1][1])
    assert ros.node.count_publishers('/cmd/wheel_torques') == 0
    restarted = time.monotonic()
    ros.start('controller', *SIM_TIME, key='controller_again')
    assert ros.spin_until(lambda: t_of(odom[-1][1]) >= t_stop + 1.0, 60), ros.log('simulator')
    # the new controller's first command ends the wait (no timer, no poll): the loop steps
    # on within a few of its own steps (a ratio: a loaded machine slows both)
    # (this probe can be matched with the new publisher after the simulator is: then its
    # first command here is late, never early)
    assert ros.spin_until(lambda: any(t > restarted for t, _ in torques), 30)
    answered = next(t for t, _ in torques if t > restarted)
    resumed = next(t for t, m in odom if t_of(m) > t_stop + 1e-9)
    assert resumed - answered < 50 * step_s, (resumed - answered, step_s)
    after = [m for _, m in odom if t_stop < t_of(m) <= t_stop + 1.0]
    assert t_of(after[0]) == pytest.approx(t_stop + 0.01, abs=1e-9)   # no step skipped
    # where it was: the speed keeps rising at the demanded 1 m/s^2
    assert speed(after[-1]) == pytest.approx(v_stop + 1.0, abs=0.15)
    # the state waited on was announced again: its stamp twice, the rest once
    # (to the ns: 1.22 + 0.5 is not the double a stamp of 1.72 s gives)
    stamps = [round(t_of(m), 9) for _, m in odom]
    assert stamps.count(round(t_stop, 9)) >= 2 and stamps.count(round(t_stop + 0.5, 9)) == 1


def test_a_restarted_reference_model_takes_over_at_the_cars_speed(ros, tmp_path) -> None:
    # without its reference the controller coasts (reference_timeout_s) and the loop goes
    # on: paced at real time, so that the car still rolls when the new one is there
    odom, ref = _accelerating_lockstep(ros, tmp_path, ('-p', 'publish_clock:=true', '-p',
                                                       'real_time_factor:=1.0'))
    assert ros.stop('reference_model') == 0
    assert ros.spin_until(lambda: ros.node.count_publishers('/reference') == 0, 30)
    t_restart = t_of(odom[-1][1])
    ros.start('reference_model', *SIM_TIME, key='reference_again')

    def new() -> list:    # what the old node sent as it stopped can arrive after this
        return [m for _, m in ref if t_of(m) > t_restart + 1e-9]
    assert ros.spin_until(lambda: len(new()) > 50, 60), ros.log('reference_again')
    first = new()[0]
    car = next(m for _, m in odom if t_of(m) == pytest.approx(t_of(first), abs=1e-9))
    # it was moving (coasting from 1 m/s at about 0.14 m/s^2 while the node starts) ...
    assert speed(car) > 0.2
    # ... and the reference starts at its speed (the first odom it got), not from 0
    assert ref_speed(first) == pytest.approx(speed(car), abs=0.03)
    assert ref_speed(ref[-1][1]) > ref_speed(first) + 0.3    # and follows the driver on


def test_a_start_from_standstill_overshoots_little_whatever_ran_before(ros) -> None:
    # on the wall clock, cmd_vel 2 m/s + 0.6 rad/s, silence (the driver timeout brakes to
    # rest), the same again: the stabiliser took the crawl round the corner (kinematic
    # beta ~10 deg at 0.6 m/s) for a slide and withheld drive while the speed integral
    # wound up: 21-24 % overshoot in 2 of 3 such starts
    odom = ros.collect(Odometry, 'odom')
    for exe in ('simulator', 'reference_model', 'controller'):
        ros.start(exe)
    pub = ros.publisher(TwistStamped, 'cmd_vel')
    ros.wait_for_subscribers(pub)
    assert ros.spin_until(lambda: odom, 30)
    peaks = []
    for _ in range(3):
        t0 = time.monotonic()
        while time.monotonic() - t0 < 4.0:
            m = TwistStamped()
            m.header.stamp = ros.node.get_clock().now().to_msg()
            m.twist.linear.x, m.twist.angular.z = 2.0, 0.6
            pub.publish(m)
            ros.spin_for(0.05)
        peaks.append(max(speed(m) for t, m in odom if t >= t0))
        assert ros.spin_until(lambda: speed(odom[-1][1]) < 1e-3, 10)     # braked to rest
        ros.spin_for(0.5)
    assert all(p < 2.0 * 1.05 for p in peaks), peaks
    assert all(p > 1.9 for p in peaks), peaks                           # it got there


def test_a_killed_driver_is_gone_within_its_lease_and_the_reference_brakes(ros,
                                                                           tmp_path) -> None:
    # SIGKILL leaves the driver in the graph until the DDS lease (20 s) runs out: lockstep
    # waited that long for its next demand; its 1 s liveliness lease now says it is gone
    odom, ref = _accelerating_lockstep(ros, tmp_path)
    # the stamp before the kill: the log line below reaches its file late, by when the
    # loop may have braked to rest already
    t_last = t_of(odom[-1][1])
    ros.procs['driver'].send_signal(signal.SIGKILL)
    killed = time.monotonic()
    assert ros.spin_until(lambda: 'the driver on /driver/input is gone' in
                          ros.log('reference_model'), 15), ros.log('reference_model')
    # both topics past the window: on a loaded machine the probe takes one topic's
    # queue ahead of the other's
    assert ros.spin_until(lambda: t_of(odom[-1][1]) >= t_last + 2.0 and bool(ref) and
                          t_of(ref[-1][1]) >= t_last + 1.0, 30), (
        t_last, t_of(odom[-1][1]), t_of(ref[-1][1]) if ref else None, ros.log('reference_model'))
    assert time.monotonic() - killed < 10.0          # the lease, not the 20 s DDS lease
    v = [(t_of(m), ref_speed(m)) for _, m in ref if t_of(m) > t_last]
    peak = max(v, key=lambda q: q[1])
    after = [q for q in v if peak[0] + 0.2 <= q[0] <= peak[0] + 0.5]
    slope = np.polyfit([q[0] for q in after], [q[1] for q in after], 1)[0]
    assert slope == pytest.approx(-2.0, rel=0.05), (t_last, v[::10])   # the timeout's braking


def test_lockstep_runs_with_only_a_users_command_source(ros) -> None:
    """No reference model, no driver: a probe answering each state drives the lockstep."""
    odom = ros.collect(Odometry, 'odom')
    ros.start('simulator', *LOCKSTEP)
    tq = ros.publisher(Float64MultiArray, 'cmd/wheel_torques')
    ros.wait_for_subscribers(tq)
    assert ros.spin_until(lambda: odom, 30)
    answered = set()

    def answer() -> None:
        t = t_of(odom[-1][1])
        if t not in answered:
            answered.add(t)
            tq.publish(Float64MultiArray(data=[0.1] * 4))

    assert ros.spin_until(lambda: t_of(odom[-1][1]) >= 1.0, 60, every=answer)
    stamps = sorted({t_of(m) for _, m in odom})
    np.testing.assert_allclose(np.diff(stamps), 0.01, atol=1e-9)
    assert speed(odom[-1][1]) > 0.5
    # the source stops answering: lockstep waits (time stands still)
    ros.spin_for(1.0)
    t_stop = t_of(odom[-1][1])
    ros.spin_for(1.0)
    assert t_of(odom[-1][1]) == t_stop


# -- 4. several cars, one clock ----------------------------------------------------------
def test_two_cars_on_one_clock_and_an_undriven_car_stays_at_rest(ros, tmp_path) -> None:
    drive = script(tmp_path, 'inputs:\n  - {t: 0.0, acceleration: 1.0}\n  - {t: 1.0, '
                             'acceleration: 0.0, steering: 0.1}\n')
    clock = ros.collect(Clock, '/clock')
    o1 = ros.collect(Odometry, 'car1/odom')
    o2 = ros.collect(Odometry, 'car2/odom')
    ros.start('simulator', *LOCKSTEP, '-p', 'cars:=[car1, car2]')
    ns = ('-r', '__ns:=/car1')
    ros.start('reference_model', *SIM_TIME, *ns, key='ref1')
    ros.start('controller', *SIM_TIME, *ns, key='ctrl1')
    assert ros.spin_until(lambda: o1 and o2, 30)
    ros.wait_for_publishers('/clock', 'car1/odom', 'car2/odom')
    ros.start('driver', *SIM_TIME, *ns, '-p', f'scenario:={drive}', '-p', 'hold_s:=1.0',
              params=None)
    assert ros.spin_until(lambda: ros.procs['driver'].poll() is not None, 120), ros.log('driver')
    assert ros.spin_until(lambda: t_of(o1[-1][1]) >= 2.0 - 1e-9, 30)
    t = np.array([stamp_to_seconds(m.clock) for _, m in clock])
    assert np.all(np.diff(t) >= 0.0), 'clock jumped back'
    assert t[-1] >= 2.0
    # at the end of the script (the loop runs on after the driver left: its timeout slows
    # the reference down, so the newest state depends on how fast this machine is)
    first = o1[0][1]
    last = next(m for _, m in o1 if t_of(m) >= 2.0 - 1e-9)
    assert (first.header.frame_id, first.child_frame_id) == ('car1/odom', 'car1/base_link')
    assert speed(last) > 0.7 and last.twist.twist.angular.z > 0.1
    # car2 nobody drives: at rest at its default pose, 1 m to the side, on the same clock
    # the loop may still be running: compare car2 at car1's stamp, not the latest of each
    assert ros.spin_until(lambda: t_of(o2[-1][1]) >= t_of(last), 30)
    same = [m for _, m in o2 if t_of(m) == t_of(last)]
    assert len(same) >= 1, 'car2 has no state at the stamp of car1'
    c2 = same[-1]
    assert speed(c2) == 0.0
    assert (c2.pose.pose.position.x, c2.pose.pose.position.y) == (0.0, 1.0)


def test_an_uncommanded_car_with_its_loop_holds_the_others_unless_told(ros, tmp_path) -> None:
    # cars [car1, car2], reference model and controller under both, a driver only for car1:
    # by default (wait_for_driver) car2's loop waits for its driver and the simulator says
    # so, naming car2; with wait_for_driver:=false car2 brakes to rest and both cars run
    drive = script(tmp_path, 'inputs:\n  - {t: 0.0, acceleration: 1.0}\n')
    o1 = ros.collect(Odometry, 'car1/odom')
    o2 = ros.collect(Odometry, 'car2/odom')
    ros.start('simulator', *LOCKSTEP, '-p', 'cars:=[car1, car2]')
    for car in ('car1', 'car2'):
        ns = ('-r', f'__ns:=/{car}')
        ros.start('reference_model', *SIM_TIME, *ns, key=f'ref_{car}')
        ros.start('controller', *SIM_TIME, *ns, key=f'ctrl_{car}')
    assert ros.spin_until(lambda: o1 and o2, 30)
    ros.start('driver', *SIM_TIME, '-r', '__ns:=/car1', '-p', f'scenario:={drive}', '-p',
              'hold_s:=30.0', params=None)
    assert ros.spin_until(lambda: 'waiting for /car2/cmd/wheel_torques' in ros.log('simulator'),
                          20), ros.log('simulator')
    assert 'wait_for_driver' in ros.log('simulator')
    assert t_of(o1[-1][1]) == 0.0                             # held at the start
    ros.stop('ref_car2')
    ros.start('reference_model', *SIM_TIME, '-r', '__ns:=/car2', '-p',
              'wait_for_driver:=false', key='ref_car2_free')
    assert ros.spin_until(lambda: t_of(o1[-1][1]) >= 2.0, 60), ros.log('simulator')
    assert speed(o1[-1][1]) > 1.0                             # car1 drives
    assert ros.spin_until(lambda: t_of(o2[-1][1]) >= 2.0, 30)
    assert speed(o2[-1][1]) < 1e-3                            # car2 stays at rest


def test_a_second_clock_and_sim_time_without_a_clock_are_refused(ros) -> None:
    pub = ros.publisher(Clock, '/clock')
    assert pub is not None
    ros.start('simulator', *LOCKSTEP, key='second')
    assert ros.procs['second'].wait(60) == 2
    lines = [ln for ln in ros.log('second').splitlines() if ln.startswith('error:')]
    assert len(lines) == 1 and f'/probe_{ros.domain_id}' in lines[0], ros.log('second')
    ros.start('simulator', *SIM_TIME, key='no_clock')
    assert ros.procs['no_clock'].wait(60) == 2
    assert 'use_sim_time: true needs publish_clock: true' in ros.log('no_clock')


# -- 5. the controller at full rate ---------------------------------------------------------
@pytest.mark.window
def test_the_controller_answers_every_odometry_message_on_the_wall_clock(ros, tmp_path) -> None:
    drive = script(tmp_path, 'inputs:\n  - {t: 0.0, acceleration: 0.3}\n'
                             '  - {t: 4.0, acceleration: 0.0, steering: 0.05}\n')
    hold_s = window_s(4.0, 18.0)        # the drive lasts 4 s + hold_s
    odom = ros.collect(Odometry, 'odom')
    err = ros.collect(Vector3Stamped, 'tracking_error')
    for exe in ('simulator', 'reference_model', 'controller'):
        ros.start(exe)
    assert ros.spin_until(lambda: odom and err, 30)
    ros.start('driver', '-p', f'scenario:={drive}', '-p', f'hold_s:={hold_s}', params=None)
    assert ros.spin_until(lambda: ros.procs['driver'].poll() is not None, 60)
    ros.spin_for(0.5)
    answered = {(m.header.stamp.sec, m.header.stamp.nanosec) for _, m in err}
    states = [(m.header.stamp.sec, m.header.stamp.nanosec) for _, m in odom]
    t = np.array([s + n * 1e-9 for s, n in states])
    # from when the controller is up (its first answer) to the end of the drive
    t_up = min(m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 for _, m in err)
    window = [s for s, tt in zip(states, t) if t_up + 0.5 <= tt <= t[-1] - 1.0]
    # about 20 s at 100 Hz in the full window (1500 of them), in proportion when shorter
    assert len(window) > 1500 * (4.0 + hold_s) / 22.0
    share = sum(s in answered for s in window) / len(window)
    print(f'controller answered {100 * share:.2f} % of {len(window)} odometry messages')
    assert share >= 0.99


# -- 6. run-time parameters ------------------------------------------------------------------
def test_real_time_factor_and_initial_speed_take_effect_at_run_time(ros) -> None:
    clock = ros.collect(Clock, '/clock')
    odom = ros.collect(Odometry, 'odom')
    ros.start('simulator', '-p', 'publish_clock:=true', '-p', 'real_time_factor:=1.0')
    assert ros.spin_until(lambda: len(clock) > 20, 30)

    def rate(seconds: float) -> float:
        """Return simulated seconds per wall second over a window."""
        w0, c0 = time.monotonic(), stamp_to_seconds(clock[-1][1].clock)
        ros.spin_for(seconds)
        return (stamp_to_seconds(clock[-1][1].clock) - c0) / (time.monotonic() - w0)

    r1 = rate(1.5)
    assert all(r.successful for r in ros.set_params('simulator', real_time_factor=3.0))
    ros.spin_for(0.2)
    r3 = rate(1.5)
    print(f'sim-time rate {r1:.2f} at factor 1, {r3:.2f} at factor 3')
    assert r3 / r1 == pytest.approx(3.0, rel=0.25)
    assert all(r.successful for r in ros.set_params('simulator', real_time_factor=0.0))
    ros.spin_for(0.3)
    assert rate(1.0) == 0.0                                   # lockstep, nobody commands
    assert all(r.successful for r in ros.set_params('simulator', real_time_factor=1.0))
    ros.spin_for(0.3)
    assert rate(1.0) > 0.5
    # a new initial_speed is what the next reset uses
    assert all(r.successful for r in ros.set_params('simulator', initial_speed=2.0))
    before = t_of(odom[-1][1])
    assert ros.trigger('reset').success
    assert ros.spin_until(lambda: t_of(odom[-1][1]) > before + 0.05, 10)
    after = [speed(m) for _, m in odom if t_of(m) > before]
    moving = [v for v in after if v > 0.5]
    assert moving and moving[0] == pytest.approx(2.0, abs=0.005), after[:10]
    # wall-clock mode cannot run at another factor: refused, not ignored
    res = ros.set_params('simulator', real_time_factor=0.5)
    assert res[0].successful  # sim-time mode: allowed
    ros.start('simulator', '-r', '__node:=wall_sim', '-r', '__ns:=/w', key='wall')
    assert ros.spin_until(lambda: ros.node.count_publishers('/w/odom') > 0, 30)
    res = ros.set_params('/w/wall_sim', real_time_factor=2.0)
    assert not res[0].successful and 'needs publish_clock' in res[0].reason


# -- 7. resets ------------------------------------------------------------------------------
def test_a_lockstep_reset_restarts_the_whole_loop_with_rising_stamps(ros, tmp_path) -> None:
    drive = script(tmp_path, 'inputs:\n  - {t: 0.0, acceleration: 1.5}\n'
                             '  - {t: 1.0, acceleration: 0.0}\n')
    odom = ros.collect(Odometry, 'odom')
    ref = ros.collect(TwistStamped, 'reference')
    ros.start('simulator', *LOCKSTEP)
    ros.start('reference_model', *SIM_TIME)
    ros.start('controller', *SIM_TIME)
    assert ros.spin_until(lambda: odom, 30)
    ros.wait_for_publishers('odom', 'reference')   # the run is fast: be connected first
    ros.start('driver', *SIM_TIME, '-p', f'scenario:={drive}', '-p', 'hold_s:=60.0',
              params=None)
    assert ros.spin_until(lambda: t_of(odom[-1][1]) > 1.5, 60)
    n = len(odom)
    res = ros.trigger('reset')
    assert res.success and 'reference_model/reset' in res.message, res.message
    # the reset state: the first one at rest after the call (the probe lags the loop)
    assert ros.spin_until(lambda: any(speed(m) < 0.01 for _, m in odom[n:]), 60)
    t_r = next(t_of(m) for _, m in odom[n:] if speed(m) < 0.01)
    assert ros.spin_until(lambda: t_of(odom[-1][1]) > t_r + 1.0 and ref
                          and t_of(ref[-1][1]) > t_r + 1.0, 60)
    stamps = [t_of(m) for _, m in odom if t_of(m) > 0.0]   # (t = 0 re-announced until start)
    assert all(b > a for a, b in zip(stamps, stamps[1:])), 'stamps must rise across a reset'
    before = [m for _, m in odom if t_r - 0.1 <= t_of(m) < t_r]
    assert min(speed(m) for m in before) > 1.3                # it was at speed
    after = [m for _, m in odom if t_r <= t_of(m) <= t_r + 1.0]
    refs = [m for _, m in ref if t_r <= t_of(m) <= t_r + 1.0]
    # the reference restarted with it (the driver asks 0 m/s^2 now) and the controller
    # does not drive the car back up to the old speed
    assert t_of(refs[0]) == t_r and ref_speed(refs[0]) == 0.0
    assert max(ref_speed(m) for m in refs) < 0.01
    assert max(speed(m) for m in after) < 0.05


# -- 8. throttled warnings ----------------------------------------------------------------------
def test_bad_values_that_keep_changing_warn_once_per_period(ros) -> None:
    odom = ros.collect(Odometry, 'odom')
    ros.start('simulator')
    steer = ros.publisher(Float64, 'cmd/steering')
    ros.wait_for_subscribers(steer)
    assert ros.spin_until(lambda: odom, 30)
    end = time.monotonic() + 5.0
    k = 0
    while time.monotonic() < end:               # steering in degrees: 250 different values
        steer.publish(Float64(data=20.0 + 0.01 * k))
        k += 1
        ros.spin_for(0.02)
    ros.spin_for(0.5)
    warnings = [ln for ln in ros.log('simulator').splitlines() if 'rejected message' in ln]
    assert k > 200 and 2 <= len(warnings) <= 4, warnings
    assert 'like it not logged' in warnings[-1]


def test_on_the_wall_clock_the_driver_waits_for_the_cars_loop_not_a_recorder(
        ros, tmp_path) -> None:
    # a recorder (here this probe) listening on driver/input used to start the script:
    # the car then missed its start (0.195 m/s reached instead of 3.0)
    inputs = ros.collect(Vector3Stamped, 'driver/input')
    drive = script(tmp_path, 'inputs:\n  - {t: 0.0, acceleration: 1.0}\n'
                             '  - {t: 0.5, acceleration: 2.0}\n')
    ros.start('driver', '-p', f'scenario:={drive}', '-p', 'hold_s:=5.0', params=None)
    ros.wait_for_publishers('driver/input')
    ros.spin_for(1.0)
    assert inputs == []                                   # a listener, not the car's loop
    ros.start('reference_model')
    assert ros.spin_until(lambda: inputs, 30), ros.log('driver')
    t0 = t_of(inputs[0][1])
    assert inputs[0][1].vector.y == 1.0                   # the script from its start
    assert ros.spin_until(lambda: [m for _, m in inputs if t_of(m) >= t0 + 0.6], 10)


def test_sim_time_without_a_clock_is_said_once_and_in_diagnostics(ros) -> None:
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus

    diag = ros.collect(DiagnosticArray, 'diagnostics')
    ros.start('reference_model', *SIM_TIME)
    ros.start('controller', *SIM_TIME)

    def warned() -> bool:
        return any(s.level == DiagnosticStatus.WARN and 'use_sim_time' in s.message
                   for _, m in diag for s in m.status)
    assert ros.spin_until(warned, 20), [s.message for _, m in diag for s in m.status]
    for node in ('reference_model', 'controller'):
        assert ros.spin_until(lambda: 'no /clock arrived' in ros.log(node), 10), ros.log(node)
    ros.spin_for(1.5)
    assert all(ros.log(n).count('no /clock arrived') == 1
               for n in ('reference_model', 'controller'))
