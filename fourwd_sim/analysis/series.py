"""Time series from a bag: arrays per quantity, on the header-stamp axis of the states."""
from __future__ import annotations

from dataclasses import dataclass, field
import math
from pathlib import Path

import numpy as np

from .. import topics
from ..bag.reader import bag_topics, BagError, read_bag
from ..core.model.vehicle import speed_and_side_slip


def _ns_to_s(t: list[int], t0: int) -> np.ndarray:
    return (np.asarray(t, dtype=np.int64) - t0) * 1e-9


def _stamp_ns(m) -> int:
    return int(m.header.stamp.sec) * 1_000_000_000 + int(m.header.stamp.nanosec)


def _stamped(msgs: list) -> list:
    """
    Return (header stamp ns, msg) pairs: the time each state holds at.

    Receive times may repeat on sim time, when messages arrive within one tick.
    """
    return [(_stamp_ns(m), m) for _, m in msgs]


def _by_latest(msgs: list, ref_recv: list[int], ref_stamp: list[int]) -> list:
    """
    Stamp unstamped messages with the newest reference stamp received at or before each.

    The simulator publishes odom, then joint_states and tyre_states, each tick.
    """
    idx = np.searchsorted(np.asarray(ref_recv, dtype=np.int64),
                          np.asarray([t for t, _ in msgs], dtype=np.int64), side='right') - 1
    return [(ref_stamp[max(i, 0)], m) for i, (_, m) in zip(idx, msgs)]


@dataclass
class RunSeries:
    """Everything the analyses use; missing topics give empty arrays."""

    t_odom: np.ndarray
    x: np.ndarray
    y: np.ndarray
    yaw: np.ndarray
    vx: np.ndarray
    vy: np.ndarray
    yaw_rate: np.ndarray
    t_ref: np.ndarray = field(default_factory=lambda: np.zeros(0))
    v_ref: np.ndarray = field(default_factory=lambda: np.zeros(0))
    beta_ref: np.ndarray = field(default_factory=lambda: np.zeros(0))
    r_ref: np.ndarray = field(default_factory=lambda: np.zeros(0))
    t_joint: np.ndarray = field(default_factory=lambda: np.zeros(0))
    omega: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))
    #: the wheel torques that acted over [t_joint[k-1], t_joint[k]] (what joint_states report)
    torque: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))
    steering: np.ndarray = field(default_factory=lambda: np.zeros(0))
    t_tyre: np.ndarray = field(default_factory=lambda: np.zeros(0))
    tyre: np.ndarray = field(default_factory=lambda: np.zeros((0, 4, 6)))
    t_err: np.ndarray = field(default_factory=lambda: np.zeros(0))
    err: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))

    @property
    def v(self) -> np.ndarray:
        return speed_and_side_slip(self.vx, self.vy)[0]

    @property
    def beta(self) -> np.ndarray:
        return speed_and_side_slip(self.vx, self.vy)[1]


def _ns(topic: str, names: list[str]) -> str | None:
    """Find the bag topic whose name ends with /topic (any namespace)."""
    for n in names:
        if n == topic or n.endswith('/' + topic):
            return n
    return None


def _once(msgs: list) -> list:
    """Drop re-announced stamped messages (lockstep repeats its state until it starts)."""
    if not msgs or not hasattr(msgs[0][1], 'header'):
        return msgs
    out = []
    last = None
    for t, m in msgs:
        key = (m.header.stamp.sec, m.header.stamp.nanosec)
        if key != last:
            out.append((t, m))
        last = key
    return out


def bag_params(bag: str | Path):
    """Return the car a bag was recorded with (its ``model_parameters``), or None."""
    from ..params.flat_keys import params_from_yaml
    from ..topics import MODEL_PARAMETERS

    declared = bag_topics(bag)
    matching = [t for t in declared or [] if _ns(MODEL_PARAMETERS, [t]) is not None]
    # one parameters topic: read it alone (the whole bag took 5 s of a 31 s drive's
    # identify); none or several (which comes first is the bag's order): read it all
    try:
        data = read_bag(bag, matching) if len(matching) == 1 else read_bag(bag)
    except BagError:            # declared, never published: as before, from the whole bag
        data = read_bag(bag)
    topic = _ns(MODEL_PARAMETERS, list(data))
    if topic is None or not data[topic]:
        return None
    return params_from_yaml(data[topic][-1][1].data, f'{bag}: {topic}')


def load_series(bag: str | Path) -> RunSeries:
    """Read a bag into :class:`RunSeries`; it must contain odometry."""
    data = {topic: _once(msgs) for topic, msgs in read_bag(bag).items()}
    names = list(data)
    odom_topic = _ns(topics.ODOM, names)
    if odom_topic is None or not data[odom_topic]:
        raise BagError(f"{bag}: bag has no odom messages (topics: {', '.join(sorted(names))})")
    od_recv = data[odom_topic]
    od = _stamped(od_recv)
    stamped = {topic: _stamped(msgs) if msgs and hasattr(msgs[0][1], 'header') else
               _by_latest(msgs, [t for t, _ in od_recv], [t for t, _ in od])
               for topic, msgs in data.items() if msgs}
    data = {topic: sorted(v, key=lambda tm: tm[0]) for topic, v in stamped.items()}
    od = data[odom_topic]
    t0 = od[0][0]
    yaw = [2 * math.atan2(m.pose.pose.orientation.z, m.pose.pose.orientation.w) for _, m in od]
    s = RunSeries(
        t_odom=_ns_to_s([t for t, _ in od], t0),
        x=np.array([m.pose.pose.position.x for _, m in od]),
        y=np.array([m.pose.pose.position.y for _, m in od]),
        yaw=np.unwrap(np.array(yaw)),
        vx=np.array([m.twist.twist.linear.x for _, m in od]),
        vy=np.array([m.twist.twist.linear.y for _, m in od]),
        yaw_rate=np.array([m.twist.twist.angular.z for _, m in od]))
    if (ref := _ns(topics.REFERENCE, names)) and data[ref]:
        r = data[ref]
        s.t_ref = _ns_to_s([t for t, _ in r], t0)
        lx = np.array([m.twist.linear.x for _, m in r])
        ly = np.array([m.twist.linear.y for _, m in r])
        s.v_ref, s.beta_ref = speed_and_side_slip(lx, ly)
        s.r_ref = np.array([m.twist.angular.z for _, m in r])
    if (js := _ns(topics.JOINT_STATES, names)) and data[js]:
        j = [m for _, m in data[js] if len(m.velocity) >= 4]
        s.t_joint = _ns_to_s([t for t, m in data[js] if len(m.velocity) >= 4], t0)
        s.omega = np.array([m.velocity[:4] for m in j]).reshape(-1, 4)
        s.torque = np.array([m.effort[:4] for m in j]).reshape(-1, 4)
        s.steering = np.array([m.position[4] if len(m.position) > 4 else 0.0 for m in j])
    if (ty := _ns(topics.TYRE_STATES, names)) and data[ty]:
        rows = [(t, m.data) for t, m in data[ty] if len(m.data) == 24]
        s.t_tyre = _ns_to_s([t for t, _ in rows], t0)
        s.tyre = np.array([d for _, d in rows]).reshape(-1, 4, 6)
    if (te := _ns(topics.TRACKING_ERROR, names)) and data[te]:
        e = data[te]
        s.t_err = _ns_to_s([t for t, _ in e], t0)
        s.err = np.array([(m.vector.x, m.vector.y, m.vector.z) for _, m in e]).reshape(-1, 3)
    return s


def series_from_csv(path: str | Path) -> RunSeries:
    """Read a ``fourwd-sim simulate`` CSV as a :class:`RunSeries`."""
    from ..errors import FourWDError

    try:
        with open(path) as fh:
            header = fh.readline().strip().split(',')
        data = np.loadtxt(path, delimiter=',', skiprows=1, ndmin=2)
    except (OSError, ValueError) as exc:
        raise FourWDError(f'{path}: not a readable simulate CSV ({exc})') from None
    col = {name: i for i, name in enumerate(header)}
    need = ('t', 'x', 'y', 'yaw', 'vx', 'vy', 'yaw_rate', 'steering')
    missing = [n for n in need if n not in col]
    if missing or data.shape[0] < 2:
        raise FourWDError(f"{path}: not a simulate CSV (missing {missing or 'rows'})")
    g = lambda n: data[:, col[n]]  # noqa: E731
    wheels = ('fl', 'fr', 'rl', 'rr')
    s = RunSeries(g('t'), g('x'), g('y'), g('yaw'), g('vx'), g('vy'), g('yaw_rate'))
    s.t_joint = g('t')
    s.omega = np.column_stack([g(f'omega_{w}') for w in wheels])
    # a CSV row's inputs act from its t on; RunSeries.torque[k] is what acted up
    # to t_k (as joint_states report it): one row later
    tau = np.column_stack([g(f'tau_{w}') for w in wheels])
    s.torque = np.vstack([tau[:1], tau[:-1]])
    s.steering = g('steering')
    if all(f'fz_{w}' in col for w in wheels):
        s.t_tyre = g('t')
        s.tyre = np.stack([np.column_stack([g(f'{q}_{w}') for q in
                                            ('slip', 'slip_angle', 'mu', 'fx', 'fy', 'fz')])
                           for w in wheels], axis=1)
    return s
