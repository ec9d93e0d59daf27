"""
The soak (CI length: 60 s) and fault-injection scripts, run as CI steps of the suite.

The soak's odometry-gap figure is printed, not asserted: an absolute timing
threshold on a shared machine is not a test (the local 10-minute run gates it).
"""
from __future__ import annotations

from pathlib import Path
import subprocess
import sys

from ros_harness import require_loopback_namespace

BENCH = Path(__file__).resolve().parent.parent / 'benchmarks'


def run_script(name: str, *args: str, timeout: float) -> str:
    require_loopback_namespace()
    res = subprocess.run([sys.executable, str(BENCH / name), *args], capture_output=True,
                         text=True, timeout=timeout)
    print(res.stdout)
    assert res.returncode == 0, res.stdout[-4000:] + res.stderr[-4000:]
    return res.stdout


def test_soak_60_s() -> None:
    out = run_script('soak.py', '--seconds', '60', '--no-timing-gate', timeout=300)
    assert 'soak: PASS' in out


def test_fault_injection() -> None:
    out = run_script('faults.py', timeout=300)
    assert out.count('PASS  ') == 7 and 'faults: PASS' in out
