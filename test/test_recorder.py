"""Recorder: nothing lost at 6 x 100 Hz (10 s; 60 s in make test-long), clean on SIGINT/SIGTERM."""
from __future__ import annotations

import signal
import time

from diagnostic_msgs.msg import DiagnosticArray
from fourwd_sim.bag.reader import read_bag
from fourwd_sim.bringup import unmatched
from fourwd_sim.nodes.recorder import topic_status, watch_status
from geometry_msgs.msg import TwistStamped
from nav_msgs.msg import Odometry
import pytest
from ros_harness import Harness, window_s
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, Float64MultiArray

TOPICS = {
    'odom': Odometry, 'joint_states': JointState, 'tyre_states': Float64MultiArray,
    'reference': TwistStamped, 'cmd/steering': Float64, 'cmd/wheel_torques': Float64MultiArray,
}


def _numbered(cls, i: int):
    m = cls()
    if cls is Odometry:
        m.pose.pose.position.x = float(i)
    elif cls is JointState:
        m.position = [float(i)]
    elif cls is TwistStamped:
        m.twist.linear.x = float(i)
    elif cls is Float64:
        m.data = float(i)
    else:
        m.data = [float(i)] * 4
    return m


def _number(topic: str, m) -> int:
    if topic == 'odom':
        return int(m.pose.pose.position.x)
    if topic == 'joint_states':
        return int(m.position[0])
    if topic == 'reference':
        return int(m.twist.linear.x)
    if topic == 'cmd/steering':
        return int(m.data)
    return int(m.data[0])


def recorder_status(diag: list, name: str = 'recorder: recording') -> dict:
    """Return topic -> (matched publishers, messages) from the recorder's last status."""
    status = [s for _, m in diag for s in m.status if s.name == name]
    return topic_status({kv.key: kv.value for kv in status[-1].values}) if status else {}


def record(tmp_path, seconds: float, stop_signal: int, storage: str = 'mcap'):
    h = Harness()
    try:
        diag = h.collect(DiagnosticArray, '/diagnostics')
        bag = tmp_path / 'bag'
        h.start('recorder', '-p', f'output:={bag}', '-p', 'flush_period_s:=0.2', '-p',
                f'storage:={storage}')
        pubs = {t: h.publisher(cls, t) for t, cls in TOPICS.items()}
        for p in pubs.values():
            h.wait_for_subscribers(p)
        h.spin_for(0.5)
        n = int(seconds * 100)
        t0 = time.monotonic()
        for i in range(n):
            for t, p in pubs.items():
                p.publish(_numbered(TOPICS[t], i))
            delay = t0 + (i + 1) * 0.01 - time.monotonic()
            if delay > 0:
                time.sleep(delay)
        # the recorder has them all (its status, once a second)
        assert h.spin_until(lambda: all(recorder_status(diag).get(f'/{t}', (0, 0))[1] == n
                                        for t in TOPICS), 30), recorder_status(diag)
        if stop_signal == signal.SIGKILL:
            h.spin_for(1.0)         # five flush periods (0.2 s) before the kill
        code = h.stop('recorder', stop_signal)
        return bag, n, code
    finally:
        h.close()


@pytest.mark.ros
@pytest.mark.window
def test_no_message_lost_and_sigint_closes(tmp_path) -> None:
    bag, n, code = record(tmp_path, window_s(10.0, 60.0), signal.SIGINT)
    assert code == 0
    assert (bag / 'metadata.yaml').is_file()
    data = read_bag(bag)
    for t in TOPICS:
        got = [_number(t, m) for _, m in data['/' + t]]
        assert got == list(range(n)), f'{t}: {len(got)} of {n} recorded'


@pytest.mark.ros
def test_sigterm_closes_bag_cleanly_as_jazzy_writes_it(tmp_path) -> None:
    bag, n, code = record(tmp_path, 3.0, signal.SIGTERM)
    assert code == 0 and (bag / 'metadata.yaml').is_file()
    from rosbags.rosbag2 import Reader
    with Reader(bag) as r:
        assert r.message_count == 6 * n
        for c in r.connections:
            # the probe's publishers as discovery reports them (ros2 bag play uses these;
            # DDS discovery carries no history/depth, so neither does Jazzy's recorder)
            qos = c.ext.offered_qos_profiles
            assert len(qos) == 1 and qos[0].reliability.name == 'RELIABLE', (c.topic, qos)
            assert qos[0].durability.name == 'VOLATILE'
    import yaml
    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert meta['ros_distro'] == 'jazzy'
    assert all(t['topic_metadata']['offered_qos_profiles']
               for t in meta['topics_with_message_count'])


@pytest.mark.ros
@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_sigkill_loses_at_most_a_flush_and_repair_makes_a_complete_bag(tmp_path,
                                                                       storage) -> None:
    import subprocess
    import sys

    from rosbags.rosbag2 import Reader

    bag, n, code = record(tmp_path, 3.0, signal.SIGKILL, storage)
    assert code == -signal.SIGKILL and not (bag / 'metadata.yaml').exists()
    res = subprocess.run([sys.executable, '-m', 'fourwd_sim.cli', 'bag', 'repair', str(bag)],
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr
    assert (tmp_path / 'bag.damaged').is_dir()
    with Reader(bag) as r:          # rosbags (and ros2 bag) open it now
        # everything up to the last 0.2 s flush (+1 s idle before the kill): all of it
        assert r.message_count == 6 * n, (r.message_count, 6 * n)
        # the QoS the publishers offered survive (they were written as []: a latched
        # /tf_static or robot_description then replays volatile)
        offered = {c.topic: c.ext.offered_qos_profiles for c in r.connections}
    assert offered and all(offered.values()), offered
    data = read_bag(bag)
    for t in TOPICS:
        assert [_number(t, m) for _, m in data['/' + t]] == list(range(n)), t


@pytest.mark.ros
def test_sigkill_leaves_a_readable_bag_up_to_the_last_flush(tmp_path) -> None:
    bag, n, code = record(tmp_path, 3.0, signal.SIGKILL)
    assert code == -signal.SIGKILL
    assert not (bag / 'metadata.yaml').exists()
    data = read_bag(bag)
    for t in TOPICS:
        got = [_number(t, m) for _, m in data['/' + t]]
        # everything up to the last 0.2 s flush (+1 s idle before the kill): all of it
        assert got == list(range(len(got))) and len(got) == n, (t, len(got), n)


def test_bad_bag_paths_are_one_line_errors(tmp_path) -> None:
    from fourwd_sim.bag.reader import BagError
    with pytest.raises(BagError, match='no such bag'):
        read_bag(tmp_path / 'nope')
    (tmp_path / 'empty').mkdir()
    with pytest.raises(BagError, match='not a bag'):
        read_bag(tmp_path / 'empty')


@pytest.mark.ros
def test_a_recorder_started_after_the_simulator_records_its_parameters(tmp_path) -> None:
    """model_parameters is latched: the bag knows its car, and identify/analyze use it."""
    from fourwd_sim.analysis.series import bag_params
    from fourwd_sim.params.flat_keys import from_flat

    h = Harness()
    try:
        odom = h.collect(Odometry, 'odom')
        h.start('simulator', '-p', 'vehicle.mass:=4.25', '-p', 'tyre.surface:=snow')
        assert h.spin_until(lambda: len(odom) > 50, 30)      # running well before the recorder
        bag = tmp_path / 'bag'
        status = watch_status(h.node, '/recorder')
        h.start('recorder', '-p', f'output:={bag}', '-p', 'flush_period_s:=0.2')

        def recorded(topic: str) -> int:     # messages, by the recorder's own status
            return status.get(topic, (0, 0))[1]

        # each topic is matched on its own: on a loaded machine odom can fill 20 kB of the
        # bag before the latched message is delivered, so wait for it by name
        assert h.spin_until(lambda: recorded('/model_parameters') >= 1 and
                            recorded('/odom') > 50, 60), h.log('recorder')
        assert h.stop('recorder', signal.SIGINT) == 0
    finally:
        h.close()
    car = bag_params(bag)
    assert car is not None and car.vehicle.mass == 4.25 and car.tyre.surface == 'snow'
    assert car == from_flat({'vehicle.mass': 4.25, 'tyre.surface': 'snow'})


@pytest.mark.ros
def test_the_recorder_reports_the_publishers_it_is_matched_with(tmp_path) -> None:
    """Its /diagnostics status counts matched publishers per topic, gained and lost."""
    from diagnostic_msgs.msg import DiagnosticStatus

    h = Harness()
    try:
        diag = h.collect(DiagnosticArray, '/diagnostics')
        h.start('recorder', '-r', '__ns:=/car5', '-p', f"output:={tmp_path / 'bag'}")

        def values() -> dict:
            status = [s for _, m in diag for s in m.status if s.name == 'car5/recorder: recording']
            return {kv.key: kv.value for kv in status[-1].values} if status else {}

        def odom() -> tuple | None:
            return topic_status(values()).get('/car5/odom')
        assert h.spin_until(lambda: odom() == (0, 0), 60), h.log('recorder')
        assert values()['output'] == str(tmp_path / 'bag')
        pubs = [h.publisher(Odometry, '/car5/odom') for _ in range(2)]
        assert h.spin_until(lambda: odom() == (2, 0), 30), values()
        for _ in range(3):
            pubs[0].publish(Odometry())
        assert h.spin_until(lambda: odom() == (2, 3), 30), values()
        h.node.destroy_publisher(pubs.pop())
        assert h.spin_until(lambda: odom() == (1, 3), 30), values()
        other = h.publisher(DiagnosticArray, '/diagnostics')
        assert h.spin_until(lambda: topic_status(values())['/diagnostics'][0] == 2, 30)
        other.publish(DiagnosticArray(status=[DiagnosticStatus(name='other: thing')]))
        assert h.spin_until(lambda: topic_status(values())['/diagnostics'][1] == 1, 30)
        assert h.stop('recorder', signal.SIGINT) == 0
    finally:
        h.close()
    # the others' statuses are recorded, its own are not
    names = {s.name for _, m in read_bag(tmp_path / 'bag').get('/diagnostics', [])
             for s in m.status}
    assert names == {'other: thing'}


def _identified(bag, tmp_path) -> dict:
    """Run ``fourwd-sim identify`` on a bag; return its --json (exit 0 asserted)."""
    import json
    import subprocess
    import sys

    out = tmp_path / 'e.json'
    res = subprocess.run([sys.executable, '-m', 'fourwd_sim.cli', 'identify', str(bag), '--out',
                          str(tmp_path / 'p.yaml'), '--json', str(out)],
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    return json.loads(out.read_text())


@pytest.mark.ros
def test_identify_on_a_bag_recorded_over_dds(tmp_path) -> None:
    """Lockstep run driven through cmd/*, recorded, identified: the friction slope's truth."""
    from fourwd_sim.params.files import default_params
    from fourwd_sim.messages import stamp_to_seconds

    def torque(t: float) -> float:        # the straight launch of test_identify.STRAIGHT
        return 0.01 if t < 2.0 else 0.02 if t < 4.0 else 0.03 if t < 6.0 else 0.015

    bag = tmp_path / 'bag'
    h = Harness()
    try:
        odom = h.collect(Odometry, 'odom')
        h.start('simulator', '-p', 'publish_clock:=true', '-p', 'real_time_factor:=0.0',
                '-p', 'initial_speed:=1.0')
        h.start('recorder', '-p', f'output:={bag}', '-p', 'use_sim_time:=true')
        tq = h.publisher(Float64MultiArray, 'cmd/wheel_torques')
        h.wait_for_subscribers(tq)
        diag = h.collect(DiagnosticArray, '/diagnostics')

        def recorder_matched() -> bool:
            matched = {t: n for t, (n, _) in recorder_status(diag).items()}
            return bool(matched) and not unmatched(matched, h.node.count_publishers)
        # the recorder is matched with the simulator and with us before the run starts
        assert h.spin_until(lambda: odom and h.node.count_publishers('/joint_states') >= 1
                            and recorder_matched(), 60), recorder_status(diag)
        answered: set = set()

        def answer() -> None:
            t = stamp_to_seconds(odom[-1][1].header.stamp)
            if t not in answered:
                answered.add(t)
                tq.publish(Float64MultiArray(data=[torque(t)] * 4))

        assert h.spin_until(lambda: stamp_to_seconds(odom[-1][1].header.stamp) >= 8.0, 120,
                            every=answer)
        n_odom = len(odom)
        assert h.spin_until(lambda: recorder_status(diag)['/odom'][1] >= n_odom, 30)
        assert h.stop('recorder', signal.SIGINT) == 0
    finally:
        h.close()
    e = _identified(bag, tmp_path)['friction_slope']
    true = default_params().tyre.initial_slope
    print(f"DDS bag: friction slope {e['value']:.3f} +- {e['ci95']:.3f} (true {true:.3f})")
    assert abs(e['value'] - true) <= e['ci95'] <= 0.08 * true


@pytest.mark.ros
def test_identify_on_a_wall_clock_bag_of_the_loop(tmp_path) -> None:
    """
    The identification drive on the wall clock through the controller, recorded, identified.

    Commands placed at the state they answered, as on sim time, gave the ideal servo an
    8 +- 0.5 ms dead time (the simulator applies a command at its first tick after it
    arrived); C_f once came out 539.7 +- 3.1 (534.0) on such a bag.
    """
    from fourwd_sim import config_path
    from fourwd_sim.params.files import default_params

    drive = config_path('identification_drive.yaml')
    bag = tmp_path / 'bag'
    h = Harness()
    try:
        diag = h.collect(DiagnosticArray, '/diagnostics')
        h.start('simulator')
        h.start('reference_model')
        h.start('controller')
        h.start('recorder', '-p', f'output:={bag}')

        def recorder_matched() -> bool:
            matched = {t: n for t, (n, _) in recorder_status(diag).items()}
            return bool(matched) and not unmatched(matched, h.node.count_publishers)
        loop = ('/odom', '/reference', '/cmd/wheel_torques')
        assert h.spin_until(lambda: all(h.node.count_publishers(t) for t in loop)
                            and recorder_matched(), 60), recorder_status(diag)
        driver = h.start('driver', '-p', f'scenario:={drive}')
        assert h.spin_until(lambda: driver.poll() is not None, 120), h.log('driver')
        assert driver.returncode == 0, h.log('driver')
        assert h.stop('recorder', signal.SIGINT) == 0
    finally:
        h.close()
    doc = _identified(bag, tmp_path)
    car = default_params()
    for key in ('front_axle_cornering_stiffness', 'rear_axle_cornering_stiffness'):
        e, true = doc[key], getattr(car, key)
        print(f"wall clock: {key} {e['value']:.2f} +- {e['ci95']:.2f} (true {true:.2f})")
        assert abs(e['value'] - true) <= e['ci95'] <= 0.02 * true, key
    for name in ('dead_time', 'time_constant'):            # the ideal servo: 0 inside
        e = doc[f'actuators.steering.{name}']
        assert abs(e['value']) <= e['ci95'], (name, e)
