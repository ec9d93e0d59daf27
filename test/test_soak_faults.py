"""
The soak and the fault injection, judged on their structured results.

The soak runs 30 s in ``make test`` (15 s of it warm-up) and 600 s in ``make test-long``,
with the same assertions as ``benchmarks/soak.py`` (``SoakResult.failures``). Its
odometry-gap figure is printed, not asserted: an absolute timing threshold on a shared
machine is not a test (the benchmark's 10-minute run gates it).
"""
from __future__ import annotations

from pathlib import Path
import sys

import pytest
from ros_harness import next_domain, require_loopback_namespace, window_s

pytestmark = [pytest.mark.ros, pytest.mark.slow]

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / 'benchmarks'))


@pytest.mark.window
def test_soak() -> None:
    from soak import report, run_soak

    require_loopback_namespace()
    r = run_soak(window_s(30.0, 600.0), seed=5, domain=next_domain())
    report(r, 5)
    # alive, exit codes, RSS growth <= 5 MB after the warm-up, no warnings, >= 90 % of
    # the 100 Hz odometry: the benchmark's own list
    assert r.failures(timing_gate=False) == []


def test_fault_injection() -> None:
    from faults import run_faults

    require_loopback_namespace()
    checks = {c.name: c for c in run_faults(domain=next_domain())}
    for c in checks.values():
        print(f'{"PASS" if c.ok else "FAIL"}  {c.name}  {c.detail}')
    expected = {'controller killed: simulator keeps publishing',
                'controller killed: zero torque, coasting',
                'controller restarted: tracking resumes',
                'reference killed: controller holds a safe (zero-torque) command',
                'reference restarted: tracking resumes',
                '10,000 malformed commands: no crash, no NaN, every one counted',
                'recorder SIGTERM: bag closed and complete'}
    assert set(checks) == expected
    failed = [f'{c.name}: {c.detail}' for c in checks.values() if not c.ok]
    assert not failed, failed
