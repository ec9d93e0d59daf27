"""The one parameter schema, files read as rcl reads them, hostile files, failures (no ROS)."""
from __future__ import annotations

import json
import math
from pathlib import Path
import subprocess

from cli_run import run_cli
from fourwd_sim.core.loop.scenario import MAX_SCENARIO_BYTES
from fourwd_sim.errors import ParameterError
from fourwd_sim.params.files import default_params, load_params, read_params_file
from fourwd_sim.params.flat_keys import from_flat, to_flat
from fourwd_sim.params.groups import MODEL_SPECS
from fourwd_sim.params.node_settings import ALL_SPECS, NODE_SPECS
from fourwd_sim.params.rcl_yaml import MAX_DEPTH, rcl_scalar
from fourwd_sim.params.surfaces import SURFACES
import numpy as np
from numpy.testing import assert_allclose
import pytest

ROOT = Path(__file__).resolve().parent.parent


def cli(*args: str, timeout: float = 60.0) -> subprocess.CompletedProcess:
    """Run ``fourwd-sim ARGS`` in this process (test_cli.py runs the entry point)."""
    return run_cli(*args, timeout=timeout)


def one_line_error(res: subprocess.CompletedProcess, code: int, needle: str) -> None:
    lines = res.stderr.strip().splitlines()
    assert res.returncode == code, res.stderr[-2000:]
    assert len(lines) == 1 and 'Traceback' not in res.stderr, res.stderr[-2000:]
    assert needle in lines[0], lines[0]


# -- the schema -------------------------------------------------------------

def test_no_file_and_the_shipped_file_are_the_same_car() -> None:
    assert default_params() == from_flat({})


def test_every_key_has_unit_text_and_a_default_that_passes_its_own_check() -> None:
    for spec in ALL_SPECS.values():
        assert spec.description, spec.key
        assert spec.check(spec.default) == spec.default or spec.default is None, spec.key
    # a key read by several nodes is one spec: same type, range and meaning
    for name, specs in NODE_SPECS.items():
        for s in specs:
            assert ALL_SPECS[s.key] is s, (name, s.key)


def test_docs_list_every_parameter_as_the_schema_says() -> None:
    from fourwd_sim.cli import parameters_markdown

    assert (ROOT / 'docs' / 'parameters.md').read_text() == parameters_markdown(), (
        'docs/parameters.md is stale: fourwd-sim params --markdown > docs/parameters.md')


def test_every_model_key_round_trips_through_a_file(tmp_path) -> None:
    """Each model key, set to a non-default value in a file, reaches the model."""
    body = ['/**:', '  ros__parameters:']
    flat = {}
    for s in MODEL_SPECS:
        if s.key.startswith('tyre.'):
            continue
        if s.kind == 'string':
            value = s.choices[-1]
        elif s.key == 'vehicle.yaw_inertia':
            value = 0.05
        else:
            lo, hi = s.low, s.high
            value = round(lo + 0.37 * (hi - lo), 6) if s.default is None else s.default * 0.9
        flat[s.key] = value
        body.append(f'    {s.key}: {value}')
    body += ['    tyre.c1: 1.1', '    tyre.c2: 30.0', '    tyre.c3: 0.4']
    p = tmp_path / 'all.yaml'
    p.write_text('\n'.join(body) + '\n')
    got = to_flat(load_params(p))
    for key, value in flat.items():
        assert got[key] == pytest.approx(value), key
    assert (got['tyre.c1'], got['tyre.c2'], got['tyre.c3']) == (1.1, 30.0, 0.4)


def test_sections_follow_rcl_the_cli_is_the_simulator(tmp_path) -> None:
    p = tmp_path / 'p.yaml'
    p.write_text('/**:\n  ros__parameters:\n    vehicle: {mass: 3.0}\n    initial_speed: 1.0\n'
                 'simulator:\n  ros__parameters:\n    vehicle: {mass: 4.0}\n'
                 'controller:\n  ros__parameters:\n    vehicle: {mass: 5.0}\n')
    assert load_params(p).vehicle.mass == 4.0
    assert load_params(p, 'controller').vehicle.mass == 5.0
    assert load_params(p, 'reference_model').vehicle.mass == 3.0
    assert read_params_file(p)['initial_speed'] == 1.0


# -- numbers as rcl reads them ------------------------------------------------

@pytest.mark.parametrize('text, quoted, value', [
    ('1e-05', False, 1e-05), ('1.0e3', False, 1000.0), ('3', False, 3), ('0x10', False, 16),
    ('017', False, 15), ('08', False, 8.0), ('-0', False, 0), ('.5', False, 0.5),
    ('yes', False, True), ('Off', False, False), ('.inf', False, math.inf),
    ('-.Inf', False, -math.inf), ('1e400', False, '1e400'), ('1_000', False, '1_000'),
    ('9223372036854775808', False, 9.223372036854776e18), ('3', True, '3'),
    ('true', True, 'true'), ('~', False, '~'),
])
def test_scalars_are_typed_as_rcl_types_them(text, quoted, value) -> None:
    got = rcl_scalar(text, quoted)
    assert type(got) is type(value) and got == value, (text, got)


def test_cli_reads_exponent_numbers_as_the_nodes_do(tmp_path) -> None:
    """Read 1e-05 as a double, as rcl (and so the nodes) do; PyYAML reads a string."""
    p = tmp_path / 'p.yaml'
    p.write_text('/**:\n  ros__parameters:\n    vehicle:\n      wheel_inertia: 1e-05\n'
                 '      tyre_vertical_stiffness: 2e4\n')
    v = load_params(p).vehicle
    assert (v.wheel_inertia, v.tyre_vertical_stiffness) == (1e-05, 2e4)


def test_a_typo_is_an_error_naming_the_closest_key(tmp_path) -> None:
    p = tmp_path / 'p.yaml'
    p.write_text('/**:\n  ros__parameters:\n    vehicle: {mas: 3.0}\n')
    with pytest.raises(ParameterError, match=r'vehicle\.mas: unknown parameter \(did you mean '
                                             r"'vehicle\.mass'\?\)"):
        load_params(p)
    scen = tmp_path / 's.yaml'
    scen.write_text('duration: 0.1\n')
    one_line_error(cli('simulate', '--params', str(p), '--scenario', str(scen), '--out',
                       str(tmp_path / 'o.csv')), 2, "did you mean 'vehicle.mass'")


def test_values_out_of_the_envelope_are_refused(tmp_path) -> None:
    for key, value, needle in (('vehicle.wheel_inertia', 1e-8, 'must be >= 1e-05'),
                               ('vehicle.yaw_inertia', 1e-6, 'must be >= 0.001'),
                               ('tyre.c2', 1e12, 'must be <= 500')):
        flat = {key: value} | ({'tyre.c1': 1.0, 'tyre.c3': 0.1} if key == 'tyre.c2' else {})
        with pytest.raises(ParameterError, match=f'{key}: {needle}'):
            from_flat(flat)
    with pytest.raises(ParameterError, match=r'J_z / \(m l_f l_r\) = 0\.00'):
        from_flat({'vehicle.mass': 20.0, 'vehicle.yaw_inertia': 0.002})
    with pytest.raises(ParameterError, match=r'vehicle\.wheel_inertia: J_w / \(m_wheel r_0\^2\)'):
        from_flat({'vehicle.mass': 20.0, 'vehicle.yaw_inertia': 0.5, 'vehicle.wheel_radius': 0.2,
                   'vehicle.wheel_inertia': 1e-5})


def test_the_integrator_converges_everywhere_in_the_envelope(rng) -> None:
    """Random cars in the schema's box (a third at its faces), torques far past friction."""
    from fourwd_sim.core.solver.integrator import BatchIntegrator, S_FAILURES
    from fourwd_sim.params.groups import VEHICLE_SPECS
    from fourwd_sim.core.model.vehicle import free_rolling_state, OMEGA_FL

    fixed = {'vehicle.max_steering_angle', 'vehicle.max_wheel_torque', 'vehicle.gravity'}
    cars = []
    while len(cars) < 150:
        flat: dict = {}
        for s in VEHICLE_SPECS:
            if s.key not in fixed:
                r = rng.uniform()
                flat[s.key] = (s.low * 1.000001 + 1e-9 if r < 0.15 else s.high if r < 0.3
                               else float(np.exp(rng.uniform(np.log(s.low), np.log(s.high))))
                               if s.low > 0 else rng.uniform(s.low, s.high))
        if rng.uniform() < 0.5:
            flat['tyre.surface'] = list(SURFACES)[rng.integers(len(SURFACES))]
        else:
            flat.update({'tyre.c1': rng.uniform(0.01, 2.0), 'tyre.c3': rng.uniform(0.0, 1.0),
                         'tyre.c2': float(10 ** rng.uniform(np.log10(5), np.log10(500)))})
        try:
            cars.append(from_flat(flat))
        except ParameterError:
            continue    # outside the cross-key checks: not in the envelope
    n = len(cars)
    x0 = np.stack([free_rolling_state(q, v) for q, v in zip(cars, rng.uniform(-5, 30, n))])
    x0[:, OMEGA_FL:OMEGA_FL + 4] *= rng.uniform(0.0, 2.0, (n, 4))
    batch = BatchIntegrator(cars, x0)
    for _ in range(20):
        batch.u[:, 0] = rng.uniform(-1.5, 1.5, n)
        batch.u[:, 1:] = rng.uniform(-20.0, 20.0, (n, 4))    # the torque limit's range
        batch.advance(100)
    assert np.all(np.isfinite(batch.x))
    assert batch.stats[:, S_FAILURES].sum() == 0


# -- hostile files: one line, exit 2, quickly ---------------------------------

def _params_case(tmp_path: Path, name: str, data: bytes) -> subprocess.CompletedProcess:
    p = tmp_path / name
    p.write_bytes(data)
    scen = tmp_path / 'ok.yaml'
    scen.write_text('duration: 0.1\n')
    return cli('simulate', '--params', str(p), '--scenario', str(scen), '--out',
               str(tmp_path / 'o.csv'), timeout=30)


LAUGHS = ('/**:\n  ros__parameters:\n    a: &a ["lol","lol","lol","lol","lol","lol","lol"]\n'
          + ''.join(f'    {c}: &{c} [*{p},*{p},*{p},*{p},*{p},*{p},*{p},*{p},*{p}]\n'
                    for p, c in zip('abcdefgh', 'bcdefghi')))


@pytest.mark.parametrize('name, data, needle', [
    ('laughs.yaml', LAUGHS.encode(), 'anchors and aliases are not allowed'),
    ('big_int.yaml', b'/**:\n  ros__parameters:\n    vehicle: {mass: 1' + b'0' * 400 + b'}\n',
     'vehicle.mass: must be a number'),
    ('latin1.yaml', '/**:\n  ros__parameters:\n    # Gr\xf6\xdfe\n'.encode('latin-1'),
     'not UTF-8'),
    ('deep.yaml', b'/**:\n  ros__parameters:\n    a: ' + b'[' * 100 + b']' * 100 + b'\n',
     f'nested deeper than {MAX_DEPTH} levels'),
    ('deeper.yaml', b'a: ' + b'[' * 100_000 + b']' * 100_000 + b'\n', 'not valid YAML'),
    ('huge.yaml', b'# ' + b'x' * (1024 ** 2 + 10) + b'\n', 'larger than the 1 MiB limit'),
    ('tag.yaml', b'/**:\n  ros__parameters:\n    a: !!python/object:os.system x\n',
     'YAML tags'),
    ('missing.yaml', None, 'cannot read parameters file'),
])
def test_hostile_parameter_files(tmp_path, name, data, needle) -> None:
    if data is None:
        res = cli('simulate', '--params', str(tmp_path / name), '--scenario', 'x', '--out', 'o')
    else:
        res = _params_case(tmp_path, name, data)
    one_line_error(res, 2, needle)
    assert name in res.stderr


@pytest.mark.parametrize('name, make, needle', [
    ('big.yaml', lambda: b'duration: 1\n#' + b'x' * MAX_SCENARIO_BYTES, 'larger than the 16 MiB'),
    ('big.json', lambda: b' ' * (MAX_SCENARIO_BYTES + 1), 'larger than the 16 MiB'),
    ('deep.json', lambda: b'[' * 200_000 + b']' * 200_000, 'not valid JSON'),
    ('overflow.json', lambda: b'{"duration": 1' + b'0' * 400 + b'}', 'duration: must be a finite'),
    ('laughs.yaml', lambda: b'duration: &d 1\noutput_rate: *d\n', 'anchors and aliases'),
    ('bytes.yaml', lambda: b'duration: 1\n\xff\xfe\n', 'not UTF-8'),
])
def test_hostile_scenarios(tmp_path, name, make, needle) -> None:
    p = tmp_path / name
    p.write_bytes(make())
    res = cli('simulate', '--scenario', str(p), '--out', str(tmp_path / 'o.csv'), timeout=30)
    one_line_error(res, 2, needle)
    assert not (tmp_path / 'o.csv').exists()


# -- offline simulate: the node's car ------------------------------------------

def _run(tmp_path: Path, scenario: dict, params: Path | None = None, tag: str = 'a') -> np.ndarray:
    s = tmp_path / f'{tag}.json'
    s.write_text(json.dumps(scenario))
    out = tmp_path / f'{tag}.csv'
    args = ['simulate', '--scenario', str(s), '--out', str(out)]
    if params is not None:
        args += ['--params', str(params)]
    res = cli(*args)
    assert res.returncode == 0, res.stderr
    return np.loadtxt(out, delimiter=',', skiprows=1)


def test_simulate_clamps_commands_to_the_car_limits(tmp_path, car) -> None:
    sc = {'initial_speed': 2.0, 'duration': 1.0, 'output_rate': 100,
          'inputs': [{'t': 0.0, 'steering': 1.2, 'torques': [500.0, -500.0, 0.1, 0.1]}]}
    big = _run(tmp_path, sc, tag='big')
    lim = car.vehicle.max_wheel_torque
    sc['inputs'][0] = {'t': 0.0, 'steering': car.vehicle.max_steering_angle,
                       'torques': [lim, -lim, 0.1, 0.1]}
    at_limit = _run(tmp_path, sc, tag='lim')
    assert_allclose(big, at_limit, rtol=0, atol=0)   # the same car, bit for bit
    assert big[0, 13] == car.vehicle.max_steering_angle and big[0, 14] == lim


def test_initial_speed_from_the_file_unless_the_scenario_gives_one(tmp_path) -> None:
    p = tmp_path / 'p.yaml'
    p.write_text('/**:\n  ros__parameters:\n    initial_speed: 2.5\n')
    sc = {'duration': 0.1, 'output_rate': 100}
    assert _run(tmp_path, sc, p, 'file')[0, 4] == pytest.approx(2.5)
    assert _run(tmp_path, sc | {'initial_speed': 1.0}, p, 'scen')[0, 4] == pytest.approx(1.0)


def test_failed_steps_exit_3_and_leave_no_csv(tmp_path, monkeypatch, capsys) -> None:
    """The CLI's handling of a non-converged run (the counter itself: test_core_integrator)."""
    from fourwd_sim import cli as cli_mod
    from fourwd_sim.core.loop import scenario
    from fourwd_sim.core.solver.integrator import S_FAILURES

    real = scenario.simulate

    def failing(*args, **kw):
        tr = real(*args, **kw)
        tr.stats[S_FAILURES] = 7
        return tr

    monkeypatch.setattr(scenario, 'simulate', failing)
    s = tmp_path / 's.yaml'
    s.write_text('duration: 0.5\n')
    out = tmp_path / 'o.csv'
    assert cli_mod.main(['simulate', '--scenario', str(s), '--out', str(out)]) == 3
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and '7 of 500 integrator steps did not converge' in err[0]
    assert not out.exists()


def test_the_realistic_file_turns_every_effect_on_for_every_node() -> None:
    from fourwd_sim.core.solver.actuators import is_ideal
    from fourwd_sim.params.files import load_sensors, node_setting

    path = ROOT / 'config' / 'model_car_realistic.yaml'
    for node in NODE_SPECS:
        read_params_file(path, node)           # every node reads it without complaint
    p = load_params(path)
    ideal = default_params()
    assert not is_ideal(p) and p.vehicle.cog_height > 0.0
    assert p.motor.stall_torque < math.inf and p.steering_servo.rate_limit < math.inf
    # the same car otherwise: only what the real car adds differs
    assert from_flat({k: v for k, v in to_flat(p).items()
                      if not k.startswith('actuators.')
                      and k not in ('vehicle.cog_height',
                                    'vehicle.roll_stiffness_front_share')}) == ideal
    sensors = load_sensors(path)
    assert sensors is not None and sensors.imu.gyro_noise > 0.0
    assert node_setting(read_params_file(path, 'controller'), 'feedback', 'controller') \
        == 'sensors'
    assert load_sensors(ROOT / 'config' / 'model_car.yaml') is None


def test_integer_ranges_print_as_integers() -> None:
    text = (ROOT / 'docs' / 'parameters.md').read_text()
    key = '| `sensors.encoder.ticks_per_rev`'
    row = next(ln for ln in text.splitlines() if ln.startswith(key))
    assert '[1, 1048576]' in row and 'e+' not in row
