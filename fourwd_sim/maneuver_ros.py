"""
``fourwd-sim maneuver NAME --loop closed --ros``: a standard procedure through the nodes.

Starts ``simulator`` (sim time, lockstep, from the procedure's speed, to the plan's
length), ``reference_model``, ``controller`` (ground-truth feedback, default gains: the
offline loop's) and ``recorder`` on a parameters file of the car alone, and once every
node is up and the recorder is matched, ``path_driver`` with the procedure's plan.
The bag (``DIR/bag``) holds the latched ``maneuver`` topic; the values are taken from
it as ``fourwd-sim analyze DIR/bag`` takes them
(:func:`fourwd_sim.analysis.maneuver_bag.analyze_maneuver_bag`), and equal the offline
``--loop closed`` ones bit for bit. Node logs go to ``DIR/logs``. It runs on the
``ROS_DOMAIN_ID`` of the environment: give it a domain of its own (a second lockstep
simulator there would share ``/clock``), and on this machine a loopback-only network
namespace (``tools/loopback-only``).
"""
from __future__ import annotations

import json
import math
import os
from pathlib import Path
import shutil
import sys

from . import topics
from .analysis.maneuver import ClosedPlan, LOOP_PERIOD_S, ManeuverError, Run
from .analysis.maneuver_bag import analyze_maneuver_bag
from .params.flat_keys import ros_params_yaml, to_flat
from .params.model_params import ModelParams
from .processes import NodeProcess, wait_for

#: Bounded waits (wall seconds): nodes up and connected; the run, per simulated second.
START_TIMEOUT_S = 60.0
RUN_TIMEOUT_PER_S = 30.0
#: The topics whose every message the bag must hold (the probe counts them too).
COUNTED = (topics.ODOM, topics.TRACKING_ERROR, topics.CMD_TORQUES, topics.DRIVER_INPUT)


def maneuver_document(plan: ClosedPlan, options: dict) -> dict:
    """Return what the ``maneuver`` topic carries: the procedure, its options and plan."""
    sc = plan.scale
    return {'maneuver': plan.name, 'speed_m_s': plan.spec.speed_m_s, 'loop': 'closed',
            'scale': {'length': sc.length, 'time': sc.time, 'speed': sc.speed},
            'options': options, 'plan': plan.to_dict()}


def run(params: ModelParams, plan: ClosedPlan, out: Path, options: dict,
        progress=print) -> Run:
    """Run the plan through the nodes, record ``out/bag``, write the values from the bag."""
    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    from .bringup import unmatched
    from .messages import stamp_to_seconds
    from .nodes.recorder import watch_status

    out.mkdir(parents=True, exist_ok=True)
    logs, bag = out / 'logs', out / 'bag'
    logs.mkdir(exist_ok=True)
    shutil.rmtree(bag, ignore_errors=True)
    car_file = out / 'car.yaml'
    car_file.write_text('# the car of this run (fourwd-sim maneuver --ros)\n'
                        + ros_params_yaml(to_flat(params)))
    plan_file = out / 'maneuver.json'
    plan_file.write_text(json.dumps(maneuver_document(plan, options), indent=2) + '\n')
    env = dict(os.environ)
    speed = f'initial_speed:={plan.spec.speed_m_s!r}'
    base = ['--params-file', str(car_file), '-p', 'use_sim_time:=true']
    end = math.ceil(plan.duration_s / LOOP_PERIOD_S - 1e-9) * LOOP_PERIOD_S
    specs = {
        'simulator': ['--params-file', str(car_file), '-p', 'publish_clock:=true',
                      '-p', 'real_time_factor:=0.0', '-p', f'end_time_s:={end!r}', '-p', speed],
        'reference_model': base + ['-p', speed],
        'controller': base + ['-p', 'feedback:=ground_truth'],
        'recorder': ['-p', 'use_sim_time:=true', '-p', f'output:={bag}'],
    }
    procs = [NodeProcess(name, args, logs / f'{name}.log', env) for name, args in specs.items()]
    rclpy.init()
    node = rclpy.create_node('maneuver_observer')
    qos = QoSProfile(depth=5000, reliability=ReliabilityPolicy.RELIABLE)
    from geometry_msgs.msg import Vector3Stamped
    from nav_msgs.msg import Odometry
    from std_msgs.msg import Float64MultiArray

    got: dict[str, list] = {t: [] for t in COUNTED}
    kinds = {topics.ODOM: Odometry, topics.TRACKING_ERROR: Vector3Stamped,
             topics.CMD_TORQUES: Float64MultiArray, topics.DRIVER_INPUT: Vector3Stamped}
    subs = [node.create_subscription(kinds[t], t, got[t].append, qos) for t in COUNTED]
    recording = watch_status(node, '/recorder')

    def wait(pred, timeout: float, what: str) -> None:
        wait_for(pred, timeout, what, lambda: rclpy.spin_once(node, timeout_sec=0.05), procs,
                 logs, ManeuverError, may_exit='path_driver')

    def recorder_matched() -> bool:
        matched = {t: n for t, (n, _) in recording.items()}
        return bool(matched) and not unmatched(matched, node.count_publishers)

    try:
        progress(f'{plan.name}: starting the nodes (logs in {logs})')
        wait(lambda: got[topics.ODOM] and all(s.get_publisher_count() > 0 for s in subs[:3]),
             START_TIMEOUT_S, 'the nodes did not come up and connect')
        wait(recorder_matched, START_TIMEOUT_S,
             'the recorder was not matched with every publisher')
        before = {t: len(v) for t, v in got.items()}
        # it answers once the reference model, the recorder and we listen
        procs.append(NodeProcess('path_driver', ['-p', 'use_sim_time:=true', '-p',
                                                 f'maneuver:={plan_file}', '-p',
                                                 'wait_for_listeners:=3'],
                                 logs / 'path_driver.log', env))
        driver = procs[-1]
        progress(f'{plan.name}: driving {plan.duration_s:.2f} s in lockstep')
        wait(lambda: not driver.alive(), START_TIMEOUT_S + RUN_TIMEOUT_PER_S * end,
             'the procedure did not finish')
        if driver.proc.returncode != 0:
            raise ManeuverError(f'path_driver exited with {driver.proc.returncode}; see '
                                f"{logs / 'path_driver.log'}")

        def all_recorded() -> bool:
            return recording.get(f'/{topics.MANEUVER}', (0, 0))[1] >= 1 and all(
                recording.get(f'/{t}', (0, 0))[1] >= len(got[t]) - before[t] for t in COUNTED)

        # the controller answers the driver's last state too (the lane change ends when
        # the car has left the course, before the plan's length); the recorder reports
        # once a second
        wait(lambda: got[topics.DRIVER_INPUT], 30.0, 'no driver input came')
        last = max(stamp_to_seconds(m.header.stamp) for m in got[topics.DRIVER_INPUT])
        wait(lambda: got[topics.TRACKING_ERROR] and stamp_to_seconds(
             got[topics.TRACKING_ERROR][-1].header.stamp) >= last - 1e-9, 30.0,
             'the controller did not answer the last state')
        wait(all_recorded, 30.0, 'the recorder did not record the whole run')
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
        codes = {p.name: p.stop() for p in procs}
    bad = {k: c for k, c in codes.items() if c not in (0, -2)}
    if bad:
        raise ManeuverError(f'nodes exited uncleanly: {bad}; see {logs}')
    progress(f'{plan.name}: values from the bag {bag}')
    return analyze_maneuver_bag(bag, out)


if __name__ == '__main__':       # pragma: no cover - the CLI is the entry point
    sys.exit('use: fourwd-sim maneuver NAME --loop closed --ros --out DIR')
