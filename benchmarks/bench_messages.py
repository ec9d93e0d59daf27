"""
The controller's raw CDR readers against rclpy's ``deserialize_message``, per message.

``fourwd_sim.messages`` reads the few fields the controller uses straight from the
serialized bytes of Odometry, TwistStamped and JointState. A reader is kept only where it
is at least :data:`KEEP_RATIO` times faster than ``deserialize_message`` plus reading the
same fields (``test/test_messages.py`` holds both to the same values). Best of 5 runs of
20 000 messages each; no DDS involved.

Run: ``.venv/bin/python benchmarks/bench_messages.py``.
"""
from __future__ import annotations

import time
from typing import Callable

from fourwd_sim import messages
from geometry_msgs.msg import TwistStamped
from nav_msgs.msg import Odometry
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState

KEEP_RATIO = 2.0
N = 20_000


def samples() -> dict[str, tuple[bytes, type, Callable, Callable]]:
    """Return name -> (raw bytes, type, raw reader, the fields via deserialize_message)."""
    odom = Odometry()
    odom.header.frame_id, odom.child_frame_id = 'odom', 'base_link'
    odom.twist.twist.linear.x, odom.twist.twist.linear.y = 3.0, 0.1
    odom.twist.twist.angular.z = 0.4
    tw = TwistStamped()
    tw.header.frame_id = 'base_link'
    tw.twist.linear.x, tw.twist.angular.z = 2.0, 0.3
    js = JointState(name=list(messages.WHEEL_JOINTS), position=[0.0] * 4,
                    velocity=[30.0, 30.5, 29.5, 30.0])

    def via_rclpy_odom(raw: bytes):
        m = deserialize_message(raw, Odometry)
        t = m.twist.twist
        return m.header.stamp, t.linear.x, t.linear.y, t.angular.z

    def via_rclpy_twist(raw: bytes):
        m = deserialize_message(raw, TwistStamped)
        return m.header.stamp, m.twist.linear.x, m.twist.linear.y, m.twist.angular.z

    def via_rclpy_joints(raw: bytes):
        m = deserialize_message(raw, JointState)
        return m.header.stamp, tuple(m.velocity)

    return {
        'Odometry': (serialize_message(odom), Odometry, messages.odometry_twist,
                     via_rclpy_odom),
        'TwistStamped': (serialize_message(tw), TwistStamped, messages.twist_stamped,
                         via_rclpy_twist),
        'JointState': (serialize_message(js), JointState, messages.joint_velocities,
                       via_rclpy_joints),
    }


def per_message_us(read: Callable, raw: bytes) -> float:
    """Best of 5 of N reads, microseconds per message."""
    best = float('inf')
    for _ in range(5):
        t0 = time.perf_counter()
        for _ in range(N):
            read(raw)
        best = min(best, time.perf_counter() - t0)
    return 1e6 * best / N


def measure() -> dict[str, tuple[float, float]]:
    """Return name -> (raw reader us, deserialize_message us) per message."""
    out = {}
    for name, (raw, _, fast, slow) in samples().items():
        out[name] = (per_message_us(fast, raw), per_message_us(slow, raw))
    return out


def main() -> None:
    print(f'{"message":14s} {"raw reader":>12s} {"deserialize":>12s} {"ratio":>7s}  verdict')
    for name, (fast, slow) in measure().items():
        ratio = slow / fast
        verdict = 'keep' if ratio >= KEEP_RATIO else f'drop (< {KEEP_RATIO:g}x)'
        print(f'{name:14s} {fast:9.2f} us {slow:9.2f} us {ratio:6.1f}x  {verdict}')


if __name__ == '__main__':
    main()
