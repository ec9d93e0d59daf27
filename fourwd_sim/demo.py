"""
The main job: the closed loop in lockstep, a scripted drive, a bag and a report.

``python -m fourwd_sim.demo --out DIR`` (``make demo``): starts simulator
(sim time, lockstep), reference_model, controller and recorder with
``config/model_car.yaml``; once every node is up and connected it starts the
``driver`` with a straight acceleration to 3 m/s and then a 0.1 rad step
steer (``--drive FILE``: another driver script, e.g.
``config/identification_drive.yaml``, to its last input plus 1 s), and writes
the bag, the analysis report and a summary under DIR. In lockstep the run is
the same, bit for bit, on the first run on a fresh machine and on the tenth.
Run it inside ``tools/loopback-only``.
"""
from __future__ import annotations

import argparse
import json
import math
import os
from pathlib import Path
import sys

import numpy as np

from . import config_path, topics
from .errors import FourWDError
from .processes import NodeProcess, wait_for

#: (t s, steering rad, acceleration m/s^2) held from t on: to 3 m/s, cruise, step steer.
MANOEUVRE = ((0.0, 0.0, 1.5), (2.0, 0.0, 0.0), (4.0, 0.1, 0.0))
DURATION_S = 9.0
#: A driver script given with --drive runs to its last input plus this (s).
DRIVE_HOLD_S = 1.0
#: Bounded waits (wall seconds): nodes up and connected, the drive itself.
START_TIMEOUT_S = 60.0
RUN_TIMEOUT_S = 120.0


def driver_script() -> str:
    """Return the manoeuvre as a ``driver`` script (YAML)."""
    rows = '\n'.join(f'  - {{t: {t}, steering: {s}, acceleration: {a}}}' for t, s, a in MANOEUVRE)
    return f'inputs:\n{rows}\n'


def _stamp(m) -> float:
    return m.header.stamp.sec + m.header.stamp.nanosec * 1e-9


def _once(msgs: list, duration_s: float) -> list:
    """Messages in stamp order, each stamp once (lockstep re-announces t = 0 until it starts)."""
    seen: dict[float, object] = {}
    for m in msgs:
        seen.setdefault(_stamp(m), m)
    return [seen[t] for t in sorted(seen) if t <= duration_s + 1e-9]


def run(out: Path, params: Path, record: bool = True, drive: Path | None = None) -> dict:
    """Run the demo (or the ``drive`` script); returns the summary (also out/summary.json)."""
    import rclpy
    from geometry_msgs.msg import TwistStamped, Vector3Stamped
    from nav_msgs.msg import Odometry
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    out.mkdir(parents=True, exist_ok=True)
    logs = out / 'logs'
    logs.mkdir(exist_ok=True)
    script = out / 'drive.yaml'
    if drive is None:
        script.write_text(driver_script())
        duration, hold = DURATION_S, DURATION_S - MANOEUVRE[-1][0]
    else:
        from .core.loop.driver_script import load_driver_script

        end = load_driver_script(drive).end_s        # refuses a bad file in one line
        script.write_text(Path(drive).read_text())
        duration, hold = end + DRIVE_HOLD_S, DRIVE_HOLD_S
    env = dict(os.environ)
    env.setdefault('ROS_DOMAIN_ID', '42')
    os.environ['ROS_DOMAIN_ID'] = env['ROS_DOMAIN_ID']
    ros_args = ['--params-file', str(params)]
    sim_time = ['-p', 'use_sim_time:=true']
    procs = [NodeProcess('simulator', ros_args + ['-p', 'publish_clock:=true', '-p',
                                                  'real_time_factor:=0.0', '-p',
                                                  f'end_time_s:={duration}'],
                         logs / 'simulator.log', env)]
    procs += [NodeProcess(n, ros_args + sim_time, logs / f'{n}.log', env)
              for n in ('reference_model', 'controller')]
    bag_dir = out / 'bag'
    if record:
        import shutil
        shutil.rmtree(bag_dir, ignore_errors=True)
        procs.append(NodeProcess('recorder', ros_args + sim_time + ['-p', f'output:={bag_dir}'],
                                 logs / 'recorder.log', env))
    rclpy.init()
    node = rclpy.create_node('demo_observer')
    qos = QoSProfile(depth=2000, reliability=ReliabilityPolicy.RELIABLE)
    odom, ref, err = [], [], []
    subs = [node.create_subscription(Odometry, topics.ODOM, odom.append, qos),
            node.create_subscription(TwistStamped, topics.REFERENCE, ref.append, qos),
            node.create_subscription(Vector3Stamped, topics.TRACKING_ERROR, err.append, qos)]
    recording: dict[str, tuple[int, int]] = {}    # the recorder's status (record only)
    if record:
        from .bringup import unmatched
        from .nodes.recorder import watch_status
        recording = watch_status(node, '/recorder')

        def recorder_matched() -> bool:
            matched = {t: n for t, (n, _) in recording.items()}
            return bool(matched) and not unmatched(matched, node.count_publishers)

        def recorded(topic: str) -> int:
            return recording.get(f'/{topic}', (0, 0))[1]

    def wait(pred, timeout: float, what: str) -> None:
        wait_for(pred, timeout, what, lambda: rclpy.spin_once(node, timeout_sec=0.05), procs,
                 logs, RuntimeError, may_exit='driver')

    try:
        # up and connected before the drive starts: lockstep runs as fast as it
        # can, so whoever is late misses the start (the car waits at t = 0)
        wait(lambda: odom and all(s.get_publisher_count() > 0 for s in subs), START_TIMEOUT_S,
             'the nodes did not come up and connect')
        if record:
            # the recorder discovers the others on its own, sometimes seconds later
            wait(recorder_matched, START_TIMEOUT_S,
                 'the recorder was not matched with every publisher')
            # from here on it records what we receive (the state re-announced while the
            # nodes came up may have reached us only)
            before = {topics.ODOM: len(odom), topics.TRACKING_ERROR: len(err)}
        procs.append(NodeProcess('driver', sim_time + ['-p', f'scenario:={script}', '-p',
                                                       f'hold_s:={hold}'],
                                 logs / 'driver.log', env))
        driver = procs[-1]
        wait(lambda: not driver.alive(), RUN_TIMEOUT_S, 'the drive did not finish')
        if driver.proc.returncode != 0:
            raise RuntimeError(f'driver exited with {driver.proc.returncode}; see {logs}')
        wait(lambda: odom and _stamp(odom[-1]) >= duration - 1e-9 and err
             and _stamp(err[-1]) >= duration - 1e-9, 30.0, 'the loop did not reach the end')
        if record:
            # the recorder has what we received since it was matched (it reports once a
            # second)
            since = {topics.ODOM: len(odom) - before[topics.ODOM],
                     topics.TRACKING_ERROR: len(err) - before[topics.TRACKING_ERROR]}
            wait(lambda: all(recorded(t) >= n for t, n in since.items()), 30.0,
                 'the recorder did not record the whole run')
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
        codes = {p.name: p.stop() for p in procs}
    o, e = _once(odom, duration), _once(err, duration)
    e = np.array([(m.vector.x, m.vector.y, m.vector.z) for m in e])
    v = np.array([math.hypot(m.twist.twist.linear.x, m.twist.twist.linear.y) for m in o])
    r = np.array([m.twist.twist.angular.z for m in o])
    xy = np.array([(m.pose.pose.position.x, m.pose.pose.position.y) for m in o])
    summary = {
        'duration_s': duration,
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
    ap.add_argument('--drive', type=Path, help='another driver script to play (e.g. '
                    'config/identification_drive.yaml): to its last input plus 1 s')
    args = ap.parse_args(argv)
    try:
        s = run(args.out, args.params, record=not args.no_record, drive=args.drive)
    except FourWDError as exc:
        print(f'demo: error: {exc}', file=sys.stderr)
        return 2
    except RuntimeError as exc:
        print(f'demo: error: {exc}', file=sys.stderr)
        return 1
    if args.drive is None:
        print('closed-loop demo (lockstep): accelerate to 3 m/s, then a 0.1 rad step steer')
    else:
        print(f"closed-loop drive (lockstep): {args.drive}, {s['duration_s']:g} s")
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
