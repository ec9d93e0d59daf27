"""The fourwd-sim command line: pinned interfaces and one-line errors."""
from __future__ import annotations

import json
from pathlib import Path
import subprocess
import sys

from cli_run import run_cli
from fourwd_sim.entry import NODE_MODULES
import numpy as np
from numpy.testing import assert_allclose
import pytest

HEADER = 't,x,y,yaw,v,beta,yaw_rate,omega_fl,omega_fr,omega_rl,omega_rr'


def cli(*args: str, process: bool = False) -> subprocess.CompletedProcess:
    """Run ``fourwd-sim ARGS`` in this process (``process``: through the entry point)."""
    return run_cli(*args, process=process, timeout=120)


def test_simulate_yaml_and_json(tmp_path) -> None:
    sc = {'initial_speed': 2.0, 'duration': 2.0, 'output_rate': 50,
          'inputs': [{'t': 0.0, 'steering': 0.0, 'torques': [0.05] * 4},
                     {'t': 1.0, 'steering': 0.1, 'torques': [0.05] * 4}]}
    (tmp_path / 's.json').write_text(json.dumps(sc))
    import yaml
    (tmp_path / 's.yaml').write_text(yaml.safe_dump(sc))
    outs = []
    for name in ('s.json', 's.yaml'):
        res = cli('simulate', '--scenario', str(tmp_path / name), '--out',
                  str(tmp_path / f'{name}.csv'), process=True)
        assert res.returncode == 0, res.stderr
        text = (tmp_path / f'{name}.csv').read_text()
        assert text.startswith(HEADER + ',vx,vy,steering,')
        outs.append(np.loadtxt(tmp_path / f'{name}.csv', delimiter=',', skiprows=1))
    a = outs[0]
    assert a.shape[0] == 101
    assert_allclose(a[:, 0], np.arange(101) * 0.02, atol=1e-12)
    assert a[-1, 4] > 2.0 and a[-1, 6] > 0.3     # accelerated, turning left
    assert_allclose(outs[0], outs[1])


#: The columns "the car's state, honestly" appended, in this order (pinned).
APPENDED = ('steering_cmd,tau_cmd_fl,tau_cmd_fr,tau_cmd_rl,tau_cmd_rr,'
            'lifted_fl,lifted_fr,lifted_rl,lifted_rr')


def test_the_csv_has_what_the_car_gets_and_the_commands_after_it(tmp_path, config_dir) -> None:
    # the realistic car at 11 m/s asks 0.6 N m its motors cannot give there, with a tall
    # CoG in a hard left turn: tau_* is the delivered torque, the command comes at the end
    import yaml

    params = yaml.safe_load((config_dir / 'model_car_realistic.yaml').read_text())
    params['/**']['ros__parameters']['vehicle'].update(
        cog_height=0.06, roll_stiffness_front_share=0.9)
    params['/**']['ros__parameters']['tyre'] = {'c1': 1.9, 'c2': 23.99, 'c3': 0.52}   # grippy
    (tmp_path / 'tall.yaml').write_text(yaml.safe_dump(params))
    sc = {'initial_speed': 11.0, 'duration': 1.0,
          'inputs': [{'t': 0.0, 'steering': 0.0, 'torques': [0.6] * 4},
                     {'t': 0.2, 'steering': 0.35}]}
    (tmp_path / 's.yaml').write_text(yaml.safe_dump(sc))
    res = cli('simulate', '--params', str(tmp_path / 'tall.yaml'), '--scenario',
              str(tmp_path / 's.yaml'), '--out', str(tmp_path / 'o.csv'))
    assert res.returncode == 0, res.stderr
    head = (tmp_path / 'o.csv').read_text().splitlines()[0]
    assert head.endswith(',' + APPENDED)
    cols = head.split(',')
    a = np.loadtxt(tmp_path / 'o.csv', delimiter=',', skiprows=1)
    col = {n: a[:, i] for i, n in enumerate(cols)}
    assert np.all(col['tau_cmd_fl'][1:] == 0.6)
    assert np.all(col['tau_fl'][5:] < 0.3)                      # the envelope at 11 m/s
    assert np.all(col['steering_cmd'][col['t'] >= 0.2] == 0.35)
    late = col['t'] > 0.25                                      # the servo still turning
    assert np.all(np.abs(col['steering'] - col['steering_cmd'])[col['t'] < 0.25] > 1e-3)
    assert np.any(col['lifted_fl'][late] == 1.0)                # the inner front wheel
    assert set(np.unique(np.column_stack([col[f'lifted_{w}'] for w in
                                          ('fl', 'fr', 'rl', 'rr')]))) <= {0.0, 1.0}
    assert np.all(col['lifted_fr'] == 0.0)
    lifted = col['lifted_fl'] == 1.0
    assert np.all(col['fz_fl'][lifted] == 0.0)


def test_linear_steady_state_bounds_the_speed(config_dir) -> None:
    for speed in ('1e308', '0', '-1', 'nan', '31'):
        res = cli('linear-steady-state', '--speed', speed, '--steering-deg', '5')
        assert res.returncode == 2, (speed, res.stdout)
        assert res.stderr.count('\n') == 1 and '--speed' in res.stderr, res.stderr
    assert cli('linear-steady-state', '--speed', '30', '--steering-deg', '5').returncode == 0


def test_linear_steady_state_json(config_dir) -> None:
    res = cli('linear-steady-state', '--params', str(config_dir / 'seed_tables.yaml'),
              '--speed', '10', '--steering-deg', '10', '--json', process=True)
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)
    assert set(out) == {'beta_deg', 'yaw_rate', 'alpha_front_deg', 'alpha_rear_deg'}
    assert_allclose([out['beta_deg'], out['yaw_rate']], [3.608, 1.341], rtol=5e-3)


def test_bad_files_give_one_line_and_exit_2(tmp_path) -> None:
    bad = tmp_path / 'bad.yaml'
    cases = {
        'duration: -1\n': 'duration',
        'duration: 1\ninputs: [{t: 0, torques: [1, 2]}]\n': 'torques',
        '[unclosed\n': 'not valid YAML',
        'duration: 1\nspeed: 3\n': "unknown key 'speed'",
    }
    for body, needle in cases.items():
        bad.write_text(body)
        res = cli('simulate', '--scenario', str(bad), '--out', str(tmp_path / 'o.csv'))
        assert res.returncode == 2
        lines = res.stderr.strip().splitlines()
        assert len(lines) == 1 and needle in lines[0] and 'Traceback' not in res.stderr
    params = tmp_path / 'p.yaml'
    from fourwd_sim import config_path
    params.write_text(config_path('model_car.yaml').read_text().replace('mass: 3.5', 'mass: -3'))
    bad.write_text('duration: 1\n')
    res = cli('simulate', '--params', str(params), '--scenario', str(bad), '--out',
              str(tmp_path / 'o.csv'))
    assert res.returncode == 2 and 'vehicle.mass' in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1


@pytest.mark.parametrize('name', sorted(NODE_MODULES))
def test_every_executable_answers_help_and_version_without_starting(tmp_path, name) -> None:
    # recorder --help used to start recording into the working directory; a node that
    # started here would be refused (FOURWD_NODES_FORBIDDEN) with exit code 2
    exe = Path(sys.executable).parent / name
    for flag, needle in (('--help', f'usage: {name} '), ('--version', f'{name} (fourwd_sim) ')):
        res = subprocess.run([str(exe), flag], capture_output=True, text=True, timeout=60,
                             cwd=tmp_path)
        assert res.returncode == 0, res.stderr
        assert res.stdout.startswith(needle), res.stdout
    assert 'fourwd-sim params --node' in subprocess.run(
        [str(exe), '-h', '--ros-args', '-p', 'x:=1'], capture_output=True, text=True,
        timeout=60, cwd=tmp_path).stdout
    assert list(tmp_path.iterdir()) == []          # no bag, no log: nothing started


def test_up_checks_the_file_before_it_starts_anything(tmp_path) -> None:
    # a typo used to leave a node on defaults, "connected", its warning only in a log file
    bad = tmp_path / 'typo.yaml'
    bad.write_text('/**:\n  ros__parameters:\n    vehicle:\n      mas: 4.0\n')
    res = cli('up', '--params', str(bad))
    assert res.returncode == 2, res.stdout + res.stderr
    assert res.stderr.count('\n') == 1 and 'vehicle.mas' in res.stderr, res.stderr
    assert 'vehicle.mass' in res.stderr                  # the closest known key
    assert 'connected' not in res.stdout
