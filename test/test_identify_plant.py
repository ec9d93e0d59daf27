"""``identify`` on a car's commands and sensors: the steering servo and rolling resistance."""
from __future__ import annotations

import json
from pathlib import Path
import subprocess
import sys

from bag_tools import rewrite_bag
from cli_run import run_cli
from fourwd_sim.analysis.identify_plant import fit_rolling_resistance, fit_servo
from fourwd_sim.analysis.validate import read_recording, topic_map
from fourwd_sim.bag.sensor_run import excitation, Recorded, write_sensor_bag
from fourwd_sim.params.files import load_params
from fourwd_sim.params.flat_keys import from_flat, to_flat
from fourwd_sim.params.sensor_settings import ImuConfig, SensorSuite
import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
#: the hidden car: the realistic one with another servo and rolling resistance
TRUTH = {'actuators.steering.dead_time': 0.033, 'actuators.steering.time_constant': 0.05,
         'actuators.steering.rate_limit': 2.2, 'actuators.steering.bias': -0.003,
         'actuators.steering.dead_band': 0.0025, 'vehicle.rolling_resistance': 0.025}
SUITE = SensorSuite(ImuConfig(100.0, 0.005, 0.0006, 0.03, 0.0001), 512, 100.0, 4)


def _truth():
    flat = to_flat(load_params(ROOT / 'config' / 'model_car_realistic.yaml'))
    flat.update(TRUTH)
    return from_flat(flat)


def _with_steering_noise(src: Path, dst: Path, sigma: float) -> Path:
    """Copy a bag, the measured angle with white noise (a servo's potentiometer)."""
    rng = np.random.default_rng(11)

    def noisy(topic: str, t: int, m):
        if topic.endswith('joint_states'):
            m.position = m.position.copy()
            m.position[list(m.name).index('steering_joint')] += sigma * rng.normal()
        return m, m.__msgtype__

    return rewrite_bag(src, dst, convert=noisy)


@pytest.fixture(scope='module')
def runs(tmp_path_factory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp('plant')
    p = _truth()
    clean = write_sensor_bag(p, SUITE, excitation(p, 2.0, 0.12), 12.0, d / 'clean',
                             Recorded('/car', True, 1.7e9, 0.003))
    gentle = write_sensor_bag(p, SUITE, excitation(p, 2.0, 0.03), 12.0, d / 'gentle',
                              Recorded('/car', False))
    return {'clean': clean, 'noisy': _with_steering_noise(clean, d / 'noisy', 3e-4),
            'gentle': gentle}


def test_the_servo_of_a_noise_free_run_is_recovered_exactly(runs) -> None:
    fit = fit_servo(read_recording(runs['clean'], topic_map()), _assumed())
    assert not fit.reasons
    for name, e in fit.estimates.items():
        assert e.value == pytest.approx(TRUTH[name], abs=1e-6), name
    assert fit.rms_rad < 1e-9


def test_the_servo_of_a_noisy_run_has_intervals_that_cover_the_truth(runs) -> None:
    fit = fit_servo(read_recording(runs['noisy'], topic_map()), _assumed())
    assert not fit.reasons
    for name, e in fit.estimates.items():
        assert abs(e.value - TRUTH[name]) <= e.ci95, (name, e)
        assert e.ci95 < 0.1 * abs(TRUTH[name]), (name, e)              # and they say a lot
    assert fit.rms_rad == pytest.approx(3e-4, rel=0.1)                 # the noise, no more


def test_a_rate_limit_never_reached_is_a_reason_not_a_number(runs) -> None:
    fit = fit_servo(read_recording(runs['gentle'], topic_map()), _assumed())
    assert 'actuators.steering.rate_limit' not in fit.estimates
    assert 'never reached its rate limit' in fit.reasons['actuators.steering.rate_limit']
    e = fit.estimates['actuators.steering.time_constant']
    assert abs(e.value - TRUTH['actuators.steering.time_constant']) <= e.ci95


def test_rolling_resistance_from_coasting_with_odom_and_on_sensors_only(runs) -> None:
    for run in ('clean', 'gentle'):        # gentle: no odom, the encoders' speed
        est, why = fit_rolling_resistance(read_recording(runs[run], topic_map()), _assumed())
        assert est is not None, why
        assert abs(est.value - TRUTH['vehicle.rolling_resistance']) <= est.ci95, (run, est)
        assert est.ci95 < 0.1 * TRUTH['vehicle.rolling_resistance']


def _assumed():
    """Return what the user assumes: the realistic file (another servo, another f_r)."""
    return load_params(ROOT / 'config' / 'model_car_realistic.yaml')


def test_identify_writes_a_car_that_validate_takes_and_that_fits_better(runs,
                                                                        tmp_path) -> None:
    assumed = ROOT / 'config' / 'model_car_realistic.yaml'
    out, js = tmp_path / 'car.yaml', tmp_path / 'car.json'
    r = _cli('identify', str(runs['gentle']), '--params', str(assumed), '--out', str(out),
             '--json', str(js))
    assert r.returncode == 0, r.stderr
    assert 'front_axle_cornering_stiffness not identified: ' in r.stderr   # no odom: said
    assert 'actuators.motor.time_constant not identified' in r.stderr
    assert 'tyre.c1..c3 not identified: needs the ground speed (odom' in r.stderr
    doc = json.loads(js.read_text())
    assert {'actuators.steering.dead_time', 'vehicle.rolling_resistance',
            'vehicle.yaw_inertia'} <= set(doc)
    e = doc['vehicle.yaw_inertia']                         # the realistic car's own J_z
    assert abs(e['value'] - load_params(assumed).vehicle.yaw_inertia) <= e['ci95']
    assert all(set(v) == {'value', 'ci95'} for v in doc.values())
    car = load_params(out)
    assert car.steering_servo.dead_time == pytest.approx(0.033, abs=5e-4)
    fits = {}
    for name, params in (('before', assumed), ('after', out)):
        r = _cli('validate', str(runs['gentle']), '--out', str(tmp_path / name), '--params',
                 str(params))
        assert r.returncode == 0, r.stderr
        fits[name] = json.loads((tmp_path / name / 'validation.json').read_text())['signals']
    assert fits['after']['steering']['fit_percent'] > 99.0 > fits['before']['steering'][
        'fit_percent']
    assert fits['after']['yaw_rate']['rms'] < 0.5 * fits['before']['yaw_rate']['rms']


def _cli(*args: str, process: bool = False):
    """Run ``fourwd-sim ARGS`` in this process (``process``: through the entry point)."""
    return run_cli(*args, timeout=300, process=process)


@pytest.mark.parametrize('odom', [True, False], ids=['odom', 'sensors only'])
@pytest.mark.parametrize('config', ['model_car.yaml', 'model_car_realistic.yaml'])
def test_the_yaw_inertia_from_steering_steps_covers_the_truth(tmp_path, config, odom) -> None:
    """J_z 0.065 hidden against the file's 0.047; with odom the side slip is known."""
    from fourwd_sim.analysis.identify_plant import fit_yaw_inertia

    assumed = load_params(ROOT / 'config' / config)
    flat = to_flat(assumed)
    flat['vehicle.yaw_inertia'] = 0.065
    truth = from_flat(flat)
    bag = write_sensor_bag(truth, SUITE, excitation(truth, 2.0, 0.1), 12.0, tmp_path / 'bag',
                           Recorded('/car', odom))
    est, why = fit_yaw_inertia(read_recording(bag, topic_map()), assumed)
    assert est is not None, why
    print(f'{config} odom={odom}: J_z {est.value:.5f} +- {est.ci95:.5f} (true 0.065)')
    assert abs(est.value - 0.065) <= est.ci95 <= (0.05 if odom else 0.3) * 0.065


def test_no_steering_step_is_a_reason_for_the_yaw_inertia(tmp_path) -> None:
    from fourwd_sim.analysis.identify_plant import fit_yaw_inertia

    car = load_params(ROOT / 'config' / 'model_car.yaml')
    bag = write_sensor_bag(car, SUITE, excitation(car, 2.0, 0.005), 12.0, tmp_path / 'bag',
                           Recorded('/car', True))
    est, why = fit_yaw_inertia(read_recording(bag, topic_map()), car)
    assert est is None and 'no steering step (>= 0.02 rad' in why


def _torque_steps(t: float, x):
    """To 2 m/s, then torque steps about the holding torque every 0.5 s (N m per wheel)."""
    if t < 3.0:
        return 0.0, np.full(4, min(max(0.05 * (2.0 - x[0]) * 4.0, -0.6), 0.6))
    return 0.0, np.full(4, 0.04 if int((t - 3.0) / 0.5) % 2 == 0 else -0.01)


@pytest.mark.parametrize('odom', [True, False], ids=['odom', 'sensors only'])
def test_the_motor_lag_from_torque_steps_covers_the_truth(tmp_path, odom) -> None:
    """30 ms hidden against the realistic file's 5 ms, an IMU at 100 Hz with its noise."""
    from fourwd_sim.analysis.identify_plant import fit_motor_lag

    assumed = _assumed()
    flat = to_flat(assumed)
    flat['actuators.motor.time_constant'] = 0.03
    bag = write_sensor_bag(from_flat(flat), SUITE, _torque_steps, 8.0, tmp_path / 'bag',
                           Recorded('/car', odom))
    est, why = fit_motor_lag(read_recording(bag, topic_map()), assumed)
    assert est is not None, why
    print(f'odom={odom}: motor lag {est.value:.5f} +- {est.ci95:.5f} (true 0.03)')
    assert abs(est.value - 0.03) <= est.ci95 <= 0.1 * 0.03


def test_a_lag_shorter_than_the_imu_period_is_a_reason(tmp_path) -> None:
    from fourwd_sim.analysis.identify_plant import fit_motor_lag

    car = _assumed()                                   # its own 5 ms against a 10 ms IMU
    bag = write_sensor_bag(car, SUITE, _torque_steps, 8.0, tmp_path / 'bag',
                           Recorded('/car', True))
    est, why = fit_motor_lag(read_recording(bag, topic_map()), car)
    assert est is None and 'the IMU samples every 10 ms, slower than the lag' in why, why


def _command_as_angle(src: Path, dst: Path) -> Path:
    """Copy a bag, the measured angle replaced by the command logged at the same time."""
    from fourwd_sim.bag.reader import read_bag

    cmd = {t: m.data for topic, msgs in read_bag(src).items()
           if topic.endswith('cmd/steering') for t, m in msgs}

    def logged(topic: str, t: int, m):
        if topic.endswith('joint_states') and t in cmd:
            m.position = m.position.copy()
            m.position[list(m.name).index('steering_joint')] = cmd[t]
        return m, m.__msgtype__

    return rewrite_bag(src, dst, convert=logged)


def _gentle_corners_bag(car, path: Path) -> Path:
    """Write a car's bag (odom, IMU, encoders, angle; under /car) of gentle steady corners."""
    from test_identify import _steady_corners, INTENSITY

    sc = _steady_corners(car, INTENSITY['gentle'])
    times, inputs = np.asarray(sc.times), np.asarray(sc.inputs)

    def command(t: float, x) -> tuple[float, np.ndarray]:
        u = inputs[np.searchsorted(times, t + 1e-9, side='right') - 1]
        return float(u[0]), u[1:5].copy()

    return write_sensor_bag(car, SUITE, command, sc.duration, path, Recorded('/car', True),
                            initial_speed_m_s=sc.initial_speed)


def test_a_bag_logging_the_steering_command_as_the_angle(tmp_path) -> None:
    """The servo's bias and dead band moved every front slip angle: C_f was refused."""
    realistic = ROOT / 'config' / 'model_car_realistic.yaml'
    car = load_params(realistic)
    bag = _gentle_corners_bag(car, tmp_path / 'achieved')
    logged = _command_as_angle(bag, tmp_path / 'logged')
    key = 'front_axle_cornering_stiffness'
    for src, assumed in ((bag, realistic), (logged, realistic),
                         (logged, ROOT / 'config' / 'model_car.yaml')):
        js = tmp_path / f'{src.name}_{assumed.stem}.json'
        r = _cli('identify', str(src), '--params', str(assumed), '--out',
                 str(tmp_path / 'car.yaml'), '--json', str(js))
        assert r.returncode == 0, r.stderr
        doc = json.loads(js.read_text())
        said = 'the measured steering equals the command' in r.stderr
        assert said == (src == logged), r.stderr
        if assumed == realistic:          # the servo of the file turns it into the angle
            e = doc[key]
            print(f'{src.name}: C_f {e["value"]:.2f} +- {e["ci95"]:.2f} '
                  f'(true {getattr(car, key):.2f})')
            assert abs(e['value'] - getattr(car, key)) <= e['ci95'] <= 0.01 * getattr(car, key)
            assert (src == logged) == ('actuators.steering.bias' not in doc)
        else:                             # an ideal servo assumed: refused, and why
            assert key not in doc
            assert 'the assumed servo is ideal' in r.stderr


def _straight(scale: float):
    """Straight, torque held 2 s at each of 0.01, 0.02, -0.02, 0.015 N m times ``scale``."""
    steps = [(0.0, 0.01), (2.0, 0.02), (4.0, -0.02), (6.0, 0.015)]

    def command(t: float, x) -> tuple[float, np.ndarray]:
        tau = [q for t0, q in steps if t + 1e-9 >= t0][-1]
        return 0.0, np.full(4, tau * scale)
    return command


@pytest.mark.parametrize('scale', [3.0])
def test_the_friction_slope_from_encoder_ticks_covers_the_truth(scale, tmp_path) -> None:
    """512 ticks/rev at 100 Hz: a sample's slip error is 10x the slips (was 41 % low)."""
    car = load_params(ROOT / 'config' / 'model_car_realistic.yaml')
    bag = write_sensor_bag(car, SUITE, _straight(scale), 8.0, tmp_path / 'bag',
                           Recorded('/car', True), initial_speed_m_s=1.0)
    js = tmp_path / 'e.json'
    r = _cli('identify', str(bag), '--params',
             str(ROOT / 'config' / 'model_car_realistic.yaml'),
             '--out', str(tmp_path / 'car.yaml'), '--json', str(js))
    assert r.returncode == 0, r.stderr
    assert 'the steady fits read what the car measured: odom, wheel_encoders' in r.stderr
    e, true = json.loads(js.read_text())['friction_slope'], car.tyre.initial_slope
    print(f'x{scale}: friction slope {e["value"]:.2f} +- {e["ci95"]:.2f} (true {true:.2f})')
    assert abs(e['value'] - true) <= e['ci95'] <= 0.2 * true         # and says something


def test_slips_too_small_for_the_encoder_ticks_are_a_reason(tmp_path) -> None:
    car = load_params(ROOT / 'config' / 'model_car_realistic.yaml')
    bag = write_sensor_bag(car, SUITE, _straight(1.0), 8.0, tmp_path / 'bag',
                           Recorded('/car', True), initial_speed_m_s=1.0)
    r = _cli('identify', str(bag), '--params',
             str(ROOT / 'config' / 'model_car_realistic.yaml'),
             '--out', str(tmp_path / 'car.yaml'))
    line, = r.stderr.strip().splitlines()[1:]           # after the line on what it read
    assert r.returncode == 2 and 'nothing to identify' in line, r.stderr
    assert 'the wheel speeds are quantised in 1.23 rad/s steps (encoder ticks): over 1 s ' \
        'windows the estimate is' in line


def test_with_estimates_takes_a_fitted_tyre_curve_over_a_surface() -> None:
    """A file's surface has no c1..c3 keys: the fitted curve was dropped, J_z fitted on dry."""
    from fourwd_sim.analysis.identify import Estimate
    from fourwd_sim.analysis.identify_plant import with_estimates

    car = load_params(ROOT / 'config' / 'model_car.yaml')
    curve = {'tyre.c1': Estimate(0.857, 0.05), 'tyre.c2': Estimate(33.822, 4.0),
             'tyre.c3': Estimate(0.347, 0.1)}
    got = with_estimates(car, curve).tyre
    assert (got.c1, got.c2, got.c3) == (0.857, 33.822, 0.347)
    same = {k: Estimate(v, 0.1) for k, v in zip(curve, (car.tyre.c1, car.tyre.c2,
                                                        car.tyre.c3))}
    assert with_estimates(car, same).tyre == car.tyre          # within its interval: kept


def test_the_docs_car_is_identified_from_its_identification_run(tmp_path) -> None:
    """docs/validation.md section 3: a car the package never saw, what its user knows."""
    truth_file = ROOT / 'docs' / 'validation' / 'real_car.yaml'
    known = ROOT / 'docs' / 'validation' / 'known_car.yaml'
    r = subprocess.run([sys.executable, str(ROOT / 'tools' / 'real_car_bags.py'),
                        str(truth_file), str(tmp_path / 'rc')], capture_output=True,
                       text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    js = tmp_path / 'id.json'
    r = _cli('identify', str(tmp_path / 'rc' / 'run1_mocap'), '--params', str(known),
             '--out', str(tmp_path / 'car.yaml'), '--json', str(js))
    assert r.returncode == 0, r.stderr
    assert 'model limit' not in r.stderr                  # one tyre all round: no limit
    doc = json.loads(js.read_text())
    car = load_params(truth_file)
    truth = to_flat(car)
    truth.update({'front_axle_cornering_stiffness': car.front_axle_cornering_stiffness,
                  'rear_axle_cornering_stiffness': car.rear_axle_cornering_stiffness,
                  'friction_slope': car.tyre.initial_slope, 'tyre.c1': car.tyre.c1,
                  'tyre.c2': car.tyre.c2, 'tyre.c3': car.tyre.c3})
    assert set(doc) == {'front_axle_cornering_stiffness', 'rear_axle_cornering_stiffness',
                        'friction_slope', 'tyre.c1', 'tyre.c2', 'tyre.c3',
                        'vehicle.rolling_resistance', 'vehicle.yaw_inertia',
                        'actuators.motor.time_constant'} | {
        f'actuators.steering.{k}' for k in ('dead_time', 'time_constant', 'rate_limit',
                                            'bias', 'dead_band')}
    for key, e in doc.items():
        print(f'{key}: {e["value"]:.5g} +- {e["ci95"]:.3g} (true {truth[key]:.5g})')
        assert abs(e['value'] - truth[key]) <= e['ci95'], key
    fits = {}
    for name, params in (('known', known), ('identified', tmp_path / 'car.yaml')):
        r = _cli('validate', str(tmp_path / 'rc' / 'run2'), '--out', str(tmp_path / name),
                 '--params', str(params))
        assert r.returncode == 0, r.stderr
        fits[name] = json.loads((tmp_path / name / 'validation.json').read_text())['signals']
    for signal, before, after in (('yaw_rate', 50.0, 90.0), ('a_y', 30.0, 80.0),
                                  ('steering', 60.0, 99.9)):
        assert fits['known'][signal]['fit_percent'] < before < after < \
            fits['identified'][signal]['fit_percent'], signal


def test_the_steady_fits_read_a_car_through_its_topic_map(tmp_path) -> None:
    """Odom under another name, the angle on another topic, no encoders: the corners."""
    realistic = ROOT / 'config' / 'model_car_realistic.yaml'
    car = load_params(realistic)
    bag = _gentle_corners_bag(car, tmp_path / 'bag')
    renamed = rewrite_bag(bag, tmp_path / 'renamed', names={
        '/car/odom': '/car/mocap/rigid_body', '/car/joint_states': '/car/servo/state',
        '/car/wheel_encoders': None})
    topic_map_file = tmp_path / 'map.yaml'
    topic_map_file.write_text('odom: mocap/rigid_body\n'
                              'steering_measured: {topic: servo/state, joint: steering_joint}\n')
    js = tmp_path / 'e.json'
    r = _cli('identify', str(renamed), '--params', str(realistic), '--topics',
             str(topic_map_file), '--namespace', '/car', '--out', str(tmp_path / 'car.yaml'),
             '--json', str(js))
    assert r.returncode == 0, r.stderr
    assert 'the steady fits read what the car measured: odom (no wheel speeds)' in r.stderr
    doc = json.loads(js.read_text())
    for key in ('front_axle_cornering_stiffness', 'rear_axle_cornering_stiffness'):
        e, true = doc[key], getattr(car, key)
        print(f'{key}: {e["value"]:.2f} +- {e["ci95"]:.2f} (true {true:.2f})')
        assert abs(e['value'] - true) <= e['ci95'] <= 0.01 * true, key
    assert 'friction_slope' not in doc                   # no wheel speeds: said
    assert 'tyre_initial_slope not identified' in r.stderr
