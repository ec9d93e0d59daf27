"""The controller's inputs read from their bytes (messages.py) agree with rclpy's messages."""
from __future__ import annotations

import struct

from fourwd_sim import messages
from fourwd_sim.messages import joint_velocities, odometry_twist, twist_stamped
from geometry_msgs.msg import TwistStamped
from nav_msgs.msg import Odometry
import numpy as np
import pytest
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState

SPECIAL = (np.inf, -np.inf, np.nan, -0.0, 5e-324, 1.7976931348623157e308)


def random_header(rng: np.random.Generator, msg) -> None:
    # frame ids of every length mod 8: each shifts the alignment of what follows
    msg.header.frame_id = 'f' * int(rng.integers(0, 17))
    msg.header.stamp.sec = int(rng.integers(-2**31, 2**31))
    msg.header.stamp.nanosec = int(rng.integers(0, 10**9))


def values(rng: np.random.Generator, n: int) -> list[float]:
    v = rng.normal(scale=100.0, size=n)
    for k in range(n):
        if rng.random() < 0.2:
            v[k] = SPECIAL[int(rng.integers(0, len(SPECIAL)))]
    return [float(x) for x in v]


def same(a: float, b: float) -> bool:
    """Bit-for-bit equal floats (nan equal to nan, -0 apart from 0)."""
    return np.float64(a).tobytes() == np.float64(b).tobytes()


def cases(rng: np.random.Generator, n: int = 400):
    for _ in range(n):
        o = Odometry()
        random_header(rng, o)
        o.child_frame_id = 'c' * int(rng.integers(0, 17))
        # every field set, so that reading a neighbour's bytes shows
        p, q, t = o.pose.pose.position, o.pose.pose.orientation, o.twist.twist
        p.x, p.y, p.z, q.x, q.y, q.z, q.w = values(rng, 7)
        o.pose.covariance = np.array(values(rng, 36))
        t.linear.x, t.linear.y, t.linear.z, t.angular.x, t.angular.y, t.angular.z = \
            values(rng, 6)
        o.twist.covariance = np.array(values(rng, 36))
        j = JointState()
        random_header(rng, j)
        j.name = ['n' * int(rng.integers(0, 13)) for _ in range(int(rng.integers(0, 7)))]
        j.position = values(rng, int(rng.integers(0, 7)))
        j.velocity = values(rng, int(rng.integers(0, 7)))
        j.effort = values(rng, int(rng.integers(0, 7)))
        ts = TwistStamped()
        random_header(rng, ts)
        ts.twist = o.twist.twist
        yield o, j, ts


def check(o: Odometry, j: JointState, ts: TwistStamped) -> None:
    t, vx, vy, r = odometry_twist(serialize_message(o))
    tw = o.twist.twist
    assert t == o.header.stamp
    pairs = ((vx, tw.linear.x), (vy, tw.linear.y), (r, tw.angular.z))
    assert all(same(a, b) for a, b in pairs)
    t, vx, vy, r = twist_stamped(serialize_message(ts))
    assert t == ts.header.stamp
    pairs = ((vx, tw.linear.x), (vy, tw.linear.y), (r, tw.angular.z))
    assert all(same(a, b) for a, b in pairs)
    t, velocity = joint_velocities(serialize_message(j))
    assert t == j.header.stamp
    assert len(velocity) == len(j.velocity)
    assert all(same(a, b) for a, b in zip(velocity, j.velocity))


def test_fields_read_from_the_bytes_are_rclpys(rng) -> None:
    for o, j, ts in cases(rng):
        check(o, j, ts)


def test_other_encapsulations_go_through_rclpy(rng, monkeypatch) -> None:
    # as if the bytes were not little-endian CDR: rclpy deserialises, same values
    monkeypatch.setattr(messages, '_CDR_LE', ())
    for o, j, ts in cases(rng, 20):
        check(o, j, ts)


def test_truncated_bytes_raise() -> None:
    raw = serialize_message(Odometry())
    with pytest.raises(struct.error, match='buffer'):
        odometry_twist(raw[:100])


def test_each_raw_reader_is_at_least_twice_as_fast_as_rclpys(monkeypatch) -> None:
    # the reason they exist (benchmarks/bench_messages.py); a ratio within one run
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parent.parent / 'benchmarks'))
    import bench_messages

    monkeypatch.setattr(bench_messages, 'N', 2000)
    for name, (fast, slow) in bench_messages.measure().items():
        print(f'{name}: raw {fast:.2f} us, deserialize_message {slow:.2f} us')
        assert slow / fast >= bench_messages.KEEP_RATIO, name
    for name, (raw, _, fast, slow) in bench_messages.samples().items():
        assert fast(raw) == slow(raw), name


def test_ground_truth_odometry_has_a_small_diagonal_covariance() -> None:
    from fourwd_sim.messages import CarStateMessages, GROUND_TRUTH_VARIANCE

    odom = CarStateMessages('odom', 'base_link').odom
    for cov in (np.array(odom.pose.covariance), np.array(odom.twist.covariance)):
        np.testing.assert_array_equal(np.diag(cov.reshape(6, 6)), GROUND_TRUTH_VARIANCE)
        assert np.count_nonzero(cov) == 6                # diagonal only, never all zeros
