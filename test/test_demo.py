"""`make demo` as a user runs it: the same result every time, a bag and a report."""
from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest
from ros_harness import next_domain, require_loopback_namespace


def _run_demo(out, *extra: str) -> tuple[dict, str]:
    env = dict(os.environ, ROS_DOMAIN_ID=str(next_domain()))
    res = subprocess.run([sys.executable, '-m', 'fourwd_sim.demo', '--out', str(out), *extra],
                         capture_output=True, text=True, timeout=300, env=env)
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-3000:]
    return json.loads((out / 'summary.json').read_text()), res.stdout


def _demo(out, *extra: str) -> dict:
    summary, stdout = _run_demo(out, *extra)
    assert 'closed-loop demo (lockstep)' in stdout
    return summary


def _drive(out, drive) -> dict:
    summary, stdout = _run_demo(out, '--drive', str(drive))
    assert f'closed-loop drive (lockstep): {drive}' in stdout
    return summary


@pytest.mark.ros
@pytest.mark.slow
def test_the_demo_gives_the_same_result_every_run_with_bag_and_report(tmp_path) -> None:
    require_loopback_namespace()
    first = _demo(tmp_path / 'a')
    again = _demo(tmp_path / 'b', '--no-record')
    keys = ('odometry_messages', 'final_speed_m_s', 'max_speed_m_s', 'final_yaw_rate_rad_s',
            'distance_m', 'final_position_m', 'speed_error_rms_m_s', 'side_slip_error_rms_rad',
            'yaw_rate_error_rms_rad_s')
    assert {k: first[k] for k in keys} == {k: again[k] for k in keys}   # bit for bit
    assert first['odometry_messages'] == 901                 # 0 .. 9 s, each stamp once
    assert first['final_speed_m_s'] == pytest.approx(3.0, abs=0.02)
    assert first['speed_error_rms_m_s'] < 0.01 and first['final_yaw_rate_rad_s'] > 0.7
    report = (tmp_path / 'a' / 'report' / 'report.md').read_text()
    assert 'duration 9.00 s, 901 odometry messages' in report
    assert all(c in (0, -2) for c in first['exit_codes'].values()), first['exit_codes']
    # the driver's topics are one source: no switch to log (it logged 1793 lines here)
    log = (tmp_path / 'a' / 'logs' / 'reference_model.log').read_text()
    assert log.count('now following') <= 1, log.count('now following')
    # the recorder's bag replays through the model it was recorded with, exactly: its log
    # times on sim time are late and out of order, but each command is placed at the state
    # it answered, the stamp of the tracking_error published with it (docs/validation.md;
    # by the log times v_x fitted 84-99 % over 7 runs)
    from fourwd_sim.analysis.validate import validate
    from fourwd_sim.analysis.series import bag_params

    doc = validate(tmp_path / 'a' / 'bag', bag_params(tmp_path / 'a' / 'bag'),
                   tmp_path / 'validation', log=lambda line: None)
    assert {'v_x', 'yaw_rate', 'steering', 'x'} <= set(doc['signals'])
    fits = {k: v['fit_percent'] for k, v in doc['signals'].items() if v['fit_percent']}
    assert min(fits.values()) >= 99.99, fits
    assert doc['signals']['v_x']['rms'] < 1e-9 and doc['signals']['yaw_rate']['rms'] < 1e-9
    # and identify finds the demo car's ideal servo in it: every interval holds 0
    from fourwd_sim.analysis.identify_plant import fit_servo
    from fourwd_sim.analysis.validate import read_recording, topic_map

    fit = fit_servo(read_recording(tmp_path / 'a' / 'bag', topic_map()),
                    bag_params(tmp_path / 'a' / 'bag'))
    for name in ('dead_time', 'time_constant', 'bias', 'dead_band'):
        e = fit.estimates[f'actuators.steering.{name}']
        assert abs(e.value) <= e.ci95, (name, e)
    assert 'never reached' in fit.reasons['actuators.steering.rate_limit']
    # the README's `fourwd-sim identify demo_output/bag` (exit 2 once: "no steady
    # cornering"), each reason its own (not "needs the ground speed": the bag has odom)
    res = subprocess.run([sys.executable, '-m', 'fourwd_sim.cli', 'identify',
                          str(tmp_path / 'a' / 'bag'), '--out', str(tmp_path / 'fitted.yaml')],
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    assert 'vehicle.yaw_inertia' in res.stdout
    assert 'front_axle_cornering_stiffness not identified: no steady cornering' in res.stderr
    assert 'needs the ground speed' not in res.stderr


@pytest.mark.ros
@pytest.mark.slow
def test_the_identification_drive_recorded_identifies_the_car(tmp_path) -> None:
    """README: record config/identification_drive.yaml through the loop, identify the bag."""
    require_loopback_namespace()
    from fourwd_sim import config_path
    from fourwd_sim.params.files import default_params

    summary = _drive(tmp_path / 'run', config_path('identification_drive.yaml'))
    assert summary['duration_s'] == 31.0
    assert summary['max_speed_m_s'] == pytest.approx(3.0, abs=0.02)
    res = subprocess.run([sys.executable, '-m', 'fourwd_sim.cli', 'identify',
                          str(tmp_path / 'run' / 'bag'), '--out', str(tmp_path / 'car.yaml'),
                          '--json', str(tmp_path / 'car.json')],
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    est = json.loads((tmp_path / 'car.json').read_text())
    car = default_params()
    for key, true in (('front_axle_cornering_stiffness', car.front_axle_cornering_stiffness),
                      ('rear_axle_cornering_stiffness', car.rear_axle_cornering_stiffness),
                      ('friction_slope', car.tyre.initial_slope)):
        e = est[key]
        assert abs(e['value'] - true) <= e['ci95'] <= 0.06 * true, (key, e, true)
    # the servo of the default car is ideal: every interval holds 0; and J_z from its steps
    for name in ('dead_time', 'bias', 'dead_band'):
        e = est[f'actuators.steering.{name}']
        assert abs(e['value']) <= e['ci95'], (name, e)
    e = est['vehicle.yaw_inertia']
    assert abs(e['value'] - car.vehicle.yaw_inertia) <= e['ci95'] <= 0.05 * \
        car.vehicle.yaw_inertia, e


def test_a_bad_drive_is_one_line_and_exit_2(tmp_path) -> None:
    bad = tmp_path / 'drive.yaml'
    bad.write_text('inputs:\n  - {t: 0.0, steering: 9.0}\n')
    res = subprocess.run([sys.executable, '-m', 'fourwd_sim.demo', '--drive', str(bad),
                          '--out', str(tmp_path / 'o')], capture_output=True, text=True,
                         timeout=60)
    lines = res.stderr.strip().splitlines()
    assert res.returncode == 2 and len(lines) == 1 and 'steering' in lines[0], res.stderr
