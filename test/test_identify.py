"""Identification: recovers known parameters from the nonlinear simulator and Tables 3-5."""
from __future__ import annotations


from cli_run import run_cli
from fourwd_sim.analysis.identify import identify_series
from fourwd_sim.analysis.series import load_series, series_from_csv
from fourwd_sim.bag.from_trajectory import write_trajectory_bag
from fourwd_sim.core.loop.scenario import parse_scenario, simulate, write_csv
from fourwd_sim.params.files import load_params
import pytest
import yaml

SCENARIO = {'initial_speed': 2.0, 'duration': 26.0, 'output_rate': 100, 'inputs': [
    {'t': 0.0, 'steering': 0.0, 'torques': [0.004] * 4},
    {'t': 2.0, 'steering': 0.0, 'torques': [0.012] * 4},
    {'t': 4.0, 'steering': 0.0, 'torques': [0.02] * 4},
    {'t': 6.0, 'steering': 0.0, 'torques': [0.0] * 4},
    {'t': 8.0, 'steering': 0.004, 'torques': [0.0] * 4},
    {'t': 12.0, 'steering': -0.008, 'torques': [0.0] * 4},
    {'t': 16.0, 'steering': 0.006, 'torques': [0.0] * 4},
    {'t': 20.0, 'steering': 0.0, 'torques': [0.03] * 4},
    {'t': 22.0, 'steering': 0.006, 'torques': [0.0] * 4},
]}


@pytest.fixture(scope='module')
def run(chapter2_car, tmp_path_factory):
    tr = simulate(chapter2_car, parse_scenario(SCENARIO))
    d = tmp_path_factory.mktemp('ident')
    write_csv(tr, d / 'run.csv')
    return write_trajectory_bag(tr, d / 'bag'), d / 'run.csv'


def truth(p):
    return {'front_axle_cornering_stiffness': p.front_axle_cornering_stiffness,
            'rear_axle_cornering_stiffness': p.rear_axle_cornering_stiffness,
            'tyre_initial_slope': p.tyre.initial_slope}


def test_recovers_nonlinear_simulator_parameters_within_5_percent(chapter2_car, run) -> None:
    bag, csv = run
    for series in (load_series(bag), series_from_csv(csv)):
        est = identify_series(series, chapter2_car)
        for key, value in truth(chapter2_car).items():
            assert est[key].value == pytest.approx(value, rel=0.05), key
            assert 0 < est[key].ci95 < 0.05 * value, key


def test_identify_cli_on_report_tables_finds_seed_set(config_dir, tmp_path) -> None:
    out = tmp_path / 'p.yaml'
    res = run_cli('identify', '--report-tables', '--out', str(out), timeout=120, process=True)
    assert res.returncode == 0, res.stderr
    got = load_params(out)
    seed = load_params(config_dir / 'seed_tables.yaml')
    assert got.front_axle_cornering_stiffness == pytest.approx(
        seed.front_axle_cornering_stiffness, rel=1e-3)
    assert got.rear_axle_cornering_stiffness == pytest.approx(
        seed.rear_axle_cornering_stiffness, rel=1e-3)
    assert got.vehicle.cog_to_front_axle == pytest.approx(seed.vehicle.cog_to_front_axle, rel=1e-3)
    assert got.vehicle.cog_to_rear_axle == pytest.approx(seed.vehicle.cog_to_rear_axle, rel=1e-3)
    assert '+-' in out.read_text()
    doc = yaml.safe_load(out.read_text())
    assert 'ros__parameters' in doc['/**']


def test_identify_cli_bad_input(tmp_path) -> None:
    (tmp_path / 'x.csv').write_text('a,b\n1,2\n')
    res = run_cli('identify', str(tmp_path / 'x.csv'), '--out', str(tmp_path / 'o.yaml'),
                  timeout=120)
    assert res.returncode == 2 and 'not a simulate CSV' in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1


STRAIGHT = {'initial_speed': 1.0, 'duration': 8.0, 'output_rate': 100, 'inputs': [
    {'t': 0.0, 'steering': 0.0, 'torques': [0.01] * 4},
    {'t': 2.0, 'steering': 0.0, 'torques': [0.02] * 4},
    {'t': 4.0, 'steering': 0.0, 'torques': [0.03] * 4},
    {'t': 6.0, 'steering': 0.0, 'torques': [0.015] * 4},
]}


def test_the_friction_slope_accounts_for_rolling_resistance(car, tmp_path) -> None:
    """The default car rolls with f_r 0.015: the fit once gave 36.0 for a true 30.19."""
    import json

    assert car.vehicle.rolling_resistance > 0.0
    tr = simulate(car, parse_scenario(STRAIGHT))
    write_csv(tr, tmp_path / 'run.csv')
    est = identify_series(series_from_csv(tmp_path / 'run.csv'), car)
    assert est['tyre_initial_slope'].value == pytest.approx(car.tyre.initial_slope, rel=0.015)
    res = run_cli('identify', str(tmp_path / 'run.csv'), '--out', str(tmp_path / 'p.yaml'),
                  '--json', str(tmp_path / 'e.json'), timeout=120)
    assert res.returncode == 0, res.stderr
    doc = json.loads((tmp_path / 'e.json').read_text())
    assert set(doc) == {'friction_slope'} and set(doc['friction_slope']) == {'value', 'ci95'}
    assert doc['friction_slope']['value'] == pytest.approx(car.tyre.initial_slope, rel=0.015)
    # it says what it assumed, and what the data could not identify
    assert 'assumed (' in res.stderr and 'mass 3.5 kg' in res.stderr
    assert 'front_axle_cornering_stiffness not identified: no steady cornering' in res.stderr


CARS = {
    'default': {},
    'heavy': {'vehicle.mass': 5.0, 'vehicle.yaw_inertia': 0.09, 'vehicle.cog_to_front_axle': 0.20,
              'vehicle.cog_to_rear_axle': 0.14, 'vehicle.track_width': 0.28,
              'vehicle.wheel_radius': 0.055},
    'light': {'vehicle.mass': 2.0, 'vehicle.yaw_inertia': 0.02, 'vehicle.cog_to_front_axle': 0.12,
              'vehicle.cog_to_rear_axle': 0.13, 'vehicle.track_width': 0.20,
              'vehicle.wheel_radius': 0.04},
}
#: steering per steady corner at 3 m/s: gentle (a_y <= 0.8 m/s^2), moderate (<= 3.8)
INTENSITY = {'gentle': (0.007, -0.014, 0.021), 'moderate': (0.028, -0.065, 0.10)}


def _steady_corners(params, deltas, v0: float = 3.0, hold_s: float = 5.0):
    """Corners at held speed: per corner the equal torque that holds it (3 secant steps)."""
    from fourwd_sim.core.model.vehicle import free_rolling_state, VX, VY
    import numpy as np

    x = free_rolling_state(params, v0)
    inputs, t = [], 0.0
    tau = params.vehicle.rolling_resistance * params.vehicle.mass * 9.81 * 0.05 / 4
    for delta in (0.0,) + tuple(deltas):
        for _ in range(4):
            sc = parse_scenario({'duration': hold_s, 'output_rate': 100,
                                 'inputs': [{'t': 0.0, 'steering': delta,
                                             'torques': [tau] * 4}]})
            tr = simulate(params, sc, x0=x)
            v = np.hypot(tr.x[:, VX], tr.x[:, VY])
            acc = np.polyfit(tr.t[-200:], v[-200:], 1)[0]
            tau -= params.vehicle.mass * acc * params.front_static_radius / 4
        inputs.append({'t': t, 'steering': delta, 'torques': [tau] * 4})
        x, t = tr.x[-1], t + hold_s
    return parse_scenario({'initial_speed': v0, 'duration': t, 'output_rate': 100,
                           'inputs': inputs})


@pytest.mark.parametrize('surface', ['dry_asphalt', 'wet_asphalt'])
@pytest.mark.parametrize('intensity', sorted(INTENSITY))
@pytest.mark.parametrize('name', sorted(CARS))
def test_cornering_intervals_contain_the_truth(name, intensity, surface, tmp_path) -> None:
    """Three cars, two surfaces, gentle and moderate corners: no curvature bias."""
    from fourwd_sim.analysis.report import steady_segments
    from fourwd_sim.params.flat_keys import from_flat

    car = from_flat(CARS[name]).with_surface(surface)
    tr = simulate(car, _steady_corners(car, INTENSITY[intensity]))
    write_csv(tr, tmp_path / 'run.csv')
    series = series_from_csv(tmp_path / 'run.csv')
    rows = [r for r in steady_segments(series) if abs(r['delta_deg']) > 0.05]
    assert len(rows) == 3, rows
    a_y = max(abs(r['v'] * r['r']) for r in rows)
    assert (a_y <= 0.8) if intensity == 'gentle' else (2.0 <= a_y <= 3.8), a_y
    est = identify_series(series, car)
    for key in ('front_axle_cornering_stiffness', 'rear_axle_cornering_stiffness'):
        true, e = getattr(car, key), est[key]
        print(f'{name} {surface} {intensity} {key}: {e.value:.2f} +- {e.ci95:.2f} '
              f'(true {true:.2f}, {100 * (e.value - true) / true:+.2f} %)')
        assert abs(e.value - true) <= e.ci95, key          # the interval holds the truth
        assert e.ci95 <= 0.05 * true, key                  # and says something


def test_identify_uses_the_car_recorded_in_the_bag(tmp_path) -> None:
    """Without --params the bag's model_parameters are the car; the wrong file is far off."""
    import json

    from fourwd_sim.params.flat_keys import from_flat

    car = from_flat(CARS['heavy'])
    tr = simulate(car, _steady_corners(car, INTENSITY['gentle']))
    bag = write_trajectory_bag(tr, tmp_path / 'bag', params=car)

    def identify(*extra: str) -> tuple[dict, str]:
        out = tmp_path / f'e{len(extra)}.json'
        res = run_cli('identify', str(bag), '--out', str(tmp_path / 'p.yaml'), '--json', str(out),
                      *extra, timeout=120)
        assert res.returncode == 0, res.stderr
        return json.loads(out.read_text()), res.stderr

    doc, err = identify()
    assert "assumed (the bag's model_parameters): mass 5 kg" in err
    for key in ('front_axle_cornering_stiffness', 'rear_axle_cornering_stiffness'):
        e = doc[key]
        assert abs(e['value'] - getattr(car, key)) <= e['ci95'], key
    wrong, err = identify('--params', str(ROOT_CONFIG / 'model_car.yaml'))
    assert 'mass 3.5 kg' in err
    c_f = car.front_axle_cornering_stiffness
    assert wrong['front_axle_cornering_stiffness']['value'] < 0.85 * c_f


ROOT_CONFIG = __import__('pathlib').Path(__file__).resolve().parent.parent / 'config'


@pytest.mark.parametrize('surface', ['dry_asphalt', 'wet_asphalt', 'snow'])
@pytest.mark.parametrize('name', sorted(CARS))
def test_friction_slope_intervals_contain_the_truth(name, surface, tmp_path) -> None:
    from fourwd_sim.params.flat_keys import from_flat

    car = from_flat(CARS[name]).with_surface(surface)
    write_csv(simulate(car, parse_scenario(STRAIGHT)), tmp_path / 'run.csv')
    e = identify_series(series_from_csv(tmp_path / 'run.csv'), car)['tyre_initial_slope']
    true = car.tyre.initial_slope
    print(f'{name} {surface} friction slope {e.value:.3f} +- {e.ci95:.3f} (true {true:.3f})')
    assert abs(e.value - true) <= e.ci95
    assert e.ci95 <= 0.08 * true


def test_data_that_cannot_identify_anything_is_refused_in_one_line(chapter2_car, tmp_path):
    """Rolling straight at constant speed: no corners, no wheel slip."""
    sc = {'initial_speed': 2.0, 'duration': 4.0, 'output_rate': 100,
          'inputs': [{'t': 0.0, 'steering': 0.0, 'torques': [0.0] * 4}]}
    write_csv(simulate(chapter2_car, parse_scenario(sc)), tmp_path / 'run.csv')
    res = run_cli('identify', str(tmp_path / 'run.csv'), '--out', str(tmp_path / 'p.yaml'),
                  timeout=120)
    lines = res.stderr.strip().splitlines()
    assert res.returncode == 2 and len(lines) == 1, res.stderr
    assert 'nothing to identify' in lines[0] and 'no steady cornering' in lines[0]
    assert 'no straight acceleration' in lines[0]
    assert not (tmp_path / 'p.yaml').exists()


REALISTIC = ROOT_CONFIG / 'model_car_realistic.yaml'


def test_steady_corners_survive_speed_noise_and_their_intervals_widen(tmp_path) -> None:
    """1 mm/s RMS white noise on the measured speed left no steady segment at all."""
    import dataclasses

    import numpy as np

    from fourwd_sim.analysis.report import steady_segments

    car = load_params(REALISTIC)
    write_csv(simulate(car, _steady_corners(car, INTENSITY['gentle'])), tmp_path / 'run.csv')
    clean = series_from_csv(tmp_path / 'run.csv')
    rng = np.random.default_rng(3)
    noisy = dataclasses.replace(clean, vx=clean.vx + 1e-3 * rng.standard_normal(clean.vx.size),
                                vy=clean.vy + 1e-3 * rng.standard_normal(clean.vy.size))
    corners = [[r for r in steady_segments(s) if abs(r['delta_deg']) > 0.05]
               for s in (clean, noisy)]
    assert len(corners[1]) == len(corners[0]) >= 3
    widths = []
    for series in (clean, noisy):
        est = identify_series(series, car)
        for key in ('front_axle_cornering_stiffness', 'rear_axle_cornering_stiffness'):
            true, e = getattr(car, key), est[key]
            print(f'{key}: {e.value:.1f} +- {e.ci95:.1f} (true {true:.1f})')
            assert abs(e.value - true) <= e.ci95, key
            widths.append(e.ci95 / true)
    assert max(widths[2:]) < 0.1 and min(widths[2:]) > max(widths[:2])   # noise shows


def _dithered(scenario, amplitude_n_m: float, rng) -> dict:
    """Return the scenario's inputs every 10 ms, each torque plus uniform +-amplitude."""
    import numpy as np

    times, inputs = np.asarray(scenario.times), np.asarray(scenario.inputs)
    t = np.arange(0.0, scenario.duration, 0.01)
    u = inputs[np.searchsorted(times, t, side='right') - 1].copy()
    u[:, 1:5] += rng.uniform(-amplitude_n_m, amplitude_n_m, (t.size, 4))
    return {'initial_speed': scenario.initial_speed, 'duration': scenario.duration,
            'output_rate': 100,
            'inputs': [{'t': float(tk), 'steering': float(uk[0]),
                        'torques': [float(q) for q in uk[1:5]]} for tk, uk in zip(t, u)]}


@pytest.mark.parametrize('seed', [2, 4, 5])
@pytest.mark.parametrize('name', ['default', 'realistic'])
def test_a_dithered_torque_leaves_corners_whose_intervals_cover_the_truth(
        name, seed, tmp_path) -> None:
    """+-0.004 N m per wheel every 10 ms: segment means differ per wheel, a yaw moment."""
    import numpy as np

    car = load_params(REALISTIC) if name == 'realistic' else load_params(
        ROOT_CONFIG / 'model_car.yaml')
    sc = _dithered(_steady_corners(car, INTENSITY['gentle']), 0.004,
                   np.random.default_rng(seed))
    write_csv(simulate(car, parse_scenario(sc)), tmp_path / 'run.csv')
    est = identify_series(series_from_csv(tmp_path / 'run.csv'), car)
    for key in ('front_axle_cornering_stiffness', 'rear_axle_cornering_stiffness'):
        true, e = getattr(car, key), est[key]
        print(f'{name} seed {seed} {key}: {e.value:.2f} +- {e.ci95:.2f} (true {true:.2f})')
        assert abs(e.value - true) <= e.ci95, key        # missed by 2.5 % without the moment
        assert e.ci95 <= 0.01 * true, key


def test_the_friction_slope_of_a_car_whose_servo_is_off_centre(tmp_path) -> None:
    """The realistic car's 0.003 rad servo bias once meant "no straight acceleration"."""
    car = load_params(REALISTIC)
    assert car.steering_servo.bias == 0.003
    write_csv(simulate(car, parse_scenario(STRAIGHT)), tmp_path / 'run.csv')
    series = series_from_csv(tmp_path / 'run.csv')
    assert abs(series.steering).min() > 0.0029          # never straight, a gentle curve
    e = identify_series(series, car)['tyre_initial_slope']
    true = car.tyre.initial_slope
    print(f'friction slope {e.value:.3f} +- {e.ci95:.3f} (true {true:.3f})')
    assert abs(e.value - true) <= e.ci95 <= 0.05 * true


def test_the_noise_level_is_measured_from_the_signal_itself(rng) -> None:
    import numpy as np

    from fourwd_sim.analysis.report import local_slope, white_noise_sd

    t = np.arange(0.0, 20.0, 0.01)
    smooth = 3.0 + 0.2 * np.sin(0.5 * t) + np.where(t > 10.0, 0.5, 0.0)   # a step too
    noisy = smooth + 0.002 * rng.standard_normal(t.size)
    assert white_noise_sd(noisy) == pytest.approx(0.002, rel=0.1)
    assert white_noise_sd(smooth) < 1e-4
    slope, sd = local_slope(t, noisy)
    quiet = (t > 1.0) & (np.abs(t - 10.0) > 0.5) & (t < 19.0)
    err = slope[quiet] - 0.1 * np.cos(0.5 * t[quiet])
    assert np.std(err) == pytest.approx(sd, rel=0.2)                 # the slope's own noise


def _wheelspin(car, hold_s: float = 1.0) -> dict:
    """Straight, torque in steps from 0.3 to 1.5 of the peak's and back, braking too."""
    peak = car.tyre.peak_mu * car.wheel_loads[0] * car.static_radii[0]
    steps = (0.3, 0.6, 0.9, 1.05, 1.2, 1.5, 0.5, -0.5, -1.2, 0.3)
    return {'initial_speed': 2.0, 'duration': hold_s * len(steps) + 1.0, 'output_rate': 100,
            'inputs': [{'t': hold_s * k, 'steering': 0.0, 'torques': [f * peak] * 4}
                       for k, f in enumerate(steps)]}


@pytest.mark.parametrize('name, surface', [('default', 'snow'), ('default', 'wet_asphalt'),
                                           ('default', 'ice'), ('light', 'snow'),
                                           ('realistic', 'snow')])
def test_the_whole_tyre_curve_from_a_wheelspin_run_covers_the_truth(name, surface,
                                                                    tmp_path) -> None:
    from fourwd_sim.params.flat_keys import from_flat

    car = (load_params(ROOT_CONFIG / 'model_car_realistic.yaml') if name == 'realistic'
           else from_flat(CARS[name])).with_surface(surface)
    write_csv(simulate(car, parse_scenario(_wheelspin(car))), tmp_path / 'run.csv')
    notes: dict = {}
    est = identify_series(series_from_csv(tmp_path / 'run.csv'), car, notes=notes)
    t = car.tyre
    for key, true, scale in (('tyre.c1', t.c1, t.c1), ('tyre.c2', t.c2, t.c2),
                             ('tyre.c3', t.c3, t.c1),
                             ('tyre_initial_slope', t.initial_slope, t.initial_slope)):
        e = est[key]
        print(f'{name} {surface} {key} {e.value:.5g} +- {e.ci95:.3g} (true {true:.5g})')
        assert abs(e.value - true) <= e.ci95, key
        assert e.ci95 <= 0.05 * scale, key               # and says something
    assert 'tyre.c1..c3' not in notes


def test_a_run_that_never_passes_the_peak_is_a_reason_for_the_curve(car, tmp_path) -> None:
    write_csv(simulate(car, parse_scenario(STRAIGHT)), tmp_path / 'run.csv')
    notes: dict = {}
    est = identify_series(series_from_csv(tmp_path / 'run.csv'), car, notes=notes)
    assert not {'tyre.c1', 'tyre.c2', 'tyre.c3'} & set(est)
    assert 'tyre_initial_slope' in est                       # the slope still is
    assert notes['tyre.c1..c3'].startswith('no wheel slip past the friction peak (largest')


def test_identify_writes_the_curve_that_validate_and_the_nodes_take(tmp_path) -> None:
    import json

    from fourwd_sim.params.files import default_params

    car = default_params().with_surface('snow')
    write_csv(simulate(car, parse_scenario(_wheelspin(car))), tmp_path / 'run.csv')
    assumed = tmp_path / 'assumed.yaml'                      # the right car on dry asphalt
    assumed.write_text(yaml.safe_dump({'/**': {'ros__parameters': {
        'tyre.surface': 'dry_asphalt'}}}))
    res = run_cli('identify', str(tmp_path / 'run.csv'), '--params', str(assumed), '--out',
                  str(tmp_path / 'p.yaml'), '--json', str(tmp_path / 'e.json'), timeout=120)
    assert res.returncode == 0, res.stderr
    doc = json.loads((tmp_path / 'e.json').read_text())
    assert {'tyre.c1', 'tyre.c2', 'tyre.c3', 'friction_slope'} <= set(doc)
    # the slope is the curve's own: c1 c2 - c3
    c1, c2, c3 = (doc[f'tyre.c{i}']['value'] for i in (1, 2, 3))
    assert doc['friction_slope']['value'] == pytest.approx(c1 * c2 - c3, rel=1e-12)
    got = load_params(tmp_path / 'p.yaml').tyre
    assert (got.c1, got.c2, got.c3) == (c1, c2, c3)
    assert got.peak_mu == pytest.approx(car.tyre.peak_mu, rel=0.01)   # snow's, not dry's


def _shifted_arms(car, lf: float):
    """Return the car with its CoG moved to l_f (the wheelbase kept), for --lever-arms."""
    from dataclasses import replace

    wheelbase = car.vehicle.cog_to_front_axle + car.vehicle.cog_to_rear_axle
    return replace(car, vehicle=replace(car.vehicle, cog_to_front_axle=lf,
                                        cog_to_rear_axle=wheelbase - lf))


def _arms_truth(car) -> dict:
    return {'cog_to_front_axle': car.vehicle.cog_to_front_axle,
            'cog_to_rear_axle': car.vehicle.cog_to_rear_axle,
            'front_axle_cornering_stiffness': car.front_axle_cornering_stiffness,
            'rear_axle_cornering_stiffness': car.rear_axle_cornering_stiffness}


def test_lever_arms_and_stiffnesses_of_a_run_have_intervals_that_cover_them(
        chapter2_car, run) -> None:
    # the linear model's steady states gave -2.3 % +- 1.0 % and -3.3 % +- 0.7 % for the
    # stiffnesses, -0.5 % +- 0.4 % for l_f: the curve's curvature, not in the intervals
    _, csv = run
    est = identify_series(series_from_csv(csv), _shifted_arms(chapter2_car, 0.13),
                          fit_arms=True)
    for key, true in _arms_truth(chapter2_car).items():
        e = est[key]
        print(f'{key}: {e.value:.5g} +- {e.ci95:.3g} (true {true:.5g})')
        assert abs(e.value - true) <= e.ci95, key
        assert e.ci95 <= 0.05 * true, key


def _corners_at(car, speeds, deltas, path) -> None:
    """Steady corners at each speed in one CSV (time running on; the pose is not read)."""
    import numpy as np

    blocks, t0, header = [], 0.0, ''
    for v0 in speeds:
        tr = simulate(car, _steady_corners(car, tuple(np.array(deltas) * (3.0 / v0) ** 2),
                                           v0=v0))
        write_csv(tr, path)
        header = path.read_text().splitlines()[0]
        data = np.loadtxt(path, delimiter=',', skiprows=1)
        data[:, 0] += t0
        t0 = data[-1, 0] + 0.01
        blocks.append(data)
    np.savetxt(path, np.vstack(blocks), delimiter=',', header=header, comments='')


@pytest.mark.parametrize('intensity', sorted(INTENSITY))
@pytest.mark.parametrize('name', sorted(CARS))
def test_lever_arms_from_corners_at_two_speeds_cover_the_truth(name, intensity,
                                                               tmp_path) -> None:
    from fourwd_sim.params.flat_keys import from_flat

    car = from_flat(CARS[name])
    _corners_at(car, (2.0, 4.0), INTENSITY[intensity], tmp_path / 'run.csv')
    notes: dict = {}
    wrong = _shifted_arms(car, 0.4 * (car.vehicle.cog_to_front_axle
                                      + car.vehicle.cog_to_rear_axle))
    est = identify_series(series_from_csv(tmp_path / 'run.csv'), wrong, fit_arms=True,
                          notes=notes)
    for key, true in _arms_truth(car).items():
        if key not in est:               # with the arms free a stiffness may be refused
            assert key.endswith('stiffness') and 'lever arms fitted too' in notes[key], key
            continue
        e = est[key]
        print(f'{name} {intensity} {key}: {e.value:.5g} +- {e.ci95:.3g} (true {true:.5g})')
        assert abs(e.value - true) <= e.ci95, key
    for key in ('cog_to_front_axle', 'cog_to_rear_axle'):
        assert est[key].ci95 <= 0.05 * _arms_truth(car)[key], key


def test_lever_arms_from_corners_at_one_speed_are_a_reason(car, tmp_path) -> None:
    _corners_at(car, (3.0, 3.0), INTENSITY['moderate'], tmp_path / 'run.csv')
    notes: dict = {}
    est = identify_series(series_from_csv(tmp_path / 'run.csv'), car, fit_arms=True,
                          notes=notes)
    assert 'cog_to_front_axle' not in est
    assert 'at one speed the steady states do not tell l_f from l_r' in notes[
        'cog_to_front_axle']
    assert 'front_axle_cornering_stiffness' in est         # on the file's arms


def test_axles_whose_slopes_per_load_differ_are_a_model_limit(car) -> None:
    """One tyre curve for four wheels: a car with other tyres at the rear is said, not fitted."""
    from fourwd_sim.analysis.identify import axle_slopes_limit, Estimate

    c = car.tyre.initial_slope
    front, rear = 2 * car.front_wheel_load, 2 * car.rear_wheel_load
    same = {'front_axle_cornering_stiffness': Estimate(c * front, 0.01 * c * front),
            'rear_axle_cornering_stiffness': Estimate(c * rear, 0.01 * c * rear)}
    assert axle_slopes_limit(same, car) == ''
    other = dict(same, rear_axle_cornering_stiffness=Estimate(1.3 * c * rear, 0.01 * c * rear))
    said = axle_slopes_limit(other, car)
    assert said.startswith('the front and rear axles have different slopes per load')
    assert f'{c:.4g} +- ' in said and f'{1.3 * c:.4g} +- ' in said
    assert axle_slopes_limit({'front_axle_cornering_stiffness': same[
        'front_axle_cornering_stiffness']}, car) == ''          # one axle: nothing to say
