"""
Load: N cars in N namespaces on one machine, each with its three nodes (wall clock).

Reports per car the odometry rate, the p99 inter-message gap and the CPU of
its three processes; with ``--find-max`` it adds cars until one no longer
holds 100 Hz with p99 <= 15 ms and reports how many this machine holds.

    tools/loopback-only .venv/bin/python benchmarks/load.py --cars 4 [--find-max]
    tools/loopback-only .venv/bin/python benchmarks/load.py --closed-loop 4 --find-max
"""
from __future__ import annotations

import argparse
from pathlib import Path
import sys
import tempfile
import time

from _common import cpu_seconds, Probe, start_car
import numpy as np


def listen(p, topics: dict[str, str]) -> dict[str, list[float]]:
    """Subscribe the probe to each car's odometry; arrival times accumulate per car."""
    from nav_msgs.msg import Odometry
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
    arrivals: dict[str, list[float]] = {car: [] for car in topics}
    for car, topic in topics.items():
        p.node.create_subscription(Odometry, topic,
                                   lambda m, car=car: arrivals[car].append(time.monotonic()),
                                   qos)
    return arrivals


def random_driver(p, prefixes: dict[str, str], seed: int):
    """Return (publishers, drive): random demands on each car's driver topics at 20 Hz."""
    from std_msgs.msg import Float64

    pubs = {car: (p.node.create_publisher(Float64, f'{pre}/driver/acceleration', 10),
                  p.node.create_publisher(Float64, f'{pre}/driver/steering', 10))
            for car, pre in prefixes.items()}
    rng = np.random.default_rng(seed)
    cmd = {car: (0.5, 0.0) for car in prefixes}
    state = {'next': time.monotonic(), 'change': time.monotonic()}

    def drive() -> None:
        now = time.monotonic()
        if now >= state['change']:
            for car in prefixes:
                cmd[car] = (float(rng.uniform(-0.5, 0.8)), float(rng.uniform(-0.2, 0.2)))
            state['change'] += 2.0
        if now >= state['next']:
            for car, (pa, ps) in pubs.items():
                pa.publish(Float64(data=cmd[car][0]))
                ps.publish(Float64(data=cmd[car][1]))
            state['next'] += 0.05
    return pubs, drive


def measure(p, arrivals: dict[str, list[float]], seconds: float, drive,
            pids: dict[str, list[int]]) -> tuple[list[dict], dict[str, float]]:
    """Settle 3 s, then measure: per car rate and p99 gap; CPU (cores) per group of pids."""
    p.spin_until(lambda: False, 3.0, every=drive)     # settle
    n0 = {car: len(a) for car, a in arrivals.items()}
    cpu0 = {k: sum(cpu_seconds(q) for q in v) for k, v in pids.items()}
    t0 = time.monotonic()
    p.spin_until(lambda: False, seconds, every=drive)
    wall = time.monotonic() - t0
    cpu = {k: (sum(cpu_seconds(q) for q in v) - cpu0[k]) / wall for k, v in pids.items()}
    rows = []
    for car, a in arrivals.items():
        gaps = np.diff(np.array(a[n0[car]:])) * 1e3
        rows.append({'car': car, 'rate_hz': gaps.size / wall,
                     'p99_ms': float(np.percentile(gaps, 99))})
    return rows, cpu


def run(n_cars: int, seconds: float, domain: int) -> list[dict]:
    """N cars, each its three nodes in its namespace; per car rate, p99 gap and CPU."""
    with tempfile.TemporaryDirectory() as d:
        logdir = Path(d)
        cars = {f'/car{i + 1}': start_car(logdir, domain, f'/car{i + 1}')
                for i in range(n_cars)}
        p = Probe(domain, 'load')
        arrivals = listen(p, {ns: f'{ns}/odom' for ns in cars})
        pubs, drive = random_driver(p, {ns: ns for ns in cars}, 3)
        assert p.spin_until(lambda: all(arrivals.values()) and all(
            a.get_subscription_count() >= 1 for a, _ in pubs.values()), 120), 'cars not up'
        rows, cpu = measure(p, arrivals, seconds, drive,
                            {ns: [q.pid for q in procs] for ns, procs in cars.items()})
        for r in rows:
            r['cpu'] = cpu[r['car']]
        p.close()
        for procs in cars.values():
            for q in procs:
                q.stop()
    return rows


def run_one_simulator(n_cars: int, seconds: float, domain: int,
                      markers: bool = True) -> tuple[list[dict], float]:
    """One simulator stepping ``n_cars`` (``cars``), torques for each from this process."""
    from std_msgs.msg import Float64MultiArray

    names = [f'car{i + 1}' for i in range(n_cars)]
    with tempfile.TemporaryDirectory() as d:
        (sim,) = start_car(Path(d), domain, names=('simulator',), extra={'simulator': [
            '-p', f"cars:=[{', '.join(names)}]",
            '-p', f'publish_markers:={str(markers).lower()}']})
        p = Probe(domain, 'load1')
        arrivals = listen(p, {n: f'/{n}/odom' for n in names})
        pubs = {n: p.node.create_publisher(Float64MultiArray, f'/{n}/cmd/wheel_torques', 10)
                for n in names}
        assert p.spin_until(lambda: all(arrivals.values()) and all(
            q.get_subscription_count() >= 1 for q in pubs.values()), 120), 'simulator not up'
        state = {'next': time.monotonic()}
        msg = Float64MultiArray(data=[0.02, 0.02, 0.02, 0.02])

        def drive() -> None:
            if time.monotonic() >= state['next']:
                for q in pubs.values():
                    q.publish(msg)
                state['next'] += 0.1           # 10 Hz: inside the command timeout
        rows, cpu = measure(p, arrivals, seconds, drive, {'simulator': [sim.pid]})
        p.close()
        sim.stop()
    return rows, cpu['simulator']


def run_closed_loop(n_cars: int, seconds: float, domain: int) -> tuple[list[dict], float]:
    """One ``closed_loop`` process with ``n_cars`` loops paced at real time, driven from here."""
    names = [f'car{i + 1}' for i in range(n_cars)]
    poses = ', '.join(f'0.0, {2.0 * i:.1f}, 0.0' for i in range(n_cars))
    with tempfile.TemporaryDirectory() as d:
        (loop,) = start_car(Path(d), domain, names=('closed_loop',), extra={'closed_loop': [
            '-p', f"cars:=[{', '.join(names)}]", '-p', f'initial_poses:=[{poses}]',
            '-p', 'real_time_factor:=1.0', '-p', 'driver_timeout_s:=1000.0']})
        p = Probe(domain, 'load_cl')
        arrivals = listen(p, {n: f'/{n}/odom' for n in names})
        _, drive = random_driver(p, {n: f'/{n}' for n in names}, 5)
        assert p.spin_until(lambda: all(arrivals.values()), 120), 'closed_loop not up'
        rows, cpu = measure(p, arrivals, seconds, drive, {'closed_loop': [loop.pid]})
        p.close()
        loop.stop()
    return rows, cpu['closed_loop']


def holds(rows: list[dict]) -> bool:
    return all(r['rate_hz'] >= 99.0 and r['p99_ms'] <= 15.0 for r in rows)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    ap.add_argument('--cars', type=int, default=4)
    ap.add_argument('--seconds', type=float, default=20.0)
    ap.add_argument('--find-max', action='store_true')
    ap.add_argument('--one-simulator', type=int, default=0, metavar='N',
                    help='instead: one simulator process stepping N cars (cars parameter)')
    ap.add_argument('--closed-loop', type=int, default=0, metavar='N',
                    help='instead: one closed_loop process with N cars, each with its loop, at '
                    'real time; with --find-max, as many cars as hold')
    args = ap.parse_args()
    if args.closed_loop:
        counts = [args.closed_loop]
        if args.find_max:
            counts = list(range(args.closed_loop, 65, args.closed_loop))
        best = 0
        for i, n in enumerate(counts):
            rows, cpu = run_closed_loop(n, args.seconds, 90 + i)
            ok = holds(rows)
            print(f'closed_loop, {n} cars with their loops, {args.seconds:.0f} s at real time: '
                  f'CPU {cpu:.2f} core, odom rate min {min(r["rate_hz"] for r in rows):.1f} Hz, '
                  f'p99 gap worst {max(r["p99_ms"] for r in rows):.2f} ms -> '
                  f'{"holds" if ok else "does not hold"}')
            if not ok:
                break
            best = n
        if args.find_max:
            print(f'one closed_loop process holds {best} cars with their loops at 100 Hz '
                  '(p99 <= 15 ms)')
        return 0
    if args.one_simulator:
        for markers in (True, False):
            rows, cpu = run_one_simulator(args.one_simulator, args.seconds, 79, markers)
            print(f'one simulator, {args.one_simulator} cars, markers {markers}, '
                  f'{args.seconds:.0f} s, wall clock: simulator CPU {cpu:.2f} core')
            print(f"  odom rate min {min(r['rate_hz'] for r in rows):.1f} Hz, p99 gap worst "
                  f"{max(r['p99_ms'] for r in rows):.2f} ms, median "
                  f"{float(np.median([r['p99_ms'] for r in rows])):.2f} ms; holds 100 Hz: "
                  f'{holds(rows)}')
        return 0
    rows = run(args.cars, args.seconds, 73)
    print(f'{args.cars} cars, {args.seconds:.0f} s, wall clock:')
    for r in rows:
        print(f"  {r['car']}: odom {r['rate_hz']:6.1f} Hz, gap p99 {r['p99_ms']:6.2f} ms, "
              f"CPU {r['cpu']:.2f} core (3 nodes)")
    print(f"  total CPU {sum(r['cpu'] for r in rows):.2f} of 2 cores; holds 100 Hz: "
          f'{holds(rows)}')
    if args.find_max:
        best = 0
        for n in range(1, 9):
            r = run(n, args.seconds, 74 + n)
            ok = holds(r)
            worst = max(x['p99_ms'] for x in r)
            print(f'  {n} cars: min rate {min(x["rate_hz"] for x in r):.1f} Hz, worst p99 '
                  f'{worst:.2f} ms -> {"holds" if ok else "does not hold"}')
            if not ok:
                break
            best = n
        print(f'this machine holds {best} cars at 100 Hz (p99 <= 15 ms)')
    return 0


if __name__ == '__main__':
    sys.exit(main())
