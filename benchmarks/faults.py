"""
Fault injection on the running loop (wall clock): :func:`run_faults` returns the checks.

1. Kill the controller (SIGKILL) mid-run: the simulator keeps publishing and
   the car coasts (zero torque after command_timeout_s).
2. Restart it: tracking resumes.
3. Kill and restart the reference model: meanwhile the controller holds a safe
   command (zero torque).
4. SIGTERM the recorder: its bag is complete (closed, every topic readable).
5. 10,000 malformed commands in a burst: no crash, no NaN, all rejections counted.

    tools/loopback-only .venv/bin/python benchmarks/faults.py
"""
from __future__ import annotations

from dataclasses import dataclass
import math
from pathlib import Path
import signal
import sys
import tempfile
import time

from _common import Probe, start_car
from fourwd_sim.messages import stamp_to_seconds
from fourwd_sim.params.node_settings import node_specs

#: The nodes' timeouts as the parameters file leaves them (the schema's defaults), s.
COMMAND_TIMEOUT_S = float(node_specs('simulator')['command_timeout_s'].default)
REFERENCE_TIMEOUT_S = float(node_specs('controller')['reference_timeout_s'].default)


def stamp(msg) -> float:
    """Return a stamped message's header stamp, s."""
    return stamp_to_seconds(msg.header.stamp)


def speed(msg) -> float:
    """Return an odometry message's planar speed, m/s."""
    return math.hypot(msg.twist.twist.linear.x, msg.twist.twist.linear.y)


@dataclass(frozen=True)
class Check:
    """One fault and whether the loop survived it as promised."""

    name: str
    ok: bool
    detail: str


def run_faults(domain: int = 72) -> list[Check]:
    """Inject every fault into a running loop on ``domain``; return one check each."""
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import Vector3Stamped
    from nav_msgs.msg import Odometry
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64, Float64MultiArray

    from fourwd_sim.bag.reader import read_bag

    checks: list[Check] = []
    qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
    with tempfile.TemporaryDirectory() as d:
        logdir = Path(d)
        bag = logdir / 'bag'
        sim, ref, ctl = start_car(logdir, domain)
        (rec,) = start_car(logdir, domain, names=('recorder',),
                           extra={'recorder': ['-p', f'output:={bag}']})
        p = Probe(domain, 'faults')
        odom: list = []
        joints: list = []
        err: list = []
        diag: list = []
        p.node.create_subscription(Odometry, 'odom', odom.append, qos)
        p.node.create_subscription(JointState, 'joint_states', joints.append, qos)
        p.node.create_subscription(Vector3Stamped, 'tracking_error', err.append, qos)
        p.node.create_subscription(DiagnosticArray, '/diagnostics', diag.append, qos)
        pa = p.node.create_publisher(Float64, 'driver/acceleration', 10)
        ps = p.node.create_publisher(Float64, 'driver/steering', 10)
        pt = p.node.create_publisher(Float64MultiArray, 'cmd/wheel_torques', 1000)
        assert p.spin_until(lambda: odom and err and pa.get_subscription_count() >= 2, 60)
        drive = {'a': 1.5}

        def feed() -> None:
            pa.publish(Float64(data=drive['a']))
            ps.publish(Float64(data=0.05))

        def run(seconds: float) -> None:
            end = time.monotonic() + seconds
            while time.monotonic() < end:
                feed()
                p.spin_until(lambda: False, 0.02)

        def run_until_stamped(msgs: list, t: float, timeout: float = 30.0) -> bool:
            """Drive on until a message stamped t or later is in (bounded)."""
            end = time.monotonic() + timeout
            while time.monotonic() < end:
                if msgs and stamp(msgs[-1]) >= t:
                    return True
                feed()
                p.spin_until(lambda: False, 0.02)
            return bool(msgs) and stamp(msgs[-1]) >= t

        def max_torque(states: list) -> float:
            return max((abs(e) for m in states for e in m.effort[:4]), default=math.nan)

        run(1.5)
        drive['a'] = 0.0
        run(1.0)
        v0 = speed(odom[-1])

        # 1. kill the controller. Judged by the stamps of what the simulator
        # published (its clock is the system clock here), not by when the
        # probe read it. After a SIGKILL, Fast DDS's shared-memory transport
        # can hold up a writer to the dead process for a second or more (see
        # the README); the simulator must carry on once it is let go.
        t_kill = time.time()
        ctl.stop(signal.SIGKILL)
        ran_on = run_until_stamped(odom, t_kill + 5.0) and run_until_stamped(joints, t_kill + 5.0)
        ts = [stamp(m) for m in odom if stamp(m) > t_kill]
        gap = max((b - a for a, b in zip(ts, ts[1:])), default=math.inf)
        # the stalls seen last up to 3 s from the kill: the 5th second is clear of them
        fifth = sum(1 for t in ts if t_kill + 4.0 < t <= t_kill + 5.0)
        checks.append(Check('controller killed: simulator keeps publishing',
                            ran_on and fifth >= 50,
                            f'{fifth} Hz in the 5th second, {len(ts) / 5.0:.1f} Hz over 5 s '
                            f'(longest gap {gap:.3f} s)'))
        # the last torque holds for command_timeout_s, then it coasts down steadily
        t_zero = t_kill + COMMAND_TIMEOUT_S + 0.1
        late = [m for m in joints if stamp(m) >= t_zero]
        vs = [speed(m) for m in odom if stamp(m) >= t_zero]
        coasting = len(vs) > 50 and all(b - a <= 1e-9 for a, b in zip(vs, vs[1:]))
        v1 = vs[-1] if vs else math.nan
        checks.append(Check('controller killed: zero torque, coasting',
                            len(late) > 50 and max_torque(late) < 1e-12 and v1 < v0 and coasting,
                            f'v {v0:.3f} -> {v1:.3f} m/s, never faster: {coasting}, '
                            f'largest torque {max_torque(late):.4f} N m'))

        # 2. restart the controller
        (ctl2,) = start_car(logdir, domain, names=('controller',))
        ne = len(err)
        p.spin_until(lambda: len(err) > ne + 50, 60, every=feed)
        run(2.0)
        e_v = abs(err[-1].vector.x)
        checks.append(Check('controller restarted: tracking resumes', e_v < 0.1,
                            f'|v error| {e_v:.4f} m/s'))

        # 3. kill / restart the reference model: no torque in any wheel state
        # stamped reference_timeout_s (and a step or two) after the kill
        t_kill = time.time()
        ref.stop(signal.SIGKILL)
        run_until_stamped(joints, t_kill + 1.5)
        late = [m for m in joints if stamp(m) >= t_kill + REFERENCE_TIMEOUT_S + 0.2]
        checks.append(Check('reference killed: controller holds a safe (zero-torque) command',
                            len(late) > 50 and max_torque(late) < 1e-12,
                            f'{len(late)} wheel states from +{REFERENCE_TIMEOUT_S + 0.2:.1f} s, '
                            f'largest torque {max_torque(late):.4f} N m'))
        (ref2,) = start_car(logdir, domain, names=('reference_model',))
        ne = len(err)
        p.spin_until(lambda: len(err) > ne + 50 and abs(err[-1].vector.z) < 0.2, 60,
                     every=feed)
        checks.append(Check('reference restarted: tracking resumes',
                            abs(err[-1].vector.z) < 0.2,
                            f'|r error| {abs(err[-1].vector.z):.4f} rad/s'))

        # 5. a burst of 10,000 malformed commands. The command subscription
        # keeps the latest 10 (KEEP_LAST: a newer command supersedes older
        # ones), so not all of a burst is delivered; every delivered one must
        # be rejected and counted.
        def diag_value(key: str) -> int:
            # the reference model publishes diagnostics too: the simulator's status only
            for m in reversed(diag):
                for st in m.status:
                    if st.name.endswith(': simulation'):
                        for kv in st.values:
                            if kv.key == key:
                                return int(kv.value)
            return 0
        ctl2.stop()       # only the burst publishes commands now
        # two diagnostics periods (1 Hz), so the counts include the last valid command
        p.spin_until(lambda: False, 2.2, every=feed)
        recv0 = diag_value('received[cmd/wheel_torques]')
        rej0 = diag_value('rejected_total')
        bad = [Float64MultiArray(data=[math.nan, 0.0, 0.0, 0.0]),
               Float64MultiArray(data=[1.0, 2.0]),
               Float64MultiArray(data=[1e9, 0.0, 0.0, 0.0]),
               Float64MultiArray(data=[math.inf] * 4)]
        for i in range(10000):
            pt.publish(bad[i % 4])
            if i % 500 == 0:
                p.executor.spin_once(timeout_sec=0.0)
        t_burst = time.monotonic()

        p.spin_until(lambda: time.monotonic() - t_burst > 2.5, 30, every=feed)
        delivered = diag_value('received[cmd/wheel_torques]') - recv0
        rejected = diag_value('rejected_total') - rej0
        finite = all(math.isfinite(m.twist.twist.linear.x) and math.isfinite(
            m.pose.pose.position.x) for m in odom)
        checks.append(Check('10,000 malformed commands: no crash, no NaN, every one counted',
                            sim.alive() and finite and rejected == delivered > 0,
                            f'{delivered} delivered (KEEP_LAST 10), {rejected} rejected, '
                            f'simulator alive {sim.alive()}'))

        # 4. SIGTERM the recorder
        code = rec.stop(signal.SIGTERM)
        data = read_bag(bag)
        complete = (bag / 'metadata.yaml').is_file() and len(data.get('/odom', [])) > 500
        checks.append(Check('recorder SIGTERM: bag closed and complete',
                            code == 0 and complete,
                            f'exit {code}, /odom {len(data.get("/odom", []))} messages, '
                            f'{len(data)} topics'))
        if code != 0:   # say why: the log goes with the temporary directory
            tail = rec.log_path.read_text().splitlines()[-25:]
            print('recorder log (last lines):\n  ' + '\n  '.join(tail))
        p.close()
        for proc in (sim, ref2):
            proc.stop()
    return checks


def main() -> int:
    checks = run_faults()
    width = max(len(c.name) for c in checks)
    for c in checks:
        print(f'{"PASS" if c.ok else "FAIL"}  {c.name:{width}s}  {c.detail}')
    ok = all(c.ok for c in checks)
    print('faults: ' + ('PASS' if ok else 'FAIL'))
    return 0 if ok else 1


if __name__ == '__main__':
    sys.exit(main())
