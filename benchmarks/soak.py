"""
Soak: three nodes and the recorder in wall-clock mode under seeded random driving.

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
from pathlib import Path
import re
import sys
import tempfile
import time

from _common import cpu_seconds, Probe, rss_mb, start_car
import numpy as np

EXPECTED_WARNINGS: tuple[str, ...] = ()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    ap.add_argument('--seconds', type=float, default=600.0)
    ap.add_argument('--seed', type=int, default=5)
    ap.add_argument('--domain', type=int, default=71)
    ap.add_argument('--no-timing-gate', action='store_true',
                    help='report the odometry gaps but do not fail on them')
    args = ap.parse_args(argv)
    warmup = 60.0 if args.seconds >= 300 else 15.0
    from nav_msgs.msg import Odometry
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_msgs.msg import Float64

    with tempfile.TemporaryDirectory() as d:
        logdir = Path(d)
        bag = logdir / 'soak_bag'
        procs = start_car(logdir, args.domain, names=('simulator', 'reference_model',
                                                      'controller'))
        procs += start_car(logdir, args.domain, names=('recorder',),
                           extra={'recorder': ['-p', f'output:={bag}']})
        probe = Probe(args.domain, 'soak')
        arrivals: list[float] = []
        probe.node.create_subscription(
            Odometry, 'odom', lambda m: arrivals.append(time.monotonic()),
            QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))
        pa = probe.node.create_publisher(Float64, 'driver/acceleration', 10)
        ps = probe.node.create_publisher(Float64, 'driver/steering', 10)
        assert probe.spin_until(lambda: arrivals and pa.get_subscription_count() >= 2, 60), \
            'nodes did not come up'
        rng = np.random.default_rng(args.seed)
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

        while time.monotonic() - t0 < args.seconds:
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
    p99 = float(np.percentile(gaps, 99))
    growth = {}
    for name, series in rss.items():
        after = [m for t, m in series if t >= warmup]
        growth[name] = (after[-1] - after[0]) if len(after) > 1 else float('nan')
    warnings = [ln for log in logs.values() for ln in log.splitlines()
                if re.search(r'\[(WARN|ERROR|FATAL)\]', ln)
                and not any(e in ln for e in EXPECTED_WARNINGS)]
    print(f'soak {args.seconds:.0f} s (warm-up {warmup:.0f} s), seed {args.seed}')
    print(f'  odometry: {len(arrivals)} messages, {gaps.size / (wall - warmup):.1f} Hz after '
          f'warm-up, gap p50 {np.percentile(gaps, 50):.2f} ms, p99 {p99:.2f} ms, '
          f'max {gaps.max():.2f} ms')
    for name in rss:
        first = rss[name][0][1]
        last = rss[name][-1][1]
        print(f'  {name:16s} RSS {first:7.1f} -> {last:7.1f} MB (growth after warm-up '
              f'{growth[name]:+.2f} MB), CPU {cpu[name]:.2f} core, exit {codes[name]}')
    print(f'  unexpected warnings/errors in logs: {len(warnings)}')
    for w in warnings[:10]:
        print('   ', w)
    timing_ok = p99 <= 15.0
    if not timing_ok:
        print(f'  odometry p99 gap {p99:.2f} ms > 15 ms'
              + (' (reported only: --no-timing-gate)' if args.no_timing_gate else ''))
    ok = ((timing_ok or args.no_timing_gate) and all(g <= 5.0 for g in growth.values())
          and not warnings and all(alive.values()) and gaps.size > 0.9 * 100 * (wall - warmup))
    print('soak: ' + ('PASS' if ok else 'FAIL'))
    return 0 if ok else 1


if __name__ == '__main__':
    sys.exit(main())
