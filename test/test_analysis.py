"""Analysis report from a bag of the nonlinear model; one-line errors on bad input."""
from __future__ import annotations

import math

from cli_run import run_cli
from fourwd_sim.analysis.report import steady_segments, write_report
from fourwd_sim.analysis.series import load_series
from fourwd_sim.bag.from_trajectory import write_trajectory_bag
from fourwd_sim.core.loop.scenario import parse_scenario, simulate
import pytest


@pytest.fixture(scope='module')
def cornering_bag(tmp_path_factory, chapter2_car):
    sc = parse_scenario({'initial_speed': 2.0, 'duration': 8.0, 'output_rate': 100,
                         'inputs': [{'t': 0.0, 'steering': 0.0, 'torques': [0.0] * 4},
                                    {'t': 3.0, 'steering': 0.08, 'torques': [0.0] * 4}]})
    tr = simulate(chapter2_car, sc)
    return write_trajectory_bag(tr, tmp_path_factory.mktemp('bags') / 'corner'), tr


def test_report_has_plots_metrics_and_steady_table(cornering_bag, tmp_path) -> None:
    bag, tr = cornering_bag
    report = write_report(bag, tmp_path / 'rep')
    text = report.read_text()
    for png in ('tracking.png', 'inputs.png', 'tyres.png', 'path.png'):
        assert (tmp_path / 'rep' / png).stat().st_size > 5000
        assert f'({png})' in text
    rows = steady_segments(load_series(bag))
    corner = [r for r in rows if abs(r['delta_deg'] - math.degrees(0.08)) < 1e-6]
    assert len(corner) == 1
    c = corner[0]
    # the table's r and beta are the simulated steady values
    assert c['r'] == pytest.approx(tr.x[-1, 2], rel=0.02)
    assert c['v'] == pytest.approx(math.hypot(tr.x[-1, 0], tr.x[-1, 1]), rel=0.02)
    assert c['alpha_f_deg'] > 0 and '| v (m/s) | delta (deg) |' in text


def cli(*args: str):
    """Run ``fourwd-sim ARGS`` in this process (test_cli.py runs the entry point)."""
    return run_cli(*args, timeout=120)


def test_analyze_cli_and_bad_input(cornering_bag, tmp_path) -> None:
    bag, _ = cornering_bag
    res = cli('analyze', str(bag), '--out', str(tmp_path / 'a'))
    assert res.returncode == 0, res.stderr
    (tmp_path / 'empty').mkdir()
    (tmp_path / 'file.txt').write_text('hello')
    for target, needle in ((tmp_path / 'nope', 'no such bag'),
                           (tmp_path / 'empty', 'not a bag'),
                           (tmp_path / 'file.txt', 'not a bag directory')):
        res = cli('analyze', str(target), '--out', str(tmp_path / 'o'))
        assert res.returncode == 2
        assert len(res.stderr.strip().splitlines()) == 1 and needle in res.stderr
