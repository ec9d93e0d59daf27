"""
``fourwd-sim study`` on real Dask clusters on 127.0.0.1: specs, equality, resume, Sobol.

Every cluster here is a real scheduler with worker processes (a LocalCluster, or
``dask scheduler`` and ``dask worker`` started by the test), listening on 127.0.0.1 only.
"""
from __future__ import annotations

import json
import math
import os
from pathlib import Path
import signal
import subprocess
import sys
import time

from cli_run import run_cli
from fourwd_sim.analysis.study.measures import ishigami_indices
from fourwd_sim.analysis.study.spec import load_study, StudyError
import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
BIN = Path(sys.executable).parent
CONFIG = ROOT / 'config'


def read_results(path: Path) -> dict:
    """
    Read a results.parquet into columns.

    pyarrow is imported here, not at collection: a process that forks later (flake8's pool
    in test_lint) must not carry its threads.
    """
    import pyarrow.parquet as pq

    return pq.read_table(path).to_pydict()


def spec(tmp_path: Path, text: str, name: str = 'spec.yaml') -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def study_cli(*args: str, timeout: float = 600, **kw) -> subprocess.CompletedProcess:
    return subprocess.run([str(BIN / 'fourwd-sim'), 'study', *args], capture_output=True,
                          text=True, timeout=timeout, **kw)


GRID = f"""params: {CONFIG / 'model_car.yaml'}
vary:
  vehicle.cog_height: {{from: 0.02, to: 0.04, steps: 2}}
surfaces: [dry_asphalt]
speeds: [0.5, 2.25, 4.0]
measures: [limits]
max_side_slip_deg: 5.0
"""


@pytest.mark.parametrize('text, words', [
    ('params: P\nvary: {vehicle.mass: {from: 1, to: 2, steps: 2}}\nspeeds: [1]\n'
     'measures: [limits]\ncolour: red\n', 'colour: unknown key'),
    ('params: P\nvary: {vehicle.mass: {from: -1, to: 2, steps: 2}}\nspeeds: [1]\n'
     'measures: [limits]\n', 'outside the schema'),
    ('params: P\nvary: {vehicle.mass: {from: 1, to: 2, steps: 1}}\nspeeds: [1]\n'
     'measures: [limits]\n', 'steps: must be an integer >= 2'),
    ('params: P\nvary: {vehicle.mass: {from: 1, to: 2}}\nsample: {method: sobol, n: 100}\n'
     'speeds: [1]\nmeasures: [limits]\n', 'power of 2'),
    ('params: P\nvary: {tyre.surface: {from: 1, to: 2, steps: 2}}\nspeeds: [1]\n'
     'measures: [limits]\n', 'surfaces are conditions'),
    ('params: P\nvary: {front_axle_load_share: {from: 0.4, to: 0.6, steps: 2}, '
     'vehicle.cog_to_front_axle: {from: 0.1, to: 0.2, steps: 2}}\nspeeds: [1]\n'
     'measures: [limits]\n', 'together with vehicle.cog_to_front_axle'),
    ('params: P\nvary: {vehicle.mass: {from: 1, to: 2, steps: 2}}\nspeeds: [1]\n'
     'measures: [limits, handling]\n', "unknown measure 'handling'"),
    ('params: P\nvary: {vehicle.masss: {from: 1, to: 2, steps: 2}}\nspeeds: [1]\n'
     'measures: [limits]\n', 'vary.vehicle.masss: unknown model key'),
])
def test_a_bad_spec_fails_in_one_line_before_any_work(tmp_path, text, words) -> None:
    path = spec(tmp_path, text.replace('params: P', f"params: {CONFIG / 'model_car.yaml'}"))
    with pytest.raises(StudyError, match=words):
        load_study(path)
    res = study_cli(str(path), '--out', str(tmp_path / 'out'), timeout=120)
    assert res.returncode == 2 and len(res.stderr.strip().splitlines()) == 1, res.stderr
    assert not (tmp_path / 'out').exists()                       # nothing started


def test_a_car_the_schema_refuses_fails_the_whole_spec(tmp_path) -> None:
    # l_f and J_z varied together: some combination leaves J_z / (m l_f l_r) out of range
    path = spec(tmp_path, f"""params: {CONFIG / 'model_car.yaml'}
vary:
  vehicle.cog_to_front_axle: {{from: 0.02, to: 0.2, steps: 3}}
  vehicle.yaw_inertia: {{from: 0.001, to: 1.0, steps: 3}}
surfaces: [dry_asphalt]
speeds: [2.0]
measures: [limits]
""")
    with pytest.raises(StudyError, match=r'car \d+ \(vehicle.cog_to_front_axle = .*refused'):
        load_study(path)


@pytest.mark.slow
def test_a_grid_equals_limits_row_for_row(tmp_path) -> None:
    car = tmp_path / 'car.yaml'
    base = (CONFIG / 'model_car.yaml').read_text()
    assert 'cog_height' not in base
    car.write_text(base.replace('      mass:', '      cog_height: 0.02\n      mass:', 1))
    lim = subprocess.run([str(BIN / 'fourwd-sim'), 'limits', '--params', str(car), '--surface',
                          'dry_asphalt', '--speeds', '3', '--max-speed', '4', '--out',
                          str(tmp_path / 'lim')], capture_output=True, text=True, timeout=300)
    assert lim.returncode == 0, lim.stderr
    lines = (tmp_path / 'lim' / 'limits_dry_asphalt.csv').read_text().splitlines()
    header = lines[0].split(',')
    res = study_cli(str(spec(tmp_path, GRID)), '--out', str(tmp_path / 'out'), '--workers', '2')
    assert res.returncode == 0, res.stderr
    table = read_results(tmp_path / 'out' / 'results.parquet')
    rows = [i for i in range(len(table['car'])) if table['car'][i] == 0]
    assert [table['speed'][i] for i in rows] == [0.5, 2.25, 4.0]
    for line, i in zip(lines[1:], rows):
        for name, text in zip(header, line.split(',')):
            got = table[name][i]
            if isinstance(got, str) or name == 'max_steering_uncertain':
                assert str(got) == text, name
            elif got is None:
                assert text == 'nan', name
            else:
                assert f'{got:.6g}' == text, (name, got, text)
    assert (tmp_path / 'out' / 'report.md').is_file()
    assert any(p.name.startswith('map_') for p in (tmp_path / 'out').iterdir()) is False
    assert any(p.name.startswith('lines_') for p in (tmp_path / 'out').iterdir())


@pytest.mark.slow
def test_one_and_two_workers_give_the_same_bytes(tmp_path) -> None:
    path = spec(tmp_path, GRID.replace('speeds: [0.5, 2.25, 4.0]', 'speeds: [3.0]'))
    out = {}
    for n in ('1', '2'):
        res = study_cli(str(path), '--out', str(tmp_path / n), '--workers', n)
        assert res.returncode == 0, res.stderr
        out[n] = (tmp_path / n / 'results.parquet').read_bytes()
    assert out['1'] == out['2']
    # a changed spec in the same directory is refused, unless --force
    other = spec(tmp_path, GRID.replace('speeds: [0.5, 2.25, 4.0]', 'speeds: [2.0]'), 'b.yaml')
    res = study_cli(str(other), '--out', str(tmp_path / '1'), timeout=120)
    assert res.returncode == 2 and 'another spec' in res.stderr


def _dask(*args: str, **kw) -> subprocess.Popen:
    return subprocess.Popen([str(BIN / 'dask'), *args], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True, **kw)


@pytest.mark.slow
def test_an_external_scheduler_gives_the_same_results(tmp_path) -> None:
    path = spec(tmp_path, GRID.replace('speeds: [0.5, 2.25, 4.0]', 'speeds: [3.0]'))
    local = study_cli(str(path), '--out', str(tmp_path / 'local'), '--workers', '1')
    assert local.returncode == 0, local.stderr
    sched_file = tmp_path / 'scheduler.json'
    env = dict(os.environ, NUMBA_NUM_THREADS='1')
    sched = _dask('scheduler', '--host', '127.0.0.1', '--port', '0', '--no-dashboard',
                  '--scheduler-file', str(sched_file))
    worker = None
    try:
        deadline = time.monotonic() + 60
        while not sched_file.is_file() and time.monotonic() < deadline:
            time.sleep(0.1)
        address = json.loads(sched_file.read_text())['address']
        assert address.startswith('tcp://127.0.0.1:')
        worker = _dask('worker', address, '--nworkers', '1', '--nthreads', '1', '--host',
                       '127.0.0.1', '--no-dashboard', env=env)
        res = study_cli(str(path), '--out', str(tmp_path / 'ext'), '--scheduler', address)
        assert res.returncode == 0, res.stderr
    finally:
        for p in (worker, sched):
            if p is not None:
                os.killpg(p.pid, signal.SIGTERM)
                p.wait(30)
    assert (tmp_path / 'ext' / 'results.parquet').read_bytes() == \
        (tmp_path / 'local' / 'results.parquet').read_bytes()


def _children(pid: int) -> set[int]:
    out = set()
    for d in Path('/proc').iterdir():
        if d.name.isdigit():
            try:
                stat = (d / 'stat').read_text()
            except OSError:
                continue
            if int(stat.rsplit(')', 1)[1].split()[1]) == pid:
                out.add(int(d.name))
    return out


@pytest.mark.slow
def test_killed_and_started_again_it_finishes_as_if_never_killed(tmp_path) -> None:
    text = GRID.replace('steps: 2', 'steps: 6')
    text = text.replace('speeds: [0.5, 2.25, 4.0]', 'speeds: [3.0]')
    path = spec(tmp_path, text)
    whole = study_cli(str(path), '--out', str(tmp_path / 'whole'), '--workers', '2')
    assert whole.returncode == 0, whole.stderr
    out = tmp_path / 'killed'
    job = subprocess.Popen([str(BIN / 'fourwd-sim'), 'study', str(path), '--out', str(out),
                            '--workers', '2'], stdout=subprocess.DEVNULL,
                           stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 300
    while time.monotonic() < deadline and not list((out / 'parts').glob('task-*.parquet')
                                                   if (out / 'parts').is_dir() else []):
        time.sleep(0.05)
    workers = set()
    for child in _children(job.pid):
        workers |= {child} | _children(child)
    job.send_signal(signal.SIGKILL)                  # the job; its workers are orphaned
    job.wait(30)
    done = sorted(p.name for p in (out / 'parts').glob('task-*.parquet'))
    assert 0 < len(done) < 3, done                    # killed part way
    # the orphans notice their scheduler is gone and exit: no core kept busy
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and any(Path(f'/proc/{p}').exists() for p in workers):
        time.sleep(0.2)
    alive = [p for p in workers if Path(f'/proc/{p}').exists()]
    assert not alive, alive
    again = study_cli(str(path), '--out', str(out), '--workers', '2')
    assert again.returncode == 0, again.stderr
    assert f'{2 * len(done)}/6 cars' in again.stderr.splitlines()[0]   # only the rest ran
    assert (out / 'results.parquet').read_bytes() == \
        (tmp_path / 'whole' / 'results.parquet').read_bytes()


@pytest.mark.slow
def test_sobol_indices_of_the_ishigami_function_are_the_analytic_ones(tmp_path) -> None:
    path = spec(tmp_path, f"""params: {CONFIG / 'model_car.yaml'}
vary:
  vehicle.cog_height: {{from: 0.0, to: 0.05}}
  vehicle.rolling_resistance: {{from: 0.0, to: 0.05}}
  vehicle.wheel_inertia: {{from: 0.00005, to: 0.0002}}
sample: {{method: sobol, n: 1024, seed: 1}}
surfaces: [dry_asphalt]
speeds: [3.0]
measures: [test-ishigami]
""")
    res = study_cli(str(path), '--out', str(tmp_path / 'out'), '--workers', '2')
    assert res.returncode == 0, res.stderr
    got = json.loads((tmp_path / 'out' / 'sensitivity.json').read_text())['test-ishigami.y']
    for key, (s1, st) in zip(('vehicle.cog_height', 'vehicle.rolling_resistance',
                              'vehicle.wheel_inertia'), ishigami_indices().values()):
        g = got[key]
        assert abs(g['S1'] - s1) <= max(g['S1_ci95'], 0.02), (key, g, s1)
        assert abs(g['ST'] - st) <= max(g['ST_ci95'], 0.02), (key, g, st)
        assert 0.0 < g['S1_ci95'] < 0.1
    table = read_results(tmp_path / 'out' / 'results.parquet')
    assert len(table['car']) == 1024 * (3 + 2)               # N (D + 2), second order off
    assert (tmp_path / 'out' / 'report.md').read_text().count('sobol_') >= 1
    assert not math.isnan(np.mean(table['test-ishigami.y']))


def _cpu_s(pid: int) -> float:
    try:
        fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    except OSError:
        return 0.0
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


@pytest.mark.slow
def test_a_worker_killed_mid_task_is_retried_with_the_same_result(tmp_path) -> None:
    text = GRID.replace('steps: 2', 'steps: 4')
    text = text.replace('speeds: [0.5, 2.25, 4.0]', 'speeds: [3.0]')
    path = spec(tmp_path, text)
    whole = study_cli(str(path), '--out', str(tmp_path / 'whole'), '--workers', '2')
    assert whole.returncode == 0, whole.stderr
    out = tmp_path / 'hit'
    job = subprocess.Popen([str(BIN / 'fourwd-sim'), 'study', str(path), '--out', str(out),
                            '--workers', '2'], stdout=subprocess.DEVNULL,
                           stderr=subprocess.PIPE, text=True)
    victim = None
    deadline = time.monotonic() + 120
    while victim is None and time.monotonic() < deadline and job.poll() is None:
        busy = [p for p in _children(job.pid) if _cpu_s(p) > 1.5]   # a worker computing
        victim = busy[0] if busy else None
        time.sleep(0.05)
    assert victim is not None, 'no worker got busy'
    assert not list((out / 'parts').glob('task-*.parquet'))     # mid-task: nothing written
    os.kill(victim, signal.SIGKILL)
    _, err = job.communicate(timeout=300)
    assert job.returncode == 0, err
    assert (out / 'results.parquet').read_bytes() == \
        (tmp_path / 'whole' / 'results.parquet').read_bytes()


@pytest.mark.slow
def test_a_maneuver_measure_is_the_maneuvers_own_values(tmp_path) -> None:
    from fourwd_sim.analysis.maneuver import Scale, step_steer
    from fourwd_sim.analysis.study.spec import build_car

    path = spec(tmp_path, f"""params: {CONFIG / 'model_car.yaml'}
vary:
  vehicle.yaw_inertia: {{from: 0.02, to: 0.06, steps: 2}}
surfaces: [dry_asphalt]
speeds: [4.0]
measures: [step-steer, limits]
""")
    res = study_cli(str(path), '--out', str(tmp_path / 'out'), '--workers', '2')
    assert res.returncode == 0, res.stderr
    table = read_results(tmp_path / 'out' / 'results.parquet')
    study = load_study(path)
    for i in range(2):
        car = build_car(study.base, study.keys, study.values[i], 'dry_asphalt')
        own = step_steer(car, 4.0, Scale.of(car)).metrics
        assert table['step-steer.yaw_rate_overshoot'][i] == own['yaw_rate_overshoot']
        assert table['step-steer.yaw_rate_steady_gain_1_s'][i] == \
            own['yaw_rate_steady_gain_1_s']
    # J_z moves the transient, not the steady gain
    assert table['step-steer.yaw_rate_peak_response_time_s'][1] > \
        table['step-steer.yaw_rate_peak_response_time_s'][0]
    assert 'max_lateral_accel' in table


def test_without_the_study_extra_it_says_how_to_install_it(tmp_path) -> None:
    # an interpreter where distributed cannot be imported (as without the extra)
    code = ('import sys\nsys.modules["distributed"] = None\n'
            'from fourwd_sim.cli import main\nsys.exit(main(sys.argv[1:]))')
    res = subprocess.run([sys.executable, '-c', code, 'study', str(spec(tmp_path, GRID)),
                          '--out', str(tmp_path / 'out')], capture_output=True, text=True,
                         timeout=120)
    assert res.returncode == 2
    assert "pip install -e '.[study]'" in res.stderr and not (tmp_path / 'out').exists()


def test_a_scheduler_where_none_listens_is_one_line_exit_2_and_nothing_written(
        tmp_path) -> None:
    import socket

    path = spec(tmp_path, GRID)
    with socket.socket() as bound:         # bound, never listening: connection refused
        bound.bind(('127.0.0.1', 0))
        address = f'tcp://127.0.0.1:{bound.getsockname()[1]}'
        t0 = time.monotonic()
        res = run_cli('study', path, '--out', tmp_path / 'out', '--scheduler', address)
    assert time.monotonic() - t0 < 5.0
    lines = res.stderr.strip().splitlines()
    assert res.returncode == 2 and len(lines) == 1, res.stderr
    assert address in lines[0] and 'connection refused' in lines[0], lines
    assert not (tmp_path / 'out').exists()


def test_a_silent_scheduler_address_gives_up_after_the_connect_timeout(tmp_path) -> None:
    import socket

    path = spec(tmp_path, GRID)
    with socket.socket() as silent:        # accepts, never answers dask's handshake
        silent.bind(('127.0.0.1', 0))
        silent.listen()
        address = f'tcp://127.0.0.1:{silent.getsockname()[1]}'
        t0 = time.monotonic()
        res = run_cli('study', path, '--out', tmp_path / 'out', '--scheduler', address,
                      '--connect-timeout', '1')
        took = time.monotonic() - t0
    lines = res.stderr.strip().splitlines()
    assert res.returncode == 2 and len(lines) == 1, res.stderr
    assert f'{address}: no dask scheduler answered within 1 s' in lines[0], lines
    assert 1.0 <= took < 10.0, took
    assert not (tmp_path / 'out').exists()
