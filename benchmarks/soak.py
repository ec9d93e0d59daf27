"""
Soak: three nodes and the recorder in wall-clock mode under seeded random driving.

:func:`run_soak` returns the figures (the test suite judges them); ``main`` prints them.
Checks (exit code 1 if any fails): RSS of every process grows by <= 5 MB after
the warm-up; no warnings in the nodes' logs other than the expected ones;
odometry gaps p99 <= 15 ms. The full run is 10 minutes (``--seconds 600``,
warm-up 60 s); CI runs ``--seconds 60 --no-timing-gate`` (warm-up 15 s): on a
shared CI machine an absolute timing threshold is not a test, so there the
gap figures are printed and only memory, warnings and liveness gate.

    tools/loopback-only .venv/bin/python benchmarks/soak.py --seconds 600
"""
from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path
import re
import sys
import tempfile
import time

from _common import cpu_seconds, Probe, rss_mb, start_car
import numpy as np

EXPECTED_WARNINGS: tuple[str, ...] = ()


@dataclass
class SoakResult:
    """What a soak measured (the test and ``main`` judge it)."""

    seconds: float
    warmup_s: float
    messages: int
    rate_hz: float                  # odometry after the warm-up
    gaps_ms: np.ndarray             # odometry inter-arrival gaps after the warm-up
    rss_mb: dict[str, list[tuple[float, float]]]
    rss_growth_mb: dict[str, float]  # after the warm-up
    cpu_cores: dict[str, float]
    alive: dict[str, bool]          # at the end, before the stop
    exit_codes: dict[str, int]
    warnings: list[str]             # unexpected WARN/ERROR/FATAL lines in the logs

    @property
    def gap_p99_ms(self) -> float:
        return float(np.percentile(self.gaps_ms, 99))

    def failures(self, timing_gate: bool = True) -> list[str]:
        """Return what failed (empty: the soak passed)."""
        out = []
        if timing_gate and self.gap_p99_ms > 15.0:
            out.append(f'odometry p99 gap {self.gap_p99_ms:.2f} ms > 15 ms')
        out += [f'{n} RSS grew {g:+.2f} MB > 5 MB' for n, g in self.rss_growth_mb.items()
                if not g <= 5.0]
        out += [f'{n} died' for n, ok in self.alive.items() if not ok]
        out += [f'{n} exited with {c}' for n, c in self.exit_codes.items() if c != 0]
        if self.warnings:
            out.append(f'{len(self.warnings)} unexpected warnings, e.g. {self.warnings[0]}')
        if self.gaps_ms.size <= 0.9 * 100 * (self.seconds - self.warmup_s):
            out.append(f'{self.gaps_ms.size} odometry messages after the warm-up, '
                       f'< 90 % of 100 Hz')
        return out


def run_soak(seconds: float, seed: int = 5, domain: int = 71) -> SoakResult:
    """Run the loop and the recorder under seeded random driving for ``seconds``."""
    warmup = 60.0 if seconds >= 300 else 15.0
    from nav_msgs.msg import Odometry
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_msgs.msg import Float64

    with tempfile.TemporaryDirectory() as d:
        logdir = Path(d)
        bag = logdir / 'soak_bag'
        procs = start_car(logdir, domain, names=('simulator', 'reference_model', 'controller'))
        procs += start_car(logdir, domain, names=('recorder',),
                           extra={'recorder': ['-p', f'output:={bag}']})
        probe = Probe(domain, 'soak')
        arrivals: list[float] = []
        probe.node.create_subscription(
            Odometry, 'odom', lambda m: arrivals.append(time.monotonic()),
            QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))
        pa = probe.node.create_publisher(Float64, 'driver/acceleration', 10)
        ps = probe.node.create_publisher(Float64, 'driver/steering', 10)
        assert probe.spin_until(lambda: arrivals and pa.get_subscription_count() >= 2, 60), \
            'nodes did not come up'
        rng = np.random.default_rng(seed)
        t0 = time.monotonic()
        rss: dict[str, list[tuple[float, float]]] = {p.name: [] for p in procs}
        cpu0 = {p.name: cpu_seconds(p.pid) for p in procs}
        state = {'next_change': t0, 'next_pub': t0, 'next_rss': t0, 'a': 0.0, 's': 0.0}
        n_warm = 0

        def drive() -> None:
            now = time.monotonic()
            if now >= state['next_change']:
                # keep the car near 1-4 m/s: the demand sign follows a slow random walk
                state['a'] = float(rng.uniform(-1.0, 1.0))
                state['s'] = float(rng.uniform(-0.25, 0.25))
                state['next_change'] += float(rng.uniform(0.5, 3.0))
            if now >= state['next_pub']:
                pa.publish(Float64(data=state['a']))
                ps.publish(Float64(data=state['s']))
                state['next_pub'] += 0.02
            if now >= state['next_rss']:
                for p in procs:
                    rss[p.name].append((now - t0, rss_mb(p.pid)))
                state['next_rss'] += 1.0

        while time.monotonic() - t0 < seconds:
            probe.spin_until(lambda: False, 0.5, every=drive)
            if not n_warm and time.monotonic() - t0 >= warmup:
                n_warm = len(arrivals)
        wall = time.monotonic() - t0
        cpu = {p.name: (cpu_seconds(p.pid) - cpu0[p.name]) / wall for p in procs}
        alive = {p.name: p.alive() for p in procs}
        probe.close()
        codes = {p.name: p.stop() for p in procs}
        logs = {p.name: p.log_path.read_text() for p in procs}

    gaps = np.diff(np.array(arrivals[n_warm:])) * 1e3
    growth = {}
    for name, series in rss.items():
        after = [m for t, m in series if t >= warmup]
        growth[name] = (after[-1] - after[0]) if len(after) > 1 else float('nan')
    warnings = [ln for log in logs.values() for ln in log.splitlines()
                if re.search(r'\[(WARN|ERROR|FATAL)\]', ln)
                and not any(e in ln for e in EXPECTED_WARNINGS)]
    return SoakResult(seconds, warmup, len(arrivals), gaps.size / (wall - warmup), gaps, rss,
                      growth, cpu, alive, codes, warnings)


def report(r: SoakResult, seed: int) -> None:
    """Print the figures of a soak."""
    g = r.gaps_ms
    print(f'soak {r.seconds:.0f} s (warm-up {r.warmup_s:.0f} s), seed {seed}')
    print(f'  odometry: {r.messages} messages, {r.rate_hz:.1f} Hz after warm-up, gap p50 '
          f'{np.percentile(g, 50):.2f} ms, p99 {r.gap_p99_ms:.2f} ms, max {g.max():.2f} ms')
    for name, series in r.rss_mb.items():
        print(f'  {name:16s} RSS {series[0][1]:7.1f} -> {series[-1][1]:7.1f} MB (growth after '
              f'warm-up {r.rss_growth_mb[name]:+.2f} MB), CPU {r.cpu_cores[name]:.2f} core, '
              f'exit {r.exit_codes[name]}')
    print(f'  unexpected warnings/errors in logs: {len(r.warnings)}')
    for w in r.warnings[:10]:
        print('   ', w)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    ap.add_argument('--seconds', type=float, default=600.0)
    ap.add_argument('--seed', type=int, default=5)
    ap.add_argument('--domain', type=int, default=71)
    ap.add_argument('--no-timing-gate', action='store_true',
                    help='report the odometry gaps but do not fail on them')
    args = ap.parse_args(argv)
    r = run_soak(args.seconds, args.seed, args.domain)
    report(r, args.seed)
    failures = r.failures(timing_gate=not args.no_timing_gate)
    for f in failures:
        print(f'  FAIL: {f}')
    print('soak: ' + ('FAIL' if failures else 'PASS'))
    return 1 if failures else 0


if __name__ == '__main__':
    sys.exit(main())
