"""
The main job: the three nodes in closed loop, a scripted drive, a summary.

``python -m fourwd_sim.demo --out DIR`` (``make demo``): starts simulator,
reference_model and controller with ``config/model_car.yaml``, drives a
straight acceleration then a step steer through the driver topics, records a
bag and writes the analysis report under DIR. Run it inside
``tools/loopback-only``.
"""
from __future__ import annotations

import argparse
import json
import math
import os
from pathlib import Path
import sys
import time

import numpy as np

from . import config_path
from .launch_util import NodeProcess

#: (t_start s, steering rad, acceleration m/s^2): accelerate to 3 m/s, cruise, step steer.
MANOEUVRE = ((0.0, 0.0, 1.5), (2.0, 0.0, 0.0), (4.0, 0.1, 0.0), (9.0, 0.1, 0.0))
DURATION_S = 9.0


def driver_input(t: float) -> tuple[float, float]:
    """Held (steering, acceleration) of the scripted manoeuvre at time t."""
    steer, accel = 0.0, 0.0
    for t0, s, a in MANOEUVRE:
        if t >= t0:
            steer, accel = s, a
    return steer, accel


def run(out: Path, params: Path, record: bool = True) -> dict:
    """Run the demo; returns the summary (also written to out/summary.json)."""
    import rclpy
    from geometry_msgs.msg import TwistStamped, Vector3Stamped
    from nav_msgs.msg import Odometry
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_msgs.msg import Float64

    out.mkdir(parents=True, exist_ok=True)
    logs = out / 'logs'
    logs.mkdir(exist_ok=True)
    env = dict(os.environ)
    env.setdefault('ROS_DOMAIN_ID', '42')
    os.environ['ROS_DOMAIN_ID'] = env['ROS_DOMAIN_ID']
    ros_args = ['--params-file', str(params)]
    procs = [NodeProcess(n, ros_args, logs / f'{n}.log', env)
             for n in ('simulator', 'reference_model', 'controller')]
    bag_dir = out / 'bag'
    if record:
        import shutil
        shutil.rmtree(bag_dir, ignore_errors=True)
        procs.append(NodeProcess('recorder', ros_args + ['-p', f'output:={bag_dir}'],
                                 logs / 'recorder.log', env))
    rclpy.init()
    node = rclpy.create_node('demo_driver')
    qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
    odom, ref, err = [], [], []
    node.create_subscription(Odometry, 'odom', odom.append, qos)
    node.create_subscription(TwistStamped, 'reference', ref.append, qos)
    node.create_subscription(Vector3Stamped, 'tracking_error', err.append, qos)
    pub_s = node.create_publisher(Float64, 'driver/steering', 10)
    pub_a = node.create_publisher(Float64, 'driver/acceleration', 10)
    try:
        # wait until the loop is connected: driver inputs reach both consumers
        deadline = time.monotonic() + 60.0
        while time.monotonic() < deadline and not (
                pub_s.get_subscription_count() >= 1 and pub_a.get_subscription_count() >= 1
                and odom and ref):
            rclpy.spin_once(node, timeout_sec=0.05)
            dead = [p.name for p in procs if not p.alive()]
            if dead:
                raise RuntimeError(f'node(s) exited early: {dead}; see {logs}')
        if time.monotonic() >= deadline:
            raise RuntimeError(f'nodes did not connect within 60 s; see {logs}')
        if record:
            time.sleep(1.0)   # let the recorder discover every topic
        n_odom0, n_err0 = len(odom), len(err)
        t0 = time.monotonic()
        next_pub = t0
        while (now := time.monotonic()) - t0 < DURATION_S:
            if now >= next_pub:
                s, a = driver_input(now - t0)
                pub_s.publish(Float64(data=s))
                pub_a.publish(Float64(data=a))
                next_pub += 0.02
            rclpy.spin_once(node, timeout_sec=0.005)
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
        codes = {p.name: p.stop() for p in procs}
    o = odom[n_odom0:]
    e = np.array([(m.vector.x, m.vector.y, m.vector.z) for m in err[n_err0:]])
    v = np.array([math.hypot(m.twist.twist.linear.x, m.twist.twist.linear.y) for m in o])
    r = np.array([m.twist.twist.angular.z for m in o])
    xy = np.array([(m.pose.pose.position.x, m.pose.pose.position.y) for m in o])
    summary = {
        'duration_s': DURATION_S,
        'odometry_messages': len(o),
        'final_speed_m_s': float(v[-1]),
        'max_speed_m_s': float(v.max()),
        'final_yaw_rate_rad_s': float(r[-1]),
        'distance_m': float(np.sum(np.hypot(*np.diff(xy, axis=0).T))),
        'final_position_m': [float(xy[-1, 0]), float(xy[-1, 1])],
        'speed_error_rms_m_s': float(np.sqrt(np.mean(e[:, 0] ** 2))),
        'side_slip_error_rms_rad': float(np.sqrt(np.mean(e[:, 1] ** 2))),
        'yaw_rate_error_rms_rad_s': float(np.sqrt(np.mean(e[:, 2] ** 2))),
        'exit_codes': codes,
    }
    if record:
        summary['bag'] = str(bag_dir)
        from .analysis.report import write_report
        summary['report'] = str(write_report(bag_dir, out / 'report'))
    (out / 'summary.json').write_text(json.dumps(summary, indent=2))
    return summary


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``python -m fourwd_sim.demo``."""
    ap = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    ap.add_argument('--out', type=Path, default=Path('demo_output'))
    ap.add_argument('--params', type=Path, default=config_path('model_car.yaml'))
    ap.add_argument('--no-record', action='store_true', help='skip the bag and the report')
    args = ap.parse_args(argv)
    try:
        s = run(args.out, args.params, record=not args.no_record)
    except RuntimeError as exc:
        print(f'demo: error: {exc}', file=sys.stderr)
        return 1
    print('closed-loop demo: accelerate to 3 m/s, then a 0.1 rad step steer')
    print(f"  odometry messages     {s['odometry_messages']}")
    print(f"  final speed           {s['final_speed_m_s']:.3f} m/s (max {s['max_speed_m_s']:.3f})")
    print(f"  final yaw rate        {s['final_yaw_rate_rad_s']:.3f} rad/s")
    print(f"  distance travelled    {s['distance_m']:.2f} m, "
          f"ends at ({s['final_position_m'][0]:.2f}, {s['final_position_m'][1]:.2f}) m")
    print(f"  tracking RMS errors   v {s['speed_error_rms_m_s']:.4f} m/s, "
          f"beta {math.degrees(s['side_slip_error_rms_rad']):.3f} deg, "
          f"r {s['yaw_rate_error_rms_rad_s']:.4f} rad/s")
    if 'report' in s:
        print(f"  bag                   {s['bag']}")
        print(f"  report                {s['report']}")
    print(f"  summary               {args.out / 'summary.json'}")
    bad = {k: c for k, c in s['exit_codes'].items() if c not in (0, -2)}
    if bad:
        print(f'demo: error: nodes exited uncleanly: {bad}', file=sys.stderr)
        return 1
    return 0


if __name__ == '__main__':
    sys.exit(main())
