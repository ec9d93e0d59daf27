"""
Node parameters in process (``--params-file`` through rcl, ``set_parameters``): fast.

Each test has its own ROS context and domain; the run is in tools/loopback-only.
A few process tests check what a user sees: exit code 2 and one line.
"""
from __future__ import annotations

from pathlib import Path
import subprocess
import sys

from fourwd_sim.params.files import load_params
from fourwd_sim.params.flat_keys import from_flat, to_flat
from fourwd_sim.params.groups import MODEL_SPECS
from fourwd_sim.params.rcl_yaml import parse_yaml
import pytest
from rclpy.parameter import Parameter
from ros_harness import next_domain, require_loopback_namespace

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture
def context():
    """Make rclpy contexts of their own: ``make(args)`` inits one with those arguments."""
    import rclpy
    from rclpy.context import Context

    require_loopback_namespace()
    made = []

    def make(*args: str) -> Context:
        ctx = Context()
        rclpy.init(context=ctx, domain_id=next_domain(), args=['--ros-args', *args])
        made.append(ctx)
        return ctx

    yield make
    for ctx in made:
        rclpy.try_shutdown(context=ctx)


def _node(name: str, ctx):
    from fourwd_sim.nodes.controller import ControllerNode
    from fourwd_sim.nodes.reference_model import ReferenceModelNode
    from fourwd_sim.nodes.simulator import SimulatorNode

    from fourwd_sim.nodes.recorder import RecorderNode

    cls = {'simulator': SimulatorNode, 'reference_model': ReferenceModelNode,
           'controller': ControllerNode, 'recorder': RecorderNode}[name]
    return cls(context=ctx)


def _model(name: str, node):
    return node.applied['model']


ALL_KEYS_FILE = """/**:
  ros__parameters:
    vehicle:
      mass: 4.2
      yaw_inertia: 0.06
      cog_to_front_axle: 0.15
      cog_to_rear_axle: 0.18
      track_width: 0.26
      wheel_radius: 0.055
      tyre_vertical_stiffness: 3e4
      wheel_inertia: 1.2e-4
      gravity: 9.8
      max_steering_angle: 0.35
      max_wheel_torque: .inf
      rolling_resistance: 0.02
      low_speed_regularisation: 1.0
    tyre: {c1: 0.5, c2: 20.0, c3: 0.1}
    reference:
      front_axle_cornering_stiffness: 40.0
      rear_axle_cornering_stiffness: 45
      understeer_gradient: 0.004
      friction_margin: 0.8
      max_side_slip: 0.09
      steering_mode: torque_only
"""


@pytest.mark.parametrize('name', ['simulator', 'reference_model', 'controller'])
def test_one_file_gives_the_nodes_the_cli_s_car(tmp_path, context, name) -> None:
    """Every model key, set in a file, reaches the node exactly as it reaches the CLI."""
    f = tmp_path / 'car.yaml'
    f.write_text(ALL_KEYS_FILE)
    flat = to_flat(load_params(f, name))
    assert {s.key for s in MODEL_SPECS} - set(flat) == {'tyre.surface'}  # every key set
    node = _node(name, context('--params-file', str(f)))
    try:
        assert _model(name, node) == load_params(f, name)
    finally:
        node.destroy_node()


@pytest.mark.parametrize('name', ['simulator', 'reference_model', 'controller'])
def test_without_a_file_the_nodes_build_the_default_car(context, name) -> None:
    node = _node(name, context())
    try:
        assert _model(name, node) == from_flat({}) == load_params(
            ROOT / 'config' / 'model_car.yaml', name)
    finally:
        node.destroy_node()


TRICKY = {'a': '1e-05', 'b': '1.0e3', 'c': '3', 'd': '0x10', 'e': '017', 'f': '08',
          'g': 'yes', 'h': 'Off', 'i': '.inf', 'j': '"3"', 'k': "'true'", 'l': '1e400',
          'm': '-0', 'n': '.5', 'o': '[1, 2]', 'p': '[1.5, 2e3]', 'q': '1_000'}


def test_rcl_and_the_cli_type_every_scalar_alike(tmp_path, context) -> None:
    """The real rcl parser (a node's overrides) against :mod:`fourwd_sim.params.rcl_yaml`."""
    from rclpy.node import Node

    text = '/**:\n  ros__parameters:\n' + ''.join(f'    {k}: {v}\n' for k, v in TRICKY.items())
    f = tmp_path / 't.yaml'
    f.write_text(text)
    ours = parse_yaml(text)['/**']['ros__parameters']
    node = Node('probe', context=context('--params-file', str(f)),
                automatically_declare_parameters_from_overrides=True)
    try:
        for key in TRICKY:
            theirs = node.get_parameter(key).value
            if isinstance(theirs, (list, tuple)) or hasattr(theirs, 'tolist'):
                theirs = list(theirs)
            assert type(theirs) is type(ours[key]) and theirs == ours[key], (
                key, TRICKY[key], theirs, ours[key])
    finally:
        node.destroy_node()


def test_an_unknown_key_is_warned_about_naming_the_closest(tmp_path, context, capfd) -> None:
    f = tmp_path / 'typo.yaml'
    f.write_text('/**:\n  ros__parameters:\n    vehicle: {mas: 3.0}\n'
                 '    controller: {speed_kp: 25.0}\n')
    node = _node('simulator', context('--params-file', str(f)))
    node.destroy_node()
    err = capfd.readouterr().err
    assert "unknown parameter 'vehicle.mas' ignored (did you mean 'vehicle.mass'?)" in err
    assert 'controller.speed_kp' not in err    # another node's key: known, not a typo


def test_run_time_changes_are_validated_then_applied(context) -> None:
    node = _node('simulator', context())
    try:
        before = node.applied['model']
        for name, value, needle in (('vehicle.mass', -1.0, 'vehicle.mass'),
                                    ('vehicle.mass', 'heavy', 'vehicle.mass: must be a number'),
                                    ('tyre.surface', 'lava', "unknown value 'lava'"),
                                    ('tyre.c1', 0.001, 'initial slope'),   # c2, c3: dry's
                                    ('physics_rate_hz', 500, 'read-only')):
            res = node.set_parameters([Parameter(name, value=value)])[0]
            assert not res.successful and needle in res.reason, (name, res.reason)
            assert node.applied['model'] == before
        res = node.set_parameters_atomically([Parameter('tyre.c1', value=0.6),
                                              Parameter('tyre.c2', value=25.0),
                                              Parameter('tyre.c3', value=0.1)])
        assert res.successful, res.reason
        assert node.applied['model'].tyre.c1 == 0.6
        assert node.set_parameters([Parameter('command_timeout_s', value=2)])[0].successful
        assert node.applied['command_timeout_s'] == 2.0
    finally:
        node.destroy_node()


def _run_node(exe: str, *args: str, env_domain: int) -> subprocess.CompletedProcess:
    import os

    env = dict(os.environ, ROS_DOMAIN_ID=str(env_domain))
    return subprocess.run([sys.executable, '-m', f'fourwd_sim.nodes.{exe}', '--ros-args', *args],
                          capture_output=True, text=True, timeout=60, env=env)


@pytest.mark.ros
@pytest.mark.parametrize('body, needle', [
    (None, 'cannot start'),
    ('/**:\n  ros__parameters:\n    vehicle: [unclosed\n', 'cannot start'),
    ('/**:\n  ros__parameters:\n    vehicle: {mass: -3.0}\n', 'vehicle.mass out of range'),
    ('/**:\n  ros__parameters:\n    publish_clock: 3\n', 'invalid parameter'),
    ('/**:\n  ros__parameters:\n    tyre: {c1: 0.5}\n', 'tyre.c2: missing'),
])
def test_a_bad_parameters_file_stops_the_node_with_one_line_and_exit_2(tmp_path, body,
                                                                       needle) -> None:
    require_loopback_namespace()
    f = tmp_path / 'bad.yaml'
    if body is not None:
        f.write_text(body)
    res = _run_node('simulator', '--params-file', str(f), env_domain=next_domain())
    lines = [ln for ln in res.stderr.strip().splitlines() if not ln.startswith('[')]
    assert res.returncode == 2, res.stderr[-2000:]
    assert len(lines) == 1 and needle in lines[0] and 'Traceback' not in res.stderr, res.stderr


@pytest.mark.ros
def test_the_recorder_refuses_an_existing_directory(tmp_path) -> None:
    require_loopback_namespace()
    (tmp_path / 'bag').mkdir()
    res = _run_node('recorder', '-p', f"output:={tmp_path / 'bag'}", env_domain=next_domain())
    lines = [ln for ln in res.stderr.strip().splitlines() if not ln.startswith('[')]
    assert res.returncode == 2, res.stderr[-2000:]
    assert len(lines) == 1 and 'exists already' in lines[0], res.stderr


def test_a_failed_integrator_step_turns_diagnostics_error(context, capfd) -> None:
    """What the simulator reports once a step did not converge (the count: the kernel's)."""
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
    from fourwd_sim.core.solver.integrator import S_FAILURES
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node

    ctx = context()
    sim = _node('simulator', ctx)
    probe = Node('probe', context=ctx)
    got: list = []
    probe.create_subscription(DiagnosticArray, 'diagnostics', got.append, 10)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(sim)
    ex.add_node(probe)
    try:
        sim._session.batch.stats[0, S_FAILURES] = 3
        for _ in range(2000):
            if any(s.level == DiagnosticStatus.ERROR for m in got for s in m.status):
                break
            ex.spin_once(timeout_sec=0.01)
        st = [s for m in got for s in m.status if s.level == DiagnosticStatus.ERROR]
        assert st and st[0].message == '3 integrator steps did not converge'
        assert '3 integrator steps did not converge' in capfd.readouterr().err
    finally:
        ex.shutdown()
        probe.destroy_node()
        sim.destroy_node()


def test_stamps_round_to_the_nearest_nanosecond_and_carry_into_seconds() -> None:
    """2.9999999999999996 s (a sum of 0.01 s steps) is 3 s; it once became 2 s (a stall)."""
    from builtin_interfaces.msg import Time
    from fourwd_sim.messages import stamp, stamp_to_seconds

    t = 0.0
    for _ in range(300):
        t += 0.01
    assert t != 3.0 and stamp(t) == Time(sec=3, nanosec=0)
    assert stamp(1.5) == Time(sec=1, nanosec=500_000_000)
    assert stamp(0.9999999999) == Time(sec=1, nanosec=0)
    rng = __import__('numpy').random.default_rng(5)
    for x in rng.uniform(0, 1e5, 1000):
        assert abs(stamp_to_seconds(stamp(float(x))) - x) <= 1e-9 * max(1.0, x / 1e5) + 1e-9


#: For every writable node setting: a new valid value, seen in the node's ``applied``
#: (what it applies, read-only). Model keys are checked through ``applied['model']``. A
#: writable key missing here fails the test: "accepted but not applied" cannot come back.
APPLIED = {
    'simulator': {'command_timeout_s': 2.5, 'initial_speed': 1.5, 'real_time_factor': 2.0,
                  'end_time_s': 5.0, 'initial_poses': [1.0, 2.0, 0.5]},
    'reference_model': {'initial_speed': 1.5, 'max_acceleration': 5.0,
                        'driver_timeout_s': 1.5, 'driver_timeout_deceleration': 4.0},
    'controller': {'control_rate_hz': 50.0, 'reference_timeout_s': 0.7},
    'recorder': {'flush_period_s': 0.3},
}


@pytest.mark.parametrize('name', sorted(APPLIED))
def test_every_writable_parameter_takes_effect_at_once(context, name, tmp_path) -> None:
    from fourwd_sim.params.controller_gains import CONTROLLER_SPECS
    from fourwd_sim.params.node_settings import NODE_SPECS

    args = {'simulator': ('-p', 'publish_clock:=true'),
            'recorder': ('-p', f"output:={tmp_path / 'bag'}")}.get(name, ())
    node = _node(name, context(*args))
    try:
        model_keys = {s.key for s in MODEL_SPECS} | {s.key for s in CONTROLLER_SPECS}
        writable = {s.key for s in NODE_SPECS[name] if not s.read_only} - model_keys
        assert writable == set(APPLIED[name]), 'each writable setting needs its check here'
        for key, value in APPLIED[name].items():
            assert node.applied[key] != pytest.approx(value), key
            res = node.set_parameters([Parameter(key, value=value)])[0]
            assert res.successful, (key, res.reason)
            assert node.applied[key] == pytest.approx(value), key
        with pytest.raises(TypeError):
            node.applied[key] = value                        # read-only
        if name == 'controller':
            res = node.set_parameters([Parameter('controller.speed_kp', value=7.5)])[0]
            assert res.successful and node.applied['config'].speed_kp == 7.5
        if name != 'recorder':
            res = node.set_parameters([Parameter('vehicle.mass', value=4.25)])[0]
            assert res.successful and _model(name, node).vehicle.mass == 4.25
    finally:
        node.destroy_node()


def test_actuator_and_load_transfer_keys_are_validated_and_applied_at_run_time(context) -> None:
    # that a session's new parameters reach its kernels: test_core_stepping.py
    node = _node('simulator', context('-p', 'publish_clock:=true'))
    try:
        res = node.set_parameters([Parameter('actuators.steering.time_constant', value=-0.1)])[0]
        assert not res.successful and 'actuators.steering.time_constant' in res.reason
        res = node.set_parameters([Parameter('vehicle.cog_height', value=0.2)])[0]
        assert not res.successful and 'tip over' in res.reason
        p = node.applied['model']
        assert p.vehicle.cog_height == 0.0 and p.steering_servo.ideal
        res = node.set_parameters([Parameter('actuators.steering.time_constant', value=0.05),
                                   Parameter('actuators.steering.dead_time', value=0.03),
                                   Parameter('vehicle.cog_height', value=0.05)])
        assert all(r.successful for r in res), [r.reason for r in res]
        p = node.applied['model']
        assert p.steering_servo.time_constant == 0.05 and p.steering_servo.dead_time == 0.03
        assert p.vehicle.cog_height == 0.05
    finally:
        node.destroy_node()


def test_a_test_not_marked_ros_cannot_start_a_node_process() -> None:
    # conftest forbids it, so that -m "not ros" (make test-fast) starts no node at all
    res = subprocess.run([sys.executable, '-m', 'fourwd_sim.nodes.simulator'],
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 2
    assert 'FOURWD_NODES_FORBIDDEN=1' in res.stderr and 'pytest.mark.ros' in res.stderr


def _rejections_seen(ctx, cls, send, expected: dict[str, str]) -> dict[str, str]:
    """
    Run node ``cls`` in process; ``send(probe)`` publishes bad inputs (returns publishers).

    Return the node's last diagnostics values once they show ``expected`` (bounded wait).
    """
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node

    node = cls(context=ctx)
    probe = Node('probe', context=ctx)
    diags: list = []
    probe.create_subscription(DiagnosticArray, '/diagnostics', diags.append, 10)
    pubs, publish = send(probe)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    ex.add_node(probe)

    def values() -> dict[str, str]:
        got = [{kv.key: kv.value for kv in s.values} for m in diags for s in m.status]
        return got[-1] if got else {}
    try:
        for _ in range(500):
            if all(p.get_subscription_count() for p in pubs):
                break
            ex.spin_once(timeout_sec=0.01)
        publish()
        for _ in range(1000):
            if all(values().get(k) == v for k, v in expected.items()):
                break
            ex.spin_once(timeout_sec=0.01)
        return values()
    finally:
        ex.shutdown()
        probe.destroy_node()
        node.destroy_node()


def test_closed_loop_refuses_the_driver_inputs_the_reference_model_refuses(context) -> None:
    """A drive with steering 3.0 rad: refused by both, counted in their diagnostics."""
    from ackermann_msgs.msg import AckermannDriveStamped
    from fourwd_sim.nodes.closed_loop import ClosedLoopNode
    from fourwd_sim.nodes.reference_model import ReferenceModelNode
    from std_msgs.msg import Float64

    def send(probe):
        drive = probe.create_publisher(AckermannDriveStamped, 'drive', 10)
        accel = probe.create_publisher(Float64, 'driver/acceleration', 10)
        msg = AckermannDriveStamped()
        msg.drive.speed, msg.drive.steering_angle = 1.0, 3.0

        def publish() -> None:
            drive.publish(msg)
            accel.publish(Float64(data=float('nan')))
        return (drive, accel), publish

    for cls in (ClosedLoopNode, ReferenceModelNode):
        got = _rejections_seen(context(), cls, send, {'rejected_total': '2'})
        assert got.get('rejected[drive]') == '1', (cls.__name__, got)
        assert got.get('rejected[driver/acceleration]') == '1', (cls.__name__, got)


@pytest.mark.parametrize('what, field', [('cmd_vel', 'speed'), ('cmd_vel', 'yaw rate'),
                                         ('drive', 'speed')])
def test_absurd_speed_and_yaw_rate_targets_are_refused_by_both_nodes(context, what,
                                                                     field) -> None:
    """cmd_vel linear.x = 1e300 or drive.speed = 1e9 took the 1:10 car to 82 m/s."""
    from ackermann_msgs.msg import AckermannDriveStamped
    from fourwd_sim.nodes.closed_loop import ClosedLoopNode
    from fourwd_sim.nodes.reference_model import ReferenceModelNode
    from geometry_msgs.msg import TwistStamped

    def send(probe):
        if what == 'cmd_vel':
            pub = probe.create_publisher(TwistStamped, 'cmd_vel', 10)
            msg = TwistStamped()
            msg.twist.linear.x, msg.twist.angular.z = ((1e300, 0.1) if field == 'speed'
                                                       else (1.0, 1e4))
        else:
            pub = probe.create_publisher(AckermannDriveStamped, 'drive', 10)
            msg = AckermannDriveStamped()
            msg.drive.speed = 1e9
        return (pub,), lambda: pub.publish(msg)

    for cls in (ClosedLoopNode, ReferenceModelNode):
        got = _rejections_seen(context(), cls, send, {f'rejected[{what}]': '1'})
        assert got.get(f'rejected[{what}]') == '1', (cls.__name__, got)


def test_a_shadowed_command_line_value_is_found_with_the_value_in_force(config_dir) -> None:
    from fourwd_sim.params.ros_args import shadowed

    realistic = str(config_dir / 'model_car_realistic.yaml')
    got = shadowed(['controller', '--ros-args', '--params-file', realistic, '-p',
                    'feedback:=ground_truth', '-p', 'control_rate_hz:=50.0'], 'controller')
    assert [(s.key, s.given, s.in_force, s.section) for s in got] == [
        ('feedback', 'ground_truth', 'sensors', 'controller')]   # /** keys are not shadowing
    got = shadowed(['simulator', '--ros-args', '-p', 'sensors.imu.rate_hz:=50.0',
                    '--params-file', realistic], 'simulator', '/car1')
    assert [(s.key, s.given, s.in_force) for s in got] == [('sensors.imu.rate_hz', 50.0, 100.0)]
    # the same value, or no file, or a key only in /**: nothing to say
    assert shadowed(['simulator', '--ros-args', '--params-file', realistic, '-p',
                     'sensors.imu.rate_hz:=100.0'], 'simulator') == []
    assert shadowed(['simulator', '--ros-args', '-p', 'initial_speed:=2.0'], 'simulator') == []
    assert shadowed(['simulator', '--ros-args', '--params-file', realistic, '-p',
                     'vehicle.mass:=4.0'], 'simulator') == []


@pytest.mark.ros
def test_each_node_says_when_its_file_section_beats_a_command_line_value(config_dir) -> None:
    from ros_harness import Harness

    h = Harness()
    try:
        realistic = config_dir / 'model_car_realistic.yaml'
        h.start('controller', '-p', 'feedback:=ground_truth', params=realistic)
        h.start('simulator', '-p', 'sensors.imu.rate_hz:=50.0', params=realistic)
        for node, key, in_force in (('controller', 'feedback', "'sensors'"),
                                    ('simulator', 'sensors.imu.rate_hz', '100.0')):
            assert h.spin_until(lambda: f'-p {key}:=' in h.log(node), 30), h.log(node)
            line = next(ln for ln in h.log(node).splitlines() if f'-p {key}:=' in ln)
            assert f'in force: {in_force}' in line and f"'{node}' section" in line, line
    finally:
        h.close()


@pytest.mark.ros
def test_the_tyre_keys_at_run_time_go_both_ways_and_unknown_keys_are_named() -> None:
    # tyre.c1/c2/c3 could only be set together (ros2 param set sets one at a time), and
    # afterwards tyre.surface reported success and was ignored; an unknown key was refused
    # with 'undeclared parameter(s): []'
    import yaml
    from ros_harness import Harness
    from rcl_interfaces.srv import GetParameters
    from std_msgs.msg import String

    def tyre(msg) -> dict:
        flat = yaml.safe_load(msg.data)
        return {k: v for k, v in flat.items() if k.startswith('tyre.')}

    h = Harness()
    try:
        cars = h.collect(String, 'model_parameters')
        h.start('simulator')
        assert h.spin_until(lambda: cars, 30)
        assert [r.successful for r in h.set_params('simulator', **{'tyre.c1': 1.5})] == [True]
        assert h.spin_until(lambda: tyre(cars[-1][1]) == {
            'tyre.c1': 1.5, 'tyre.c2': 23.99, 'tyre.c3': 0.52}, 10), tyre(cars[-1][1])
        assert [r.successful for r in h.set_params('simulator', **{'tyre.surface': 'ice'})] \
            == [True]
        assert h.spin_until(lambda: tyre(cars[-1][1]) == {'tyre.surface': 'ice'}, 10)
        # and the ROS parameters say the same: the curve is unset again
        client = h.node.create_client(GetParameters, 'simulator/get_parameters')
        assert h.spin_until(client.service_is_ready, 10)

        def got():
            future = client.call_async(GetParameters.Request(names=['tyre.c1', 'tyre.surface']))
            assert h.spin_until(future.done, 10)
            return future.result().values
        assert h.spin_until(lambda: got()[0].type == 0, 5)      # PARAMETER_NOT_SET
        assert got()[1].string_value == 'ice'
        (bad,) = h.set_params('simulator', **{'vehicle.mas': 3.0})
        assert not bad.successful and 'vehicle.mass' in bad.reason, bad.reason
    finally:
        h.close()
