"""
Node performance, measured over real DDS (run inside tools/loopback-only).

1. Wall-clock mode, all three nodes, seeded random driver input: odometry
   rate and inter-message gaps (p50/p99/max) at a subscriber, CPU per node.
2. Sim-time mode with real_time_factor 0 (lockstep): simulated seconds per
   wall second of the three-node loop (in this package's executor and in
   rclpy's, interleaved), of the deterministic four-node loop with the
   ``driver`` executable, and of ``closed_loop``; CPU per simulated step of
   each process. Read from the simulator's 1 Hz diagnostics, so that the probe
   adds no per-step hop.
3. Latency from a torque command to the first joint_states/odometry tick
   that carries it (the simulator alone).

    tools/loopback-only .venv/bin/python benchmarks/bench_nodes.py [--seconds 60]
"""
from __future__ import annotations

import argparse
import os
from pathlib import Path
import tempfile
import time

from fourwd_sim import config_path
from fourwd_sim.nodes.common import EXECUTOR_ENV
from fourwd_sim.processes import NodeProcess
import numpy as np

PARAMS = str(config_path('model_car.yaml'))


def cpu_seconds(pid: int) -> float:
    fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def start(names, extra: dict[str, list[str]], logdir: Path, domain: int,
          env_extra: dict[str, str] | None = None) -> list[NodeProcess]:
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), **(env_extra or {}))
    return [NodeProcess(n, ['--params-file', PARAMS, *extra.get(n, [])],
                        logdir / f'{n}_{domain}.log', env) for n in names]


def probe(domain: int):
    import rclpy
    from rclpy.context import Context
    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain)
    node = rclpy.create_node(f'bench_probe_{domain}', context=ctx)
    return rclpy, ctx, node


def wall_mode(seconds: float, logdir: Path) -> dict:
    from nav_msgs.msg import Odometry
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_msgs.msg import Float64

    domain = 61
    procs = start(('simulator', 'reference_model', 'controller'), {}, logdir, domain)
    rclpy, ctx, node = probe(domain)
    arrivals: list[float] = []
    node.create_subscription(Odometry, 'odom', lambda m: arrivals.append(time.monotonic()),
                             QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))
    pa = node.create_publisher(Float64, 'driver/acceleration', 10)
    ps = node.create_publisher(Float64, 'driver/steering', 10)
    from rclpy.executors import SingleThreadedExecutor
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    while not (arrivals and pa.get_subscription_count() >= 1):
        ex.spin_once(timeout_sec=0.05)
    rng = np.random.default_rng(11)
    cpu0 = {p.name: cpu_seconds(p.pid) for p in procs}
    n0 = len(arrivals)
    t0 = time.monotonic()
    next_change, a, s = t0, 0.0, 0.0
    next_pub = t0
    while (now := time.monotonic()) - t0 < seconds:
        if now >= next_change:
            a, s = float(rng.uniform(-1.0, 1.5)), float(rng.uniform(-0.2, 0.2))
            next_change += 2.0
        if now >= next_pub:
            pa.publish(Float64(data=a))
            ps.publish(Float64(data=s))
            next_pub += 0.02
        ex.spin_once(timeout_sec=0.002)
    wall = time.monotonic() - t0
    cpu = {p.name: (cpu_seconds(p.pid) - cpu0[p.name]) / wall for p in procs}
    gaps = np.diff(np.array(arrivals[n0:])) * 1e3
    for p in procs:
        p.stop()
    node.destroy_node()
    rclpy.try_shutdown(context=ctx)
    return {'rate_hz': gaps.size / wall, 'gap_p50_ms': float(np.percentile(gaps, 50)),
            'gap_p99_ms': float(np.percentile(gaps, 99)), 'gap_max_ms': float(gaps.max()),
            'cpu': cpu}


def finish(procs, rclpy, ctx, node) -> None:
    """Stop the processes and the probe."""
    for p in procs:
        p.stop()
    node.destroy_node()
    rclpy.try_shutdown(context=ctx)


def diagnostics_rate(procs: list[NodeProcess], domain: int, seconds: float,
                     kick=None) -> dict:
    """
    Real-time factor of a running lockstep loop and each process's CPU per step (µs).

    The probe reads the 1 Hz ``/diagnostics`` (``sim_time_s``), not ``/clock``: a
    subscriber at 600+ Hz would be one more process in the loop's budget on 2 cores.
    ``kick(node)`` runs once the loop's clock is up (e.g. publishes a driver input).
    """
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.executors import SingleThreadedExecutor

    rclpy, ctx, node = probe(domain)
    sim_t: list[tuple[float, float, dict]] = []

    def on_diag(m: DiagnosticArray) -> None:
        for st in m.status:
            kv = {k.key: k.value for k in st.values}
            if 'sim_time_s' in kv:
                cpu = {p.name: cpu_seconds(p.pid) for p in procs}
                sim_t.append((time.monotonic(), float(kv['sim_time_s']), cpu))

    node.create_subscription(DiagnosticArray, '/diagnostics', on_diag, 10)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    while not sim_t:
        ex.spin_once(timeout_sec=0.05)
    if kick is not None:
        kick(node, ex)
    while len(sim_t) < 3 or sim_t[-1][1] < 0.5:     # running, past the start
        ex.spin_once(timeout_sec=0.05)
    w0, s0, cpu0 = sim_t[-1]
    while time.monotonic() - w0 < seconds:
        ex.spin_once(timeout_sec=0.1)
    w1, s1, cpu1 = sim_t[-1]
    steps = (s1 - s0) / 0.01
    cpu = {k: (cpu1[k] - cpu0[k]) / steps * 1e6 for k in cpu0}
    finish(procs, rclpy, ctx, node)
    return {'real_time_factor': (s1 - s0) / (w1 - w0), 'cpu_us_per_step': cpu}


THREE_NODES_LOCKSTEP = {'simulator': ['-p', 'publish_clock:=true', '-p', 'real_time_factor:=0.0'],
                        'reference_model': ['-p', 'use_sim_time:=true'],
                        'controller': ['-p', 'use_sim_time:=true']}
SCRIPT = 'inputs:\n  - {t: 0.0, acceleration: 0.5}\n  - {t: 4.0, acceleration: 0.0}\n'


def sim_mode(seconds: float, logdir: Path, executor: str = '') -> dict:
    """
    Measure the three nodes in lockstep driven by plain driver topics.

    ``executor='rclpy'`` spins them in rclpy's own executor (``FOURWD_SIM_EXECUTOR``).
    """
    from std_msgs.msg import Float64

    domain = 62
    procs = start(('simulator', 'reference_model', 'controller'), THREE_NODES_LOCKSTEP, logdir,
                  domain, {EXECUTOR_ENV: executor})

    def kick(node, ex) -> None:
        pa = node.create_publisher(Float64, 'driver/acceleration', 10)
        while pa.get_subscription_count() < 1:
            ex.spin_once(timeout_sec=0.05)
        pa.publish(Float64(data=0.5))

    return diagnostics_rate(procs, domain, seconds, kick)


def lockstep_with_driver(seconds: float, logdir: Path) -> dict:
    """Measure the deterministic loop: the three nodes and the driver executable."""
    domain = 64
    procs = start(('simulator', 'reference_model', 'controller'), THREE_NODES_LOCKSTEP, logdir,
                  domain)
    script = logdir / 'drive.yaml'
    script.write_text(SCRIPT)
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain))
    procs.append(NodeProcess('driver', ['-p', 'use_sim_time:=true', '-p', f'scenario:={script}',
                                        '-p', 'hold_s:=3600.0'], logdir / 'driver.log', env))
    return diagnostics_rate(procs, domain, seconds)


def closed_loop_rate(seconds: float, logdir: Path) -> dict:
    """Measure the one-process loop (``closed_loop``, lockstep, the same script): its RTF."""
    domain = 65
    script = logdir / 'drive_cl.yaml'
    script.write_text(SCRIPT)
    procs = start(('closed_loop',), {'closed_loop': [
        '-p', 'real_time_factor:=0.0', '-p', f'scenario:={script}', '-p', 'hold_s:=3600.0']},
        logdir, domain)
    return diagnostics_rate(procs, domain, seconds)


def startup(logdir: Path) -> dict:
    """Wall seconds from starting a node's process to its first message at a probe."""
    from geometry_msgs.msg import TwistStamped
    from nav_msgs.msg import Odometry
    from rclpy.executors import SingleThreadedExecutor

    out = {}
    nodes = (('simulator', 'odom', Odometry), ('reference_model', 'reference', TwistStamped))
    for k, (exe, topic, kind) in enumerate(nodes):
        domain = 66 + k
        rclpy, ctx, node = probe(domain)
        got: list[float] = []
        node.create_subscription(kind, topic, lambda m: got.append(time.monotonic()), 10)
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(node)
        ex.spin_once(timeout_sec=0.1)
        t0 = time.monotonic()
        procs = start((exe,), {}, logdir, domain)
        while not got and time.monotonic() - t0 < 60:
            ex.spin_once(timeout_sec=0.01)
        out[exe] = got[0] - t0 if got else float('nan')
        for p in procs:
            p.stop()
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
    return out


def latency(n: int, logdir: Path) -> dict:
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    domain = 63
    procs = start(('simulator',), {'simulator': ['-p', 'command_timeout_s:=30.0']}, logdir,
                  domain)
    rclpy, ctx, node = probe(domain)
    seen: list[tuple[float, float]] = []
    node.create_subscription(JointState, 'joint_states',
                             lambda m: seen.append((time.monotonic(), m.effort[0])), 100)
    pt = node.create_publisher(Float64MultiArray, 'cmd/wheel_torques', 10)
    from rclpy.executors import SingleThreadedExecutor
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    while not (seen and pt.get_subscription_count() >= 1):
        ex.spin_once(timeout_sec=0.05)
    lat = []
    # the first command also waits for the simulator's side of discovery to match this
    # publisher: a start-up cost, not the loop's latency; it is sent and not counted
    for k in range(-1, n):
        value = 0.01 * (k % 5 + 1) * (1 if k % 2 else -1)
        n0 = len(seen)
        t_send = time.monotonic()
        pt.publish(Float64MultiArray(data=[value] * 4))
        while time.monotonic() - t_send < 1.0:
            ex.spin_once(timeout_sec=0.001)
            hit = [t for t, e in seen[n0:] if abs(e - value) < 1e-12]
            if hit:
                if k >= 0:
                    lat.append((hit[0] - t_send) * 1e3)
                break
        time.sleep(0.013 * (k % 3 + 1))   # de-phase from the 100 Hz tick
    for p in procs:
        p.stop()
    node.destroy_node()
    rclpy.try_shutdown(context=ctx)
    lat_a = np.array(lat)
    return {'n': lat_a.size, 'p50_ms': float(np.median(lat_a)),
            'p99_ms': float(np.percentile(lat_a, 99)), 'max_ms': float(lat_a.max())}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument('--seconds', type=float, default=60.0, help='wall-mode duration')
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as d:
        logdir = Path(d)
        w = wall_mode(args.seconds, logdir)
        print(f"wall clock, 3 nodes, {args.seconds:.0f} s: odom {w['rate_hz']:.1f} Hz, gaps "
              f"p50 {w['gap_p50_ms']:.2f} ms, p99 {w['gap_p99_ms']:.2f} ms, "
              f"max {w['gap_max_ms']:.2f} ms")
        print('  CPU per node (fraction of one core): '
              + ', '.join(f'{k} {v:.2f}' for k, v in w['cpu'].items()))
        for label, executor in (('FastExecutor', ''), ("rclpy's executor", 'rclpy'),
                                ('FastExecutor', '')):
            s = sim_mode(min(args.seconds, 20.0), logdir, executor)
            print(f'sim time, real_time_factor 0 (lockstep), 3 nodes, {label}: '
                  f"{s['real_time_factor']:.2f}x real time; CPU per step "
                  + ', '.join(f'{k} {v:.0f} us' for k, v in s['cpu_us_per_step'].items()))
        d = lockstep_with_driver(min(args.seconds, 20.0), logdir)
        print('lockstep with the driver executable (deterministic), 4 nodes: '
              f"{d['real_time_factor']:.2f}x real time")
        up = startup(logdir)
        print('process start -> first message at a probe (after set-up): '
              + ', '.join(f'{k} {v:.2f} s' for k, v in up.items()))
        c = closed_loop_rate(min(args.seconds, 20.0), logdir)
        print('closed_loop (one process, the same deterministic loop): '
              f"{c['real_time_factor']:.2f}x real time")
        lat = latency(60, logdir)
        print('torque command -> first joint_states/odom carrying it: '
              f"p50 {lat['p50_ms']:.2f} ms, "
              f"p99 {lat['p99_ms']:.2f} ms, max {lat['max_ms']:.2f} ms ({lat['n']} samples)")


if __name__ == '__main__':
    main()
