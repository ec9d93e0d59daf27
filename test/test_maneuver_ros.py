"""
``fourwd-sim maneuver --ros``: the procedures through the nodes, and their bags analysed.

The nodes in lockstep (simulator, reference_model, controller, path_driver, recorder)
give the values of the offline Figure 1 loop bit for bit; ``fourwd-sim analyze`` takes
the same values from the bag, wherever it was recorded, and refuses a bag whose commands
do not give its states.
"""
from __future__ import annotations

import json
import os
from pathlib import Path
import subprocess
import sys

from bag_tools import rewrite_bag
from fourwd_sim.analysis.maneuver import run_maneuver
from fourwd_sim.bag.reader import read_bag
from fourwd_sim.params.files import load_params
import pytest
from ros_harness import next_domain, require_loopback_namespace

pytestmark = pytest.mark.ros

ROOT = Path(__file__).resolve().parent.parent
CAR = ROOT / 'config' / 'model_car.yaml'


def _cli(*args: str, domain: int | None = None, timeout: float = 120.0) -> \
        subprocess.CompletedProcess:
    env = dict(os.environ)
    if domain is not None:
        env['ROS_DOMAIN_ID'] = str(domain)
    return subprocess.run([sys.executable, '-m', 'fourwd_sim.cli', *map(str, args)],
                          capture_output=True, text=True, timeout=timeout, env=env)


def _through_the_nodes(name: str, out: Path, *extra: str) -> dict:
    require_loopback_namespace()
    res = _cli('maneuver', name, '--loop', 'closed', '--ros', '--out', out, *extra,
               domain=next_domain(), timeout=600)
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-3000:]
    assert 'driving' in res.stderr and str(out / 'metrics.json') in res.stdout
    return json.loads((out / 'metrics.json').read_text())


@pytest.fixture(scope='module')
def step(tmp_path_factory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp('step_ros')
    _through_the_nodes('step-steer', d / 'ros')
    run_maneuver(load_params(CAR), 'step-steer', d / 'offline', loop='closed')
    return {'ros': d / 'ros', 'offline': d / 'offline', 'bag': d / 'ros' / 'bag'}


def _metrics(d: Path) -> dict:
    return json.loads((d / 'metrics.json').read_text())


def test_a_step_steer_through_the_nodes_is_the_offline_loop_bit_for_bit(step) -> None:
    ros, off = _metrics(step['ros']), _metrics(step['offline'])
    assert ros == off                    # every value, to the last bit
    assert (step['ros'] / 'trajectory.csv').read_bytes() == \
        (step['offline'] / 'trajectory.csv').read_bytes()
    # and it is a step response of a car that follows its reference
    assert ros['loop'] == 'closed' and ros['yaw_rate_steady_gain_1_s'] > 1.0
    assert 0.0 < ros['yaw_rate_response_time_s'] < ros['yaw_rate_peak_response_time_s']
    assert (step['ros'] / 'report.md').is_file()
    # the bag says what ran: the latched maneuver topic, the options and the plan
    doc = json.loads(read_bag(step['bag'])['/maneuver'][-1][1].data)
    assert doc['maneuver'] == 'step-steer' and doc['loop'] == 'closed'
    assert doc['options']['speed'] is None and doc['options']['params'] == str(CAR)
    # (the metric is the steady demand's mean: the plan's amplitude to rounding)
    assert doc['plan']['driver']['amplitude_rad'] == pytest.approx(
        off['steering_amplitude_rad'], rel=1e-12)


def test_analyze_takes_the_same_values_from_the_bag(step, tmp_path) -> None:
    res = _cli('analyze', step['bag'], '--out', tmp_path / 'a')
    assert res.returncode == 0, res.stderr
    assert _metrics(tmp_path / 'a') == _metrics(step['offline'])
    assert (tmp_path / 'a' / 'step_steer.png').stat().st_size > 1000


def test_a_maneuver_bag_in_a_namespace_written_topic_by_topic_is_the_same(
        step, tmp_path) -> None:
    names = {t: f'/car7{t}' for t in read_bag(step['bag']) if t not in ('/clock', '/tf')}
    bag = rewrite_bag(step['bag'], tmp_path / 'ns', names,
                      order=lambda rows: sorted(rows, key=lambda r: r[1]))
    res = _cli('analyze', bag, '--out', tmp_path / 'a')
    assert res.returncode == 0, res.stderr
    assert _metrics(tmp_path / 'a') == _metrics(step['offline'])


def _dropping(topic: str, nth: int):
    seen = [0]

    def convert(t_topic: str, t: int, m):
        if t_topic == topic:
            seen[0] += 1
            if seen[0] == nth:
                return None
        return m, m.__msgtype__
    return convert


def _nudged(t_topic: str, t: int, m):
    # 0.2 s of commands: a recorder on sim time logs a command at the tick it received it
    # on, which can be the one before (two at 1.19 s, none at 1.20 s in one run)
    if t_topic == '/cmd/wheel_torques' and 1_100_000_000 <= t < 1_300_000_000:
        m.data = m.data + 1e-3
    return m, m.__msgtype__


@pytest.mark.parametrize('convert, needle', [
    (_dropping('/cmd/wheel_torques', 60), 'the recorder lost some'),
    (_dropping('/driver/input', 60), 'no driver/input stamped'),
    (_nudged, 'is not the replay of the recorded commands'),
], ids=['lost command', 'lost demand', 'another car'])
def test_a_bag_that_does_not_give_its_states_is_one_line_and_exit_2(step, tmp_path, convert,
                                                                    needle) -> None:
    bag = rewrite_bag(step['bag'], tmp_path / 'bad', convert=convert)
    res = _cli('analyze', bag, '--out', tmp_path / 'a')
    assert res.returncode == 2 and needle in res.stderr, res.stderr
    assert len(res.stderr.strip().splitlines()) == 1, res.stderr


@pytest.mark.slow
def test_the_lane_change_through_path_driver_is_the_offline_one(tmp_path) -> None:
    ros = _through_the_nodes('double-lane-change', tmp_path / 'ros', '--speed', '2.0')
    off = run_maneuver(load_params(CAR), 'double-lane-change', tmp_path / 'off', speed=2.0,
                       loop='closed').metrics
    assert ros == off and ros['passed']
    # path_driver ended the drive once the car had left the course, long before the
    # plan's 10 times the course's time
    log = (tmp_path / 'ros' / 'logs' / 'path_driver.log').read_text()
    done = float(log.split('procedure done at t = ')[1].split()[0])
    plan = json.loads((tmp_path / 'ros' / 'maneuver.json').read_text())['plan']
    assert 4.0 < done < 0.2 * plan['duration_s'], log


def test_path_driver_refuses_a_bad_plan_in_one_line(tmp_path) -> None:
    bad = tmp_path / 'plan.json'
    bad.write_text(json.dumps({'maneuver': 'step-steer', 'plan': {
        'duration_s': 2.0, 'driver': {'maneuver': 'step-steer', 'speed_m_s': 'fast',
                                      'hold_until_s': 1.0}}}))
    env = dict(os.environ, ROS_DOMAIN_ID=str(next_domain()))
    res = subprocess.run([sys.executable, '-m', 'fourwd_sim.entry', 'path_driver', '--ros-args',
                          '-p', f'maneuver:={bad}'], capture_output=True, text=True,
                         timeout=60, env=env)
    out = (res.stdout + res.stderr).strip()
    assert res.returncode == 2 and "speed_m_s: expected a number, got 'fast'" in out, out
    assert len(out.splitlines()) == 1, out
