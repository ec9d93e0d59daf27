"""
The soak (CI length: 60 s) and the fault injection, judged on their structured results.

The soak's odometry-gap figure is printed, not asserted: an absolute timing
threshold on a shared machine is not a test (the local 10-minute run gates it).
"""
from __future__ import annotations

from pathlib import Path
import sys

import pytest
from ros_harness import next_domain, require_loopback_namespace

pytestmark = [pytest.mark.ros, pytest.mark.slow]

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / 'benchmarks'))


def test_soak_60_s() -> None:
    from soak import report, run_soak

    require_loopback_namespace()
    r = run_soak(60.0, seed=5, domain=next_domain())
    report(r, 5)
    assert all(r.alive.values()), r.alive
    assert all(code == 0 for code in r.exit_codes.values()), r.exit_codes
    assert all(g <= 5.0 for g in r.rss_growth_mb.values()), r.rss_growth_mb
    assert not r.warnings, r.warnings[:5]
    assert r.gaps_ms.size > 0.9 * 100 * (r.seconds - r.warmup_s)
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
