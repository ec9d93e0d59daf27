"""
``fourwd-sim validate``: a bag's commands replayed through the model, against its measurements.

The bags are written here: by :mod:`fourwd_sim.bag.sensor_run` (the simulator's sensor
pipeline on a car whose parameters are known) and rewritten by hand into what other
tools log (other names and types, a namespace, unsorted, repeated, with gaps, cut short).
"""
from __future__ import annotations

import json
from pathlib import Path

from bag_tools import rewrite_bag
from cli_run import run_cli
from fourwd_sim.analysis.validate import SIGNAL_UNITS, validate
from fourwd_sim.bag.sensor_run import excitation, Recorded, write_sensor_bag
from fourwd_sim.bag.writer import TYPESTORE
from fourwd_sim.params.files import default_params, load_params
from fourwd_sim.params.sensor_settings import ImuConfig, SensorSuite
import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
#: ideal sensors: no noise, no delay, fine encoders (the model against itself)
IDEAL = SensorSuite(ImuConfig(100.0, 0.0, 0.0, 0.0, 0.0), 100000, 100.0, 0)
SIGNAL_KEYS = {'source', 'unit', 'rms', 'max', 'fit_percent', 'lag_s'}


def _quiet(line: str) -> None:
    pass


@pytest.fixture(scope='module')
def bags(tmp_path_factory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp('validate')
    p = default_params()
    real = load_params(ROOT / 'config' / 'model_car_realistic.yaml')
    return {
        'default': write_sensor_bag(p, IDEAL, excitation(p), 12.0, d / 'default'),
        'realistic': write_sensor_bag(real, IDEAL, excitation(real), 12.0, d / 'realistic'),
        'wall_clock': write_sensor_bag(p, IDEAL, excitation(p), 12.0, d / 'wall',
                                       Recorded('/realcar', False, 1.7e9, 0.002)),
    }


@pytest.mark.parametrize('car', ['default', 'realistic'])
def test_a_noise_free_bag_replays_against_its_own_car_with_a_fit_of_99(bags, car,
                                                                       tmp_path) -> None:
    params = default_params() if car == 'default' else \
        load_params(ROOT / 'config' / 'model_car_realistic.yaml')
    doc = validate(bags[car], params, tmp_path, log=_quiet)
    assert set(doc) == {'signals', 'duration_s', 'windows'}            # pinned
    assert set(doc['signals']) == set(SIGNAL_UNITS)                    # the bag has them all
    for name, v in doc['signals'].items():
        assert set(v) == SIGNAL_KEYS and v['unit'] == SIGNAL_UNITS[name]
        if v['fit_percent'] is not None:
            assert v['fit_percent'] >= 99.0, (name, v)
            assert v['lag_s'] == pytest.approx(0.0, abs=1e-9), (name, v)
    assert doc['signals']['yaw_rate']['source'] == '/imu'
    assert doc['signals']['odom.yaw_rate']['source'] == '/odom'
    assert doc['duration_s'] == pytest.approx(12.0)
    w = doc['windows']
    assert [x['t0'] for x in w] == pytest.approx([0, 2, 4, 6, 8, 10])
    assert w[-1]['t1'] == pytest.approx(12.0) and set(w[0]['rms']) == set(doc['signals'])
    on_disk = json.loads((tmp_path / 'validation.json').read_text())
    assert on_disk == doc
    report = (tmp_path / 'report.md').read_text()
    assert '![yaw_rate' in report and (tmp_path / 'yaw_rate.png').stat().st_size > 5000


def test_another_car_differs_where_it_differs_and_the_lag_has_its_sign(bags, tmp_path) -> None:
    # the realistic car's servo (20 ms dead time, 30 ms lag) replayed with an ideal one: the
    # model's steering leads the measured angle (lag < 0) by up to their sum
    doc = validate(bags['realistic'], _ideal_servo(), tmp_path, log=_quiet)
    steer = doc['signals']['steering']
    assert -0.07 <= steer['lag_s'] <= -0.02, steer
    assert steer['fit_percent'] < 99.0


def _ideal_servo():
    from fourwd_sim.params.flat_keys import from_flat, to_flat

    flat = to_flat(load_params(ROOT / 'config' / 'model_car_realistic.yaml'))
    flat.update({'actuators.steering.dead_time': 0.0, 'actuators.steering.time_constant': 0.0})
    return from_flat(flat)


def test_pose_is_compared_in_windows_re_anchored_to_the_measured_pose(bags, tmp_path) -> None:
    wrong = _heavier()
    short = validate(bags['default'], wrong, tmp_path / 'a', window_s=1.0, log=_quiet)
    long = validate(bags['default'], wrong, tmp_path / 'b', window_s=100.0, log=_quiet)
    for name, ratio in (('x', 0.5), ('y', 0.5), ('yaw', 0.75)):
        assert short['signals'][name]['rms'] < ratio * long['signals'][name]['rms'], name
    # the rest of the state runs on: the same either way
    assert short['signals']['v_y']['rms'] == long['signals']['v_y']['rms']
    assert len(short['windows']) == 12 and len(long['windows']) == 1


def _heavier():
    from fourwd_sim.params.flat_keys import from_flat, to_flat

    flat = to_flat(default_params())
    flat.update({'vehicle.yaw_inertia': 3 * flat['vehicle.yaw_inertia'],
                 'vehicle.mass': 1.3 * flat['vehicle.mass']})
    return from_flat(flat)


# -- what other tools log ------------------------------------------------------------------
def _rewrite(src: Path, dst: Path, names: dict[str, str], convert=None, order=None) -> Path:
    """Copy a bag, renaming topics, converting messages, writing in another order."""
    return rewrite_bag(src, dst, names, convert, order)


def _ackermann_and_joint_efforts(topic: str, t: int, m):
    T = TYPESTORE.types
    t -= 2_000_000          # stamped when sent: the bag logged it 2 ms later (Recorded)
    stamp = T['builtin_interfaces/msg/Time'](sec=t // 10**9, nanosec=t % 10**9)
    header = T['std_msgs/msg/Header'](stamp=stamp, frame_id='base_link')
    if topic.endswith('cmd/steering'):
        drive = T['ackermann_msgs/msg/AckermannDrive'](
            steering_angle=m.data, steering_angle_velocity=0.0, speed=0.0, acceleration=0.0,
            jerk=0.0)
        return T['ackermann_msgs/msg/AckermannDriveStamped'](header=header, drive=drive), \
            'ackermann_msgs/msg/AckermannDriveStamped'
    if topic.endswith('cmd/wheel_torques'):
        names = ['rr_motor', 'fl_motor', 'rl_motor', 'fr_motor']
        effort = np.array([m.data[3], m.data[0], m.data[2], m.data[1]])
        return T['sensor_msgs/msg/JointState'](header=header, name=names,
                                               position=np.zeros(0), velocity=np.zeros(0),
                                               effort=effort), 'sensor_msgs/msg/JointState'
    return m, m.__msgtype__


def test_other_topic_names_and_types_under_a_namespace(bags, tmp_path) -> None:
    src = bags['wall_clock']
    dst = _rewrite(src, tmp_path / 'other', {'/realcar/cmd/steering': '/realcar/servo_cmd',
                                             '/realcar/cmd/wheel_torques': '/realcar/motors',
                                             '/realcar/imu': '/realcar/imu/data'},
                   _ackermann_and_joint_efforts)
    (tmp_path / 'map.yaml').write_text(
        'steering: {topic: servo_cmd, type: ackermann_msgs/msg/AckermannDriveStamped,\n'
        '           field: drive.steering_angle}\n'
        'torques: {topic: motors, type: sensor_msgs/msg/JointState,\n'
        '          joints: [fl_motor, fr_motor, rl_motor, rr_motor]}\n'
        'imu: imu/data\n')
    r = _cli('validate', str(dst), '--out', str(tmp_path / 'v'), '--namespace', '/realcar',
             '--topics', str(tmp_path / 'map.yaml'), '--params',
             str(ROOT / 'config' / 'model_car.yaml'), '--json', str(tmp_path / 'copy.json'),
             process=True)
    assert r.returncode == 0, r.stderr
    doc = json.loads((tmp_path / 'copy.json').read_text())
    assert doc == json.loads((tmp_path / 'v' / 'validation.json').read_text())
    assert doc['signals']['yaw_rate']['source'] == '/realcar/imu/data'
    assert 'x' not in doc['signals']                        # no odom: sensors only
    for name, v in doc['signals'].items():
        if v['fit_percent'] is not None:
            assert v['fit_percent'] >= 99.0, (name, v)


def _messy(rows: list) -> list:
    """Unsorted, some messages twice, 1.5 s of IMU missing."""
    rng = np.random.default_rng(3)
    rows = [r for r in rows if not (r[1].endswith('/imu') and 4.0e9 + 1.7e18 < r[0] <
                                    5.5e9 + 1.7e18)]
    rows += [rows[i] for i in rng.choice(len(rows), 200, replace=False)]
    rng.shuffle(rows)
    return rows


def test_a_messy_bag_gives_the_same_result(bags, tmp_path) -> None:
    src = bags['wall_clock']
    clean = validate(src, default_params(), tmp_path / 'clean', log=_quiet)
    lines: list[str] = []
    dst = _rewrite(src, tmp_path / 'messy', {}, order=_messy)
    messy = validate(dst, default_params(), tmp_path / 'v', log=lines.append)
    assert any('repeated stamp' in ln for ln in lines), lines
    assert any('/realcar' in ln for ln in lines)             # found the one car in the bag
    for name, v in messy['signals'].items():
        if v['fit_percent'] is not None:
            assert v['fit_percent'] >= 99.0, (name, v)
        assert v['rms'] == pytest.approx(clean['signals'][name]['rms'], rel=0.05, abs=1e-9)
    gap = [w for w in messy['windows'] if w['t0'] == 4.0][0]
    assert gap['rms']['a_y'] is not None                     # 0.5 s of it left in the window


def test_a_bag_cut_short_gives_a_result_or_one_line(bags, tmp_path) -> None:
    import shutil

    dst = tmp_path / 'cut'
    shutil.copytree(bags['default'], dst)
    (dst / 'metadata.yaml').unlink()                         # killed: no metadata either
    mcap = next(dst.glob('*.mcap'))
    data = mcap.read_bytes()
    mcap.write_bytes(data[:3 * len(data) // 4])              # past its first chunk
    r = _cli('validate', str(dst), '--out', str(tmp_path / 'v'))
    assert 'Traceback' not in r.stderr
    assert r.returncode == 0, r.stderr
    assert 'cut short' in r.stderr
    doc = json.loads((tmp_path / 'v' / 'validation.json').read_text())
    assert 3.0 < doc['duration_s'] < 9.0


@pytest.mark.parametrize('case, needle', [
    ('speed', 'no torques command on /cmd/wheel_torques'),
    ('map_key', "unknown key 'steer'"),
    ('map_type', "'std_msgs/msg/Float32' is not one of"),
    ('wrong_type', 'is sensor_msgs/msg/JointState, not std_msgs/msg/Float64MultiArray'),
    ('not_a_bag', 'not a bag'),
    ('window', '--window: must be > 0'),
])
def test_what_cannot_be_validated_is_one_line_and_exit_2(bags, tmp_path, case, needle) -> None:
    bag = bags['default']
    extra: list[str] = []
    if case == 'speed':       # a car driven by cmd_vel: no torque command in the bag
        bag = _rewrite(bags['default'], tmp_path / 'speed', {'/cmd/wheel_torques': None})
    elif case in ('map_key', 'map_type'):
        (tmp_path / 'm.yaml').write_text('steer: cmd/steering\n' if case == 'map_key' else
                                         'steering: {type: std_msgs/msg/Float32}\n')
        extra = ['--topics', str(tmp_path / 'm.yaml')]
    elif case == 'wrong_type':
        (tmp_path / 'm.yaml').write_text('torques: joint_states\n')
        extra = ['--topics', str(tmp_path / 'm.yaml')]
    elif case == 'not_a_bag':
        bag = tmp_path / 'empty'
        bag.mkdir()
    elif case == 'window':
        extra = ['--window', '0']
    r = _cli('validate', str(bag), '--out', str(tmp_path / 'v'), *extra)
    assert r.returncode == 2, r.stderr
    assert needle in r.stderr and 'Traceback' not in r.stderr
    assert len([ln for ln in r.stderr.splitlines() if 'error' in ln]) == 1


def _cli(*args: str, process: bool = False):
    """Run ``fourwd-sim ARGS`` in this process (``process``: through the entry point)."""
    return run_cli(*args, timeout=300, process=process)
