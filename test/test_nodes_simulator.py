"""Simulator node over real DDS: rate, signs, namespaces, parameters, bad input."""
from __future__ import annotations

import math
from pathlib import Path
import signal

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from fourwd_sim.messages import stamp_to_seconds
from nav_msgs.msg import Odometry
import numpy as np
import pytest
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from ros_harness import Harness, PARAMS
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, Float64MultiArray
from std_srvs.srv import Trigger

pytestmark = pytest.mark.ros


def torques(*vals: float) -> Float64MultiArray:
    return Float64MultiArray(data=[float(v) for v in vals])


def call(h: Harness, srv_type, name: str, request, timeout: float = 10.0):
    cli = h.node.create_client(srv_type, name)
    assert h.spin_until(cli.service_is_ready, timeout), f'service {name} not available'
    fut = cli.call_async(request)
    assert h.spin_until(fut.done, timeout), f'service {name} did not answer'
    return fut.result()


def set_param(h: Harness, node: str, name: str, value) -> tuple[bool, str]:
    pv = ParameterValue()
    if isinstance(value, str):
        pv.type, pv.string_value = ParameterType.PARAMETER_STRING, value
    elif isinstance(value, bool):
        pv.type, pv.bool_value = ParameterType.PARAMETER_BOOL, value
    else:
        pv.type, pv.double_value = ParameterType.PARAMETER_DOUBLE, float(value)
    res = call(h, SetParameters, f'{node}/set_parameters',
               SetParameters.Request(parameters=[ParameterMsg(name=name, value=pv)]))
    return res.results[0].successful, res.results[0].reason


def started(h: Harness, odom: list, timeout: float = 30.0) -> None:
    assert h.spin_until(lambda: len(odom) > 0, timeout), 'no odometry from the simulator'


def test_odometry_rate_left_turn_clamping_and_timeout(ros) -> None:
    odom = ros.collect(Odometry, 'odom')
    joints = ros.collect(JointState, 'joint_states')
    tyres = ros.collect(Float64MultiArray, 'tyre_states')
    ros.start('simulator')
    started(ros, odom)
    steer = ros.publisher(Float64, 'cmd/steering')
    tq = ros.publisher(Float64MultiArray, 'cmd/wheel_torques')
    ros.wait_for_subscribers(tq)
    ros.wait_for_subscribers(steer)
    # wall-clock mode: wall stamps, always forward; the rate is printed, not asserted (a
    # shared machine decides it; the sim-time spacing is exact, test_sim_time_lockstep_...)
    n0 = len(odom)
    ros.spin_for(2.0)
    window = odom[n0:]
    stamps = np.array([stamp_to_seconds(m.header.stamp) for _, m in window])
    assert len(window) > 10 and np.all(np.diff(stamps) > 0.0)
    print(f'odometry at {len(window) / (window[-1][0] - window[0][0]):.1f} Hz of wall time '
          f'(publish_rate_hz 100), stamp spacing median {1e3 * np.median(np.diff(stamps)):.2f} ms')
    assert odom[-1][1].header.frame_id == 'odom' and odom[-1][1].child_frame_id == 'base_link'
    # a left steer with drive torque yaws left; commands beyond limits are clamped
    steer.publish(Float64(data=1.0))               # limit 0.4 rad
    ros.spin_until(lambda: False, 0.05)
    for _ in range(150):
        tq.publish(torques(5.0, 5.0, 5.0, 5.0))    # limit 0.6 N m
        ros.spin_for(0.01)
    last = joints[-1][1]
    assert last.name[:4] == ['wheel_fl_joint', 'wheel_fr_joint', 'wheel_rl_joint',
                             'wheel_rr_joint']
    np.testing.assert_allclose(last.effort[:4], [0.6] * 4)
    assert last.position[4] == pytest.approx(0.4)
    o = odom[-1][1]
    assert o.twist.twist.angular.z > 0.2 and o.pose.pose.position.y > 0.0
    assert len(tyres[-1][1].data) == 24 and tyres[-1][1].layout.dim[0].size == 4
    # command timeout (0.5 s): no fresh torque -> zero torque applied
    ros.spin_for(0.8)
    np.testing.assert_allclose(joints[-1][1].effort[:4], [0.0] * 4)


def test_bad_input_is_rejected_and_nothing_breaks(ros) -> None:
    odom = ros.collect(Odometry, 'odom')
    joints = ros.collect(JointState, 'joint_states')
    diag = ros.collect(DiagnosticArray, 'diagnostics')
    ros.start('simulator', '-p', 'command_timeout_s:=30.0')
    started(ros, odom)
    steer = ros.publisher(Float64, 'cmd/steering')
    tq = ros.publisher(Float64MultiArray, 'cmd/wheel_torques')
    ros.wait_for_subscribers(tq)
    ros.wait_for_subscribers(steer)
    tq.publish(torques(0.1, 0.2, 0.3, 0.4))
    steer.publish(Float64(data=0.1))
    assert ros.spin_until(lambda: joints and joints[-1][1].effort[3] == pytest.approx(0.4), 5)
    bad = [torques(math.nan, 0, 0, 0), torques(math.inf, 0, 0, 0), torques(1, 2, 3),
           torques(), torques(1e9, 0, 0, 0), torques(0, 0, 0, 0, 0)]
    for m in bad:
        tq.publish(m)
    for v in (math.nan, -math.inf, 7.0):
        steer.publish(Float64(data=v))
    ros.spin_for(1.5)
    j = joints[-1][1]
    np.testing.assert_allclose(j.effort[:4], [0.1, 0.2, 0.3, 0.4])   # last valid command
    assert j.position[4] == pytest.approx(0.1)
    assert all(np.isfinite([m.twist.twist.linear.x, m.pose.pose.position.x]).all()
               for _, m in odom)
    assert ros.procs['simulator'].poll() is None
    assert ros.spin_until(lambda: diag and any(
        kv.key == 'rejected_total' and int(kv.value) == 9 for kv in diag[-1][1].status[0].values),
        5.0)
    log = ros.log('simulator')
    assert "rejected message on 'cmd/wheel_torques'" in log
    assert "rejected message on 'cmd/steering'" in log
    assert 'expected 4 values [FL, FR, RL, RR]' in log and 'must be a finite number' in log


def test_parameters_validated_surface_switch_and_reset(ros) -> None:
    odom = ros.collect(Odometry, 'odom')
    tyres = ros.collect(Float64MultiArray, 'tyre_states')
    ros.start('simulator', '-p', 'command_timeout_s:=30.0')
    started(ros, odom)
    ok, reason = set_param(ros, 'simulator', 'vehicle.mass', -1.0)
    assert not ok and 'vehicle.mass' in reason
    ok, reason = set_param(ros, 'simulator', 'tyre.surface', 'lava')
    assert not ok and "unknown value 'lava'" in reason
    ok, reason = set_param(ros, 'simulator', 'physics_rate_hz', 50)
    assert not ok and 'read-only' in reason
    tq = ros.publisher(Float64MultiArray, 'cmd/wheel_torques')
    ros.wait_for_subscribers(tq)
    tq.publish(torques(0.3, 0.3, 0.3, 0.3))
    ros.spin_for(1.0)
    slip_dry = max(m.data[0] for _, m in tyres[-20:])
    v_dry = odom[-1][1].twist.twist.linear.x
    assert v_dry > 1.0 and slip_dry < 0.2
    ok, _ = set_param(ros, 'simulator', 'tyre.surface', 'ice')
    assert ok
    n = len(odom)
    ros.spin_for(1.0)
    v_ice = [m.twist.twist.linear.x for _, m in odom[n:]]
    # on ice the same torque spins the wheels and the car gains at most mu g
    assert max(m.data[0] for _, m in tyres[-20:]) > 0.5
    assert (v_ice[-1] - v_ice[0]) / ((len(v_ice) - 1) * 0.01) < 0.06 * 9.81
    res = call(ros, Trigger, 'reset', Trigger.Request())
    assert res.success
    assert ros.spin_until(lambda: abs(odom[-1][1].pose.pose.position.x) < 1e-6, 5.0)


def test_invalid_parameter_file_fails_at_start_with_reason(ros, tmp_path) -> None:
    bad = tmp_path / 'bad.yaml'
    bad.write_text('/**:\n  ros__parameters:\n    vehicle:\n      mass: -2.0\n')
    p = ros.start('simulator', params=bad)
    assert p.wait(30) == 2
    # one line that names the key, the value and why
    errors = [ln for ln in ros.log('simulator').splitlines() if ln.startswith('error:')]
    assert len(errors) == 1, ros.log('simulator')
    assert 'vehicle.mass' in errors[0] and '-2.0' in errors[0] and 'Min: 0.5' in errors[0]


def test_namespaces_run_two_cars(ros) -> None:
    o1 = ros.collect(Odometry, '/car1/odom')
    o2 = ros.collect(Odometry, '/car2/odom')
    ros.start('simulator', '-r', '__ns:=/car1', key='car1')
    ros.start('simulator', '-r', '__ns:=/car2', key='car2')
    assert ros.spin_until(lambda: o1 and o2, 30)
    tq = ros.publisher(Float64MultiArray, '/car1/cmd/wheel_torques')
    ros.wait_for_subscribers(tq)
    for _ in range(50):
        tq.publish(torques(0.2, 0.2, 0.2, 0.2))
        ros.spin_for(0.01)
    assert o1[-1][1].twist.twist.linear.x > 0.3
    assert o2[-1][1].twist.twist.linear.x == 0.0


def lockstep_inputs(t: float) -> tuple[float, list[float]]:
    """Steering (rad) and torques (N m) the lockstep probe answers a state at t with."""
    return (0.15 if t >= 0.5 - 1e-9 else 0.0), ([0.2] * 4 if t < 1.0 - 1e-9 else [0.05] * 4)


def run_lockstep(steps: int = 150, params: Path = PARAMS) -> list[tuple]:
    """Sim-time lockstep: the probe answers each odom with a command."""
    h = Harness()
    try:
        odom = h.collect(Odometry, 'odom')
        clock = h.collect(Clock, '/clock')
        h.start('simulator', '-p', 'publish_clock:=true', '-p', 'real_time_factor:=0.0',
                params=params)
        steer = h.publisher(Float64, 'cmd/steering')
        tq = h.publisher(Float64MultiArray, 'cmd/wheel_torques')
        h.wait_for_subscribers(tq)
        h.wait_for_subscribers(steer)
        assert h.spin_until(lambda: odom, 30)
        answered = 0
        out = []
        last_t = -1.0
        while len(out) < steps:
            assert h.spin_until(lambda: len(odom) > answered, 10), 'lockstep stalled'
            _, m = odom[answered]
            answered += 1
            t = stamp_to_seconds(m.header.stamp)
            if t <= last_t:
                continue   # the initial state, re-published until we answer
            last_t = t
            out.append((t, m.pose.pose.position.x, m.pose.pose.position.y,
                        m.twist.twist.linear.x, m.twist.twist.linear.y, m.twist.twist.angular.z))
            delta, tau = lockstep_inputs(t)
            steer.publish(Float64(data=delta))
            tq.publish(torques(*tau))
        assert h.spin_until(lambda: clock and stamp_to_seconds(clock[-1][1].clock)
                            >= out[-1][0], 10)
        return out
    finally:
        h.close()


def test_offline_simulate_and_the_node_are_one_car(tmp_path) -> None:
    """One file with an explicit tyre curve: `fourwd-sim simulate` = the node in lockstep."""
    import json
    import subprocess
    import sys

    params = tmp_path / 'car.yaml'
    params.write_text('/**:\n  ros__parameters:\n    vehicle:\n      mass: 4.0\n'
                      '      wheel_inertia: 8e-05\n      low_speed_regularisation: 1.0\n'
                      '    tyre: {c1: 0.5, c2: 20.0, c3: 0.1}\n    initial_speed: 0.5\n')
    node = np.array(run_lockstep(150, params))
    inputs = [{'t': round(k * 0.01, 6), 'steering': lockstep_inputs(k * 0.01)[0],
               'torques': lockstep_inputs(k * 0.01)[1]} for k in range(150)]
    doc = {'duration': 1.49, 'output_rate': 100, 'inputs': inputs}
    # in process, bit for bit: the kernels of the set-up, as the node loads them
    from fourwd_sim.core.loop.scenario import parse_scenario, simulate
    from fourwd_sim.core.model.vehicle import VX, VY, X, Y, YAW_RATE
    from fourwd_sim.params.files import load_params

    # the file's initial_speed (0.5 m/s), as the command takes it
    traj = simulate(load_params(params), parse_scenario(dict(doc, initial_speed=0.5)))
    np.testing.assert_allclose(node[:, 0], traj.t, atol=1e-9)
    np.testing.assert_array_equal(node[:, 1:], traj.x[:, [X, Y, VX, VY, YAW_RATE]])
    # and the command, through its CSV (printed with 10 significant digits)
    scen = tmp_path / 's.json'
    scen.write_text(json.dumps(doc))
    res = subprocess.run([sys.executable, '-m', 'fourwd_sim.cli', 'simulate', '--params',
                          str(params), '--scenario', str(scen), '--out', str(tmp_path / 'o.csv')],
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    off = np.loadtxt(tmp_path / 'o.csv', delimiter=',', skiprows=1)
    # columns t, x, y, ..., vx (11), vy (12), yaw_rate (6)
    np.testing.assert_allclose(node[:, 1:], off[:, [1, 2, 11, 12, 6]], rtol=1e-9, atol=1e-12)
    assert node[0, 3] == pytest.approx(0.5) and node[-1, 5] > 0.05   # from the file; turned


def test_sim_time_lockstep_is_deterministic() -> None:
    a = run_lockstep()
    b = run_lockstep()
    assert a == b                                   # bitwise the same states
    t = np.array([r[0] for r in a])
    assert t[0] == 0.0                              # the run is seen from its start
    # sim-time stamps are the steps' times, to the nanosecond: exactly 10 ms apart
    ns = np.round(t * 1e9).astype(np.int64)
    assert np.all(np.diff(ns) == 10_000_000), np.unique(np.diff(ns))
    assert a[-1][5] > 0.1                           # it did turn left


def test_coasts_to_rest_when_commands_stop(ros) -> None:
    odom = ros.collect(Odometry, 'odom')
    ros.start('simulator', '-p', 'initial_speed:=1.0', '-p', 'vehicle.rolling_resistance:=0.1')
    started(ros, odom)
    # discovery may take longer than the coast-down: start again from 1 m/s now
    n = len(odom)
    assert call(ros, Trigger, 'reset', Trigger.Request()).success
    ros.spin_for(3.0)
    v = [m.twist.twist.linear.x for _, m in odom[n:]]
    # from the state the reset publishes (exactly 1 m/s; it may arrive before
    # the service response) on
    v = v[max(i for i, x in enumerate(v) if x >= 1.0 - 1e-9):]
    assert v[0] == pytest.approx(1.0, abs=0.05) and v[-1] < 0.05
    assert np.all(np.diff(v) <= 1e-9)                # monotone coast-down, no chatter
    assert ros.stop('simulator', signal.SIGINT) == 0


SHUTDOWN_RACE = """
import sys
import rclpy
from rclpy.node import Node
from fourwd_sim.nodes.common import spin_node


class Racer(Node):
    def __init__(self):
        super().__init__('racer')
        self.create_timer(0.05, self.tick)

    def tick(self):
        if sys.argv[1] == 'signal':
            rclpy.shutdown()              # what SIGTERM does, mid-callback
        self.get_topic_names_and_types()  # raises once the context is gone


spin_node(Racer, [])
"""


@pytest.mark.parametrize('case, code', [('signal', 0), ('bug', 1)])
def test_shutdown_mid_callback_is_a_clean_exit_and_a_real_error_is_not(ros, case, code) -> None:
    """A signal landing inside a callback's rclpy call must not turn into exit code 1."""
    import subprocess
    import sys

    if case == 'bug':
        script = SHUTDOWN_RACE.replace('self.get_topic_names_and_types()',
                                       "raise RuntimeError('a real bug')")
    else:
        script = SHUTDOWN_RACE
    res = subprocess.run([sys.executable, '-c', script, case], env=ros.env, capture_output=True,
                         text=True, timeout=30)
    assert res.returncode == code, res.stderr[-2000:]
    if case == 'bug':
        assert 'a real bug' in res.stderr


def test_after_set_up_the_simulator_compiles_nothing(ros) -> None:
    """Start without compiling: set-up (make kernels) left every kernel in numba's cache."""
    odom = ros.collect(Odometry, 'odom')
    ros.start('simulator', env={'NUMBA_DEBUG_CACHE': '1'})
    assert ros.spin_until(lambda: len(odom) > 10, 60)
    ros.stop('simulator')
    log = ros.log('simulator')
    assert '[cache] data loaded' in log, log[-2000:]
    assert '[cache] data saved' not in log, [ln for ln in log.splitlines() if 'saved' in ln]


def test_imu_and_encoders_publish_what_the_car_does(ros) -> None:
    """Sensors on: the IMU at 50 Hz (REP 145, 30 ms dead time), encoders at 100 Hz."""
    from sensor_msgs.msg import Imu

    imu = ros.collect(Imu, 'imu')
    enc = ros.collect(JointState, 'wheel_encoders')
    odom = ros.collect(Odometry, 'odom')
    ros.start('simulator', '-p', 'initial_speed:=2.0', '-p', 'sensors.imu.rate_hz:=50.0',
              '-p', 'sensors.imu.dead_time:=0.03', '-p', 'sensors.encoder.rate_hz:=100.0',
              '-p', 'sensors.encoder.ticks_per_rev:=512')
    assert ros.spin_until(lambda: len(imu) > 60 and len(enc) > 100, 60), ros.log('simulator')
    m = imu[-1][1]
    assert m.header.frame_id == 'imu_link'
    assert m.linear_acceleration.z == pytest.approx(9.81)      # +g up (REP 145)
    assert m.linear_acceleration.x < 0.0                         # coasting: it slows down
    assert m.angular_velocity_covariance[0] > 0.0 and m.orientation.w > 0.99
    # 50 Hz against the 100 Hz states; each reading is of a published state's stamp
    odom_stamps = {stamp_to_seconds(o.header.stamp) for _, o in odom}
    imu_stamps = [stamp_to_seconds(i.header.stamp) for _, i in imu]
    assert set(imu_stamps[5:-5]) <= odom_stamps
    assert np.median(np.diff(imu_stamps)) == pytest.approx(0.02, abs=0.004)   # wall stamps
    # delivered 30 ms after it was taken: against the wall stamps (offset from the odometry,
    # which arrives within milliseconds) every reading came at least 25 ms after its stamp
    offset = np.median([stamp_to_seconds(o.header.stamp) - t for t, o in odom])
    delays = [t - (stamp_to_seconds(i.header.stamp) - offset) for t, i in imu[5:]]
    assert np.median(delays) >= 0.025
    tick = 2 * math.pi / 512
    for _, e in enc[-10:]:
        np.testing.assert_allclose(np.mod(np.array(e.position) / tick + 1e-9, 1.0), 0.0,
                                   atol=1e-6)
    # wheel angles accumulate in both (continuous joints): [-pi, pi] in joint_states and
    # [0, 2 pi) in the encoders used to disagree by whole turns
    assert max(abs(p) for _, e in enc for p in e.position) > 4 * math.pi
    # dead reckoning on the measurements: odom/estimated in its own frame, no TF
    est = ros.collect(Odometry, 'odom/estimated')
    assert ros.spin_until(lambda: len(est) > 20, 20)
    e_last = est[-1][1]
    assert (e_last.header.frame_id, e_last.child_frame_id) == ('odom_estimated', 'base_link')
    truth = [o for _, o in odom if o.header.stamp == e_last.header.stamp] or [odom[-1][1]]
    assert e_last.twist.twist.linear.x == pytest.approx(truth[0].twist.twist.linear.x, rel=0.05)
    assert e_last.pose.pose.position.x == pytest.approx(truth[0].pose.pose.position.x,
                                                        rel=0.05)
    # speeds from tick differences: the wheel speed of the coasting car (~2 m/s / r_stat)
    speed_enc = np.mean([e.velocity[0] for _, e in enc[-50:]])
    speed_odom = math.hypot(odom[-1][1].twist.twist.linear.x, odom[-1][1].twist.twist.linear.y)
    assert speed_enc * 0.0495 == pytest.approx(speed_odom, rel=0.05)
    # from the first interval on: the sensors keep simulated time (the wall clock made the
    # first interval's speed 2.8 m/s against 2.0); single samples of short intervals are
    # coarse (a tick is 1/512 rev), so the first one and the median are held
    truth_at = {stamp_to_seconds(o.header.stamp): math.hypot(o.twist.twist.linear.x,
                                                             o.twist.twist.linear.y)
                for _, o in odom}
    ratios = [float(np.mean(e.velocity[:4])) * 0.0495 / truth_at[stamp_to_seconds(
        e.header.stamp)] for _, e in enc[1:] if stamp_to_seconds(e.header.stamp) in truth_at]
    assert ratios[0] == pytest.approx(1.0, abs=0.1) and np.median(ratios) == pytest.approx(
        1.0, abs=0.03)


def test_joint_states_report_the_servo_and_motor_as_achieved_not_as_commanded(ros) -> None:
    joints = ros.collect(JointState, 'joint_states')
    # on its own clock: stamps are simulated time, exact multiples of the period
    ros.start('simulator', '-p', 'command_timeout_s:=30.0', '-p', 'publish_clock:=true',
              '-p', 'actuators.steering.rate_limit:=2.0',
              '-p', 'actuators.steering.time_constant:=0.02',
              '-p', 'actuators.motor.time_constant:=0.05')
    assert ros.spin_until(lambda: len(joints) > 0, 30.0), 'no joint_states'
    steer = ros.publisher(Float64, 'cmd/steering')
    tq = ros.publisher(Float64MultiArray, 'cmd/wheel_torques')
    ros.wait_for_subscribers(steer)
    ros.wait_for_subscribers(tq)
    n0 = len(joints)
    steer.publish(Float64(data=0.3))
    tq.publish(torques(0.2, 0.2, 0.2, 0.2))
    assert ros.spin_until(lambda: joints[-1][1].position[4] > 0.299, 10.0)
    seen = [m for _, m in joints[n0:]]
    angle = np.array([m.position[4] for m in seen])
    rate = np.array([m.velocity[4] for m in seen])
    ramp = (angle > 0.01) & (angle < 0.25)
    assert ramp.sum() >= 5, angle                           # it took > 50 ms, not a jump
    np.testing.assert_allclose(rate[ramp], 2.0, rtol=1e-9)  # on the rate limit
    stamps = np.array([stamp_to_seconds(m.header.stamp) for m in seen])
    np.testing.assert_allclose(np.diff(angle[ramp]) / np.diff(stamps[ramp]), 2.0, rtol=1e-6)
    assert ros.spin_until(lambda: abs(joints[-1][1].velocity[4]) < 1e-3, 5.0)
    # the motor's lag: the effort rises towards the 0.2 N m command, reaching it late
    effort = np.array([m.effort[0] for _, m in joints[n0:]])
    assert np.any((effort > 0.02) & (effort < 0.18))
    assert ros.spin_until(lambda: joints[-1][1].effort[0] == pytest.approx(0.2, rel=1e-3), 5.0)


def test_a_wheel_off_the_ground_is_warned_in_diagnostics_and_the_log(ros, tmp_path,
                                                                     config_dir) -> None:
    # a tall car on a grippy tyre with most of its roll stiffness at the front, hard left:
    # the inner front wheel lifts (its load clamped at 0) and that is never silent
    import yaml

    params = yaml.safe_load((config_dir / 'model_car_realistic.yaml').read_text())
    shared = params['/**']['ros__parameters']
    shared['vehicle'].update(cog_height=0.06, roll_stiffness_front_share=0.9)
    shared['tyre'] = {'c1': 1.9, 'c2': 23.99, 'c3': 0.52}
    (tmp_path / 'tall.yaml').write_text(yaml.safe_dump(params))
    diag = ros.collect(DiagnosticArray, 'diagnostics')
    odom = ros.collect(Odometry, 'odom')
    ros.start('simulator', '-p', 'initial_speed:=6.0', '-p', 'command_timeout_s:=30.0',
              params=tmp_path / 'tall.yaml')
    started(ros, odom)
    steer = ros.publisher(Float64, 'cmd/steering')
    tq = ros.publisher(Float64MultiArray, 'cmd/wheel_torques')
    ros.wait_for_subscribers(steer)
    ros.wait_for_subscribers(tq)
    tq.publish(torques(0.3, 0.3, 0.3, 0.3))
    steer.publish(Float64(data=0.35))

    def lifted() -> bool:
        return any(s.level == DiagnosticStatus.WARN and 'off the ground' in s.message
                   and 'FL' in s.message for _, m in diag for s in m.status)
    assert ros.spin_until(lifted, 20), [m.status[0].message for _, m in diag]
    assert ros.spin_until(lambda: 'FL off the ground' in ros.log('simulator'), 5)


def test_wheel_angles_accumulate_alike_in_joint_states_and_the_encoders(ros) -> None:
    enc = ros.collect(JointState, 'wheel_encoders')
    joints = ros.collect(JointState, 'joint_states')
    ros.start('simulator', '-p', 'initial_speed:=3.0', '-p', 'sensors.encoder.rate_hz:=100.0',
              '-p', 'sensors.encoder.ticks_per_rev:=512', '-p', 'sensors.imu.rate_hz:=100.0')
    # 3 m/s over r = 0.05 m: a turn every ~0.1 s; wait for 4 turns
    assert ros.spin_until(lambda: enc and enc[-1][1].position[0] > 8 * math.pi, 30)
    by_stamp = {(m.header.stamp.sec, m.header.stamp.nanosec): m for _, m in joints}
    pairs = [(by_stamp[k], e) for _, e in enc if e.position[0] > 4 * math.pi
             and (k := (e.header.stamp.sec, e.header.stamp.nanosec)) in by_stamp]
    assert pairs
    tick = 2 * math.pi / 512
    for j, e in pairs:
        np.testing.assert_allclose(j.position[:4], e.position, atol=tick + 1e-9)
        assert min(j.position[:4]) > 4 * math.pi                # not wrapped to [-pi, pi]
