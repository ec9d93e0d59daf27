"""
Model verification against a recorded run: ``fourwd-sim validate BAG``.

The car's commands in the bag (steering and the four wheel torques) are replayed
through the nonlinear model, held between messages as the simulator holds them
(``command_timeout_s`` included), from the measured initial state; every
measurement the bag holds is compared with the model's. Pose drifts in any
open-loop replay: x, y and yaw are compared in windows re-anchored to the
measured pose every ``window_s``; the rest of the state runs on.

Times: a message with a header is placed at its stamp; one without (the
commands) at its log time plus the log-to-stamp offset of the stamped
topics (their median; a run whose offset drifts, such as one recorded on sim
time faster than real time, is mapped through the stamped topic's log times
instead).

``validation.json`` (pinned)::

    {"signals": {NAME: {"source", "unit", "rms", "max", "fit_percent", "lag_s"}},
     "duration_s": ..., "windows": [{"t0", "t1", "rms": {NAME: ...}}]}

fit = 100 (1 - ||y - y_sim|| / ||y - mean(y)||) %, null when the signal's
standard deviation is below :data:`FIT_FLOOR`; ``lag_s`` > 0: the model lags
the measurement (the peak of their cross-correlation).
"""
from __future__ import annotations

from dataclasses import dataclass, field
import json
import math
from pathlib import Path
import sys
from typing import Any, Iterable
import warnings

import numpy as np

from .series import _ns, _stamp_ns
from .. import topics
from ..bag.reader import BagCutShortWarning, BagError, read_bag_sequence
from ..description import STEERING_JOINT, WHEEL_JOINTS
from ..errors import FourWDError, InputError
from ..params.model_params import ModelParams

WHEELS = ('fl', 'fr', 'rl', 'rr')
#: name -> unit of every signal validation can compare.
SIGNAL_UNITS = {
    'x': 'm', 'y': 'm', 'yaw': 'rad', 'v_x': 'm/s', 'v_y': 'm/s', 'yaw_rate': 'rad/s',
    'odom.yaw_rate': 'rad/s', 'a_x': 'm/s^2', 'a_y': 'm/s^2', 'omega_fl': 'rad/s',
    'omega_fr': 'rad/s', 'omega_rl': 'rad/s', 'omega_rr': 'rad/s', 'steering': 'rad'}
#: Below this standard deviation a signal has no fit (a straight run's v_y), by unit.
FIT_FLOOR = {'m': 0.01, 'rad': 0.002, 'm/s': 0.01, 'rad/s': 0.01, 'm/s^2': 0.05}
#: Wheel speeds vary in tens of rad/s: their floor.
WHEEL_FIT_FLOOR_RAD_S = 0.1
#: Largest lag searched, s (and at most a quarter of the run).
MAX_LAG_S = 1.0
#: The replay's output grid, s (the model is interpolated to each measurement's stamps).
OUTPUT_STEP_S = 0.005
#: Below this speed (m/s) and yaw rate (rad/s) the run starts at rest.
AT_REST = 0.01
#: Windows shaded in the report: the ones where the model departs most.
WORST_WINDOWS = 3
#: A command within this of a physics step's start acts from that step, s.
STAMP_TOLERANCE_S = 1e-6
#: Offsets (stamp - log time) spread less than this are one constant offset, s.
CONSTANT_OFFSET_SPREAD_S = 0.05

STD = {
    'float64': 'std_msgs/msg/Float64',
    'array': 'std_msgs/msg/Float64MultiArray',
    'ackermann': 'ackermann_msgs/msg/AckermannDriveStamped',
    'joint_state': 'sensor_msgs/msg/JointState',
    'odom': 'nav_msgs/msg/Odometry',
    'imu': 'sensor_msgs/msg/Imu',
}

#: What each key of a topic map takes: types, their default, the keys of its mapping.
MAP_KEYS: dict[str, tuple[tuple[str, ...], str, tuple[str, ...]]] = {
    'steering': ((STD['float64'], STD['ackermann']), topics.CMD_STEERING,
                 ('topic', 'type', 'field')),
    'torques': ((STD['array'], STD['joint_state']), topics.CMD_TORQUES,
                ('topic', 'type', 'joints')),
    'odom': ((STD['odom'],), topics.ODOM, ('topic', 'type')),
    'imu': ((STD['imu'],), topics.IMU, ('topic', 'type')),
    'wheel_encoders': ((STD['joint_state'],), topics.WHEEL_ENCODERS, ('topic', 'type', 'joints')),
    'steering_measured': ((STD['joint_state'],), topics.JOINT_STATES, ('topic', 'type', 'joint')),
}
_DEFAULT_FIELD = {STD['float64']: 'data', STD['ackermann']: 'drive.steering_angle'}


class ValidationError(FourWDError):
    """A bag or topic map validation cannot use (one line, exit 2)."""


@dataclass(frozen=True)
class Source:
    """Where one input or measurement is in the bag."""

    key: str
    topic: str                  #: as given (relative names get the namespace)
    msgtype: str
    field: str = ''             #: steering: the dotted field that holds the angle (rad)
    joints: tuple[str, ...] = ()   #: torques / wheel_encoders: FL, FR, RL, RR joint names
    joint: str = ''             #: steering_measured: the joint whose position is the angle


def _source(key: str, value: Any, where: str) -> Source:
    types, default_topic, keys = MAP_KEYS[key]
    if isinstance(value, str):
        value = {'topic': value}
    if not isinstance(value, dict):
        raise ValidationError(f'{where}.{key}: expected a topic name or a mapping '
                              f"{{{', '.join(keys)}}}, got {value!r}")
    for k in value:
        if k not in keys:
            raise ValidationError(f"{where}.{key}: unknown key {k!r} (known: {', '.join(keys)})")
    topic = value.get('topic', default_topic)
    msgtype = value.get('type', types[0])
    if not isinstance(topic, str) or not topic.strip('/'):
        raise ValidationError(f'{where}.{key}.topic: expected a topic name, got {topic!r}')
    if msgtype not in types:
        raise ValidationError(f'{where}.{key}.type: {msgtype!r} is not one of '
                              f"{', '.join(types)}")
    joints = value.get('joints', WHEEL_JOINTS if msgtype == STD['joint_state'] else ())
    if not (isinstance(joints, (list, tuple)) and all(isinstance(j, str) for j in joints)) or \
            (joints and len(joints) != 4):
        raise ValidationError(f'{where}.{key}.joints: expected the FL, FR, RL, RR joint names, '
                              f'got {joints!r}')
    joint = value.get('joint', STEERING_JOINT)
    if not isinstance(joint, str):
        raise ValidationError(f'{where}.{key}.joint: expected a joint name, got {joint!r}')
    fld = value.get('field', _DEFAULT_FIELD.get(msgtype, ''))
    if not isinstance(fld, str):
        raise ValidationError(f'{where}.{key}.field: expected a dotted field, got {fld!r}')
    return Source(key, topic, msgtype, fld, tuple(joints), joint)


def topic_map(raw: Any = None, where: str = 'topics') -> dict[str, Source]:
    """Return the sources of every key: the defaults, with what ``raw`` (MAP.yaml) changes."""
    raw = {} if raw is None else raw
    if not isinstance(raw, dict):
        raise ValidationError(f'{where}: expected a mapping of {", ".join(MAP_KEYS)}')
    for k in raw:
        if k not in MAP_KEYS:
            raise ValidationError(f"{where}: unknown key {k!r} (known: {', '.join(MAP_KEYS)})")
    return {k: _source(k, raw.get(k, {}), where) for k in MAP_KEYS}


def load_topic_map(path: str | Path) -> dict[str, Source]:
    """Read a MAP.yaml (see :data:`MAP_KEYS`); one line on anything wrong."""
    import yaml

    try:
        raw = yaml.safe_load(Path(path).read_text())
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
        raise ValidationError(f'{path}: not a readable YAML topic map '
                              f'({type(exc).__name__})') from None
    return topic_map(raw, str(path))


def resolve(topic: str, namespace: str) -> str:
    """Return the bag name of ``topic``: absolute as it is, relative under the namespace."""
    if topic.startswith('/'):
        return topic
    return f"{namespace.rstrip('/')}/{topic}"


def _find_namespace(names: Iterable[str], sources: dict[str, Source]) -> str:
    """Return the one namespace whose torque topic the bag holds ('' if none or the root)."""
    rel = sources['torques'].topic
    if rel.startswith('/'):
        return ''
    found = sorted({n[:-len(rel) - 1] for n in names if n.endswith('/' + rel)})
    if len(found) > 1:
        raise ValidationError(f"the bag holds {rel} of several cars ({', '.join(found)}): "
                              'give --namespace')
    return found[0] if found else ''


# -- reading ---------------------------------------------------------------------------
@dataclass
class Series:
    """One quantity: times (s since the run's origin, sorted, unique) and values (n, k)."""

    t: np.ndarray
    y: np.ndarray
    source: str


def _field(m, dotted: str) -> float:
    for part in dotted.split('.'):
        m = getattr(m, part)
    return float(m)


def _joint_values(m, joints: tuple[str, ...], attr: str) -> list[float] | None:
    values = list(getattr(m, attr))
    names = list(m.name)
    if joints and names:
        if not all(j in names for j in joints):
            return None
        idx = [names.index(j) for j in joints]
    else:
        idx = list(range(len(joints) or 4))
    if max(idx) >= len(values):
        return None
    return [float(values[i]) for i in idx]


def _values(src: Source, m) -> list[float] | None:
    """Return the numbers a message gives for its key; None if it gives none (wrong shape)."""
    k = src.key
    if k == 'steering':
        return [_field(m, src.field)]
    if k == 'torques':
        if src.msgtype == STD['joint_state']:
            return _joint_values(m, src.joints, 'effort')
        return [float(v) for v in m.data] if len(m.data) == 4 else None
    if k == 'odom':
        q = m.pose.pose.orientation
        return [m.pose.pose.position.x, m.pose.pose.position.y,
                2.0 * math.atan2(q.z, q.w) if (q.z or q.w) else 0.0,
                m.twist.twist.linear.x, m.twist.twist.linear.y, m.twist.twist.angular.z]
    if k == 'imu':
        return [m.angular_velocity.z, m.linear_acceleration.x, m.linear_acceleration.y]
    if k == 'wheel_encoders':
        return _joint_values(m, src.joints, 'velocity')
    values = _joint_values(m, (src.joint,), 'position')     # steering_measured
    return values


@dataclass
class Recording:
    """What a bag holds for validation: series by key, the time origin (ns), notes."""

    series: dict[str, Series]
    origin_ns: int
    notes: list[str] = field(default_factory=list)
    #: how well the commands' times are known, s: the spread of the log-to-stamp offset,
    #: or a state period where commands are placed by the states they answer
    command_time_resolution_s: float = 0.0


def read_recording(bag: str | Path, sources: dict[str, Source], namespace: str | None = None
                   ) -> Recording:
    """Read the inputs and measurements of ``sources`` from a bag; one line on what is wrong."""
    notes: list[str] = []
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter('always', BagCutShortWarning)
        data: dict[str, list] = {}
        for i, (topic, log_ns, m) in enumerate(read_bag_sequence(bag)):
            data.setdefault(topic, []).append((log_ns, m, i))
        names = list(data)
        if namespace is None:
            namespace = _find_namespace(names, sources)
            if namespace:
                notes.append(f'topics of {namespace} (the one car in the bag)')
        wanted = {k: resolve(s.topic, namespace) for k, s in sources.items()}
        present = {k: t for k, t in wanted.items() if t in names}
        for key in ('torques', 'steering'):
            if key not in present:
                raise ValidationError(
                    f'{bag}: no {key} command on {wanted[key]} (validation replays the '
                    'steering and wheel torque commands; a car commanded in speed or duty '
                    'cannot be replayed; map another topic with --topics)'
                    f'{_listing(names)}')
    for w in caught:
        if issubclass(w.category, BagCutShortWarning):
            notes.append(f'the bag was cut short: {w.message}')
    raw: dict[str, list[tuple[int, int | None, list[float], int]]] = {}
    for key, topic in present.items():
        src = sources[key]
        rows = []
        bad = 0
        for log_ns, m, order in data.get(topic, []):
            kind = getattr(m, '__msgtype__', src.msgtype)
            if kind != src.msgtype:
                raise ValidationError(f'{bag}: {topic} is {kind}, not {src.msgtype} '
                                      f'(set its type in --topics)')
            try:
                values = _values(src, m)
            except (AttributeError, TypeError, ValueError):
                raise ValidationError(f'{bag}: {topic} ({kind}) has no field {src.field!r}'
                                      ) from None
            if values is None or not all(math.isfinite(v) for v in values):
                bad += 1
                continue
            rows.append((log_ns, _stamp_ns(m) if hasattr(m, 'header') else None, values, order))
        if bad:
            notes.append(f'{topic}: {bad} message(s) without usable values skipped')
        if rows:
            raw[key] = rows
    for key in ('torques', 'steering'):
        if key not in raw:
            raise ValidationError(f'{bag}: {present[key]} holds no usable {key} command')
    offset = _log_to_stamp(raw, notes)
    # a bag with /clock was recorded on sim time (lockstep: a command answering state t
    # acts from t on); without it on a wall clock, where the simulator applies a command
    # at its first tick after it arrived
    sim_time = _ns('clock', names) is not None
    wall_ticks = hasattr(offset, 'state_stamps') and not sim_time
    times: dict[str, np.ndarray] = {}
    for key, rows in raw.items():
        unstamped = all(s is None for _, s, _, _ in rows)
        if wall_ticks and unstamped:
            stamps = offset.state_stamps
            k = np.searchsorted(stamps, np.array([lg for lg, _, _, _ in rows]), side='left')
            times[key] = stamps[np.clip(k, 0, stamps.size - 1)]
        else:
            times[key] = np.array([s if s is not None and s > 0 else offset(lg, i)
                                   for lg, s, _, i in rows], dtype=np.int64)
        if hasattr(offset, 'state_stamps') and unstamped:
            times[key] = _one_per_state(times[key], offset.state_stamps)
    if wall_ticks:
        notes[:] = [('log times follow the stamps to within a state period only (a wall '
                     'clock with jitter): each command placed at the first state after it '
                     'was logged') if n.startswith('log times do not follow') else n
                    for n in notes]
    answered = _answered_stamps(data, raw, sources, namespace) \
        if hasattr(offset, 'state_stamps') and sim_time else None
    if answered is not None:
        # our controller's commands on sim time: each at the state it answered, exactly
        times['steering'] = times['torques'] = answered
        notes.append('commands placed at the states they answered (the tracking_error '
                     'stamps published with them)')
        offset.resolution_s = 0.0
    origin = min(int(t.min()) for t in times.values())
    series = {}
    for key, rows in raw.items():
        t = (times[key] - origin) * 1e-9
        y = np.array([v for _, _, v, _ in rows], dtype=float)
        order = np.argsort(t, kind='stable')
        t, y = t[order], y[order]
        keep = np.append(t[1:] > t[:-1], True)          # a repeated stamp: the last one
        if not keep.all():
            notes.append(f'{present[key]}: {int((~keep).sum())} repeated stamp(s) dropped')
        series[key] = Series(t[keep], y[keep], present[key])
    resolution = float(getattr(offset, 'resolution_s', 0.0))
    ticks = series.get('steering_measured') or series.get('odom')
    if not hasattr(offset, 'state_stamps') and ticks is not None and ticks.t.size > 1 \
            and _ns(topics.MODEL_PARAMETERS, names) is not None:
        # this package's simulator applies a command at its next tick: on its wall clock
        # a command logged between two states acts up to a state period later (its servo,
        # ideal, fitted an 8 +- 0.5 ms dead time and a 45.6 rad/s rate limit without this)
        resolution = max(resolution, float(np.median(np.diff(ticks.t))))
    return Recording(series, origin, notes, resolution)


def _answered_stamps(data: dict, raw: dict, sources: dict[str, Source],
                     namespace: str) -> np.ndarray | None:
    """
    Return the stamp of the state each command answered, where the bag tells it; else None.

    This package's controller publishes ``cmd/steering``, ``cmd/wheel_torques`` and
    ``tracking_error`` (stamped with the state it answered) together, one of each per
    answer: with the default command topics, every command usable and as many of each,
    the k-th command answered the k-th error's state.
    """
    if (sources['steering'].topic, sources['torques'].topic) != (topics.CMD_STEERING,
                                                                 topics.CMD_TORQUES):
        return None
    errors = data.get(resolve(topics.TRACKING_ERROR, namespace), [])
    counts = {len(data.get(resolve(sources[k].topic, namespace), [])) for k in
              ('steering', 'torques')} | {len(raw['steering']), len(raw['torques'])}
    if not errors or counts != {len(errors)}:
        return None
    return np.array([_stamp_ns(m) for _, m, _ in errors], dtype=np.int64)


def _listing(names: list[str]) -> str:
    return f" (the bag has: {', '.join(sorted(names)[:12])})" if names else ''


def _log_to_stamp(raw: dict, notes: list[str]):
    """
    Return the map (log time ns, place in the bag) -> stamp ns for messages without a header.

    One offset where each stamped topic keeps one, to within
    :data:`CONSTANT_OFFSET_SPREAD_S` and a quarter of the sample period (a real car on its
    wall clock): the median of stamp - log time of the least delayed topic. Otherwise (a
    recorder on sim time logs with the newest /clock it has, a period or more late, and a
    command and the state it answers can share a log time): the stamp of the newest state
    the bag holds before the message, as the simulator applies a command answering state t
    from t on.
    """
    pairs = [(lg, s, i) for rows in raw.values() for lg, s, _, i in rows
             if s is not None and s > 0]
    if not pairs:
        notes.append('no stamped topic: commands and measurements on the log time')
        return lambda lg, i: lg
    arr = np.array(pairs, dtype=np.int64)
    stamps = np.unique(arr[:, 1])
    period = float(np.median(np.diff(stamps))) * 1e-9 if stamps.size > 1 else math.inf
    # per topic: a sensor's stamp is when it sampled (an IMU's dead time before its log),
    # so each topic keeps its own offset; the commands take the least delayed one's
    spread, offsets = 0.0, []
    for rows in raw.values():
        off = np.array([s - lg for lg, s, _, _ in rows if s is not None and s > 0],
                       dtype=np.int64)
        if off.size:
            lo, hi = np.percentile(off, [5, 95])
            spread = max(spread, float(hi - lo) * 1e-9)
            offsets.append(int(np.median(off)))
    if spread <= min(CONSTANT_OFFSET_SPREAD_S, 0.25 * period):
        med = max(offsets)

        def shifted(lg: int, i: int) -> int:
            return lg + med
        shifted.resolution_s = spread     # type: ignore[attr-defined]
        return shifted
    arr = arr[np.argsort(arr[:, 2], kind='stable')]
    newest = np.maximum.accumulate(arr[:, 1])
    notes.append('log times do not follow the stamps (a recording on sim time): each '
                 'command placed at the newest state before it in the bag')

    def place(lg: int, i: int) -> int:
        k = int(np.searchsorted(arr[:, 2], i)) - 1
        return int(newest[max(k, 0)])
    place.state_stamps = stamps     # type: ignore[attr-defined]
    place.resolution_s = period     # type: ignore[attr-defined]
    return place


def _one_per_state(t: np.ndarray, stamps: np.ndarray) -> np.ndarray:
    """
    Move a command placed at the same state as its predecessor to the next state.

    The recorder takes its subscriptions in its executor's order, not in arrival order:
    the answer to state t can come before state t in the bag, and would be placed at
    t - dt with the answer to t - dt. Each state is answered once, in order (sim time).
    """
    out = t.copy()
    for k in range(1, out.size):
        # relative to the placement, never to the moved one: the answers to a state the
        # loop re-announced at its start stay at that state, not a run of later ones
        if t[k] == t[k - 1]:
            j = int(np.searchsorted(stamps, t[k], side='right'))
            out[k] = stamps[j] if j < stamps.size else t[k]
    return out


# -- replay ------------------------------------------------------------------------------
@dataclass
class Replay:
    """The model's run on its grid (s): states (n, NX), achieved inputs (n, NU), a_x, a_y."""

    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    ax: np.ndarray
    ay: np.ndarray
    travel: np.ndarray          #: (n, 4) wheel angles turned since the start, rad
    rejected: int = 0


def _at(s: Series | None, t: float, col: int | slice = slice(None)):
    """Return a series at t (linear between samples, held past its ends); None if absent."""
    if s is None or s.t.size == 0:
        return None
    y = s.y[:, col]
    if y.ndim == 1:
        return float(np.interp(t, s.t, y))
    return np.array([np.interp(t, s.t, y[:, j]) for j in range(y.shape[1])])


def initial_state(params: ModelParams, rec: Recording, t0: float) -> np.ndarray:
    """Return the measured state at t0: speed from odom (else encoders), r from IMU or odom."""
    from ..core.model.vehicle import (free_rolling_state, OMEGA_FL, VX, VY, X, Y, YAW,
                                      YAW_RATE)

    s = rec.series
    od, imu, enc = s.get('odom'), s.get('imu'), s.get('wheel_encoders')
    radius = 0.5 * (params.front_static_radius + params.rear_static_radius)
    if od is not None:
        pose = _at(od, t0, slice(0, 3))
        vx, vy = _at(od, t0, 3), _at(od, t0, 4)
    else:
        pose = np.zeros(3)
        vx = float(np.mean(_at(enc, t0))) * radius if enc is not None else 0.0
        vy = 0.0
    r = _at(imu, t0, 0) if imu is not None else (_at(od, t0, 5) if od is not None else 0.0)
    at_rest = math.hypot(vx, vy) < AT_REST and abs(r) < AT_REST
    x = free_rolling_state(params, 0.0 if at_rest else max(vx, 0.0))
    if not at_rest:
        x[VX], x[VY], x[YAW_RATE] = vx, vy, r
        if enc is not None:
            x[OMEGA_FL:OMEGA_FL + 4] = _at(enc, t0)
    x[X], x[Y], x[YAW] = pose
    return x


def replay(params: ModelParams, rec: Recording, t0: float, t1: float, window_s: float,
           command_timeout_s: float, physics_dt_s: float = 1e-3,
           settled: bool = False) -> Replay:
    """
    Run the model on the recorded commands from t0 to t1 (s), pose re-anchored per window.

    ``settled``: the actuators start settled on the commands that hold at t0, the servo
    at the measured angle (else the command plus its bias), as for a window taken from
    the middle of a run; else at rest, as the car starts.
    """
    from .maneuver import body_accelerations
    from ..core.loop.stepping import SteppingSession
    from ..core.model.vehicle import X, YAW

    s = rec.series
    session = SteppingSession(params, physics_dt_s, 0.0, command_timeout_s)
    session.batch.set_state(0, initial_state(params, rec, t0))
    od = s.get('odom')
    steer, tq = s['steering'], s['torques']
    # the commands that hold at t0, then each one at its time (session time = t - t0)
    events: list[tuple[float, int, Any]] = []
    k = int(np.searchsorted(steer.t, t0, side='right')) - 1
    if k >= 0:
        events.append((steer.t[k], 0, float(steer.y[k, 0])))
    events += [(t, 0, float(v)) for t, v in zip(steer.t[k + 1:], steer.y[k + 1:, 0]) if t <= t1]
    if settled and k >= 0:
        kt = int(np.searchsorted(tq.t, t0, side='right')) - 1
        angle = _at(s.get('steering_measured'), t0, 0)
        session.hold_commands(0, float(steer.y[k, 0]), tq.y[kt] if kt >= 0 else np.zeros(4),
                              angle)
    k = int(np.searchsorted(tq.t, t0, side='right')) - 1
    events += [(t, 1, v) for t, v in zip(tq.t[max(k, 0):], tq.y[max(k, 0):]) if t <= t1]
    events.sort(key=lambda e: (e[0], e[1]))
    n = int(math.floor((t1 - t0) / OUTPUT_STEP_S + 1e-9)) + 1
    grid = t0 + OUTPUT_STEP_S * np.arange(n)
    xs = np.empty((n, session.state(0).size))
    us = np.empty((n, session.achieved_input(0).size))
    travel = np.empty((n, 4))
    rejected = 0
    anchor = t0 + window_s
    e = 0
    for i, tg in enumerate(grid):
        # a measurement at t is of the state before a command logged at t (the car
        # published, then was commanded): commands at tg act after its sample
        while e < len(events) and events[e][0] < tg - 1e-12:
            te, kind, value = events[e]
            e += 1
            if te > t0:
                # a command a nanosecond before a step's start acts from that step (as
                # one a nanosecond after does): stamps are whole ns, steps are not
                session.advance_to(te - t0 + STAMP_TOLERANCE_S)
            try:
                if kind == 0:
                    session.set_steering(0, value)
                else:
                    session.set_torques(0, value, te - t0)
            except InputError:
                rejected += 1           # the simulator refuses it too: the last one holds
        session.advance_to(tg - t0)
        if od is not None and tg >= anchor - 1e-9:
            x = session.state(0).copy()
            x[X:YAW + 1] = _at(od, tg, slice(0, 3))
            session.batch.set_state(0, x)
            anchor += window_s
        xs[i] = session.state(0)
        us[i] = session.achieved_input(0)
        travel[i] = session.wheel_travel[0]
    ax, ay = body_accelerations(xs, us, params)
    return Replay(grid, xs, us, ax, ay, travel, rejected)


# -- comparison -----------------------------------------------------------------------------
def _measured(rec: Recording) -> dict[str, tuple[Series, int]]:
    """Return name -> (series, column) of every signal the bag measures."""
    s = rec.series
    out: dict[str, tuple[Series, int]] = {}
    if 'odom' in s:
        for j, name in enumerate(('x', 'y', 'yaw', 'v_x', 'v_y')):
            out[name] = (s['odom'], j)
    if 'imu' in s:
        out['yaw_rate'] = (s['imu'], 0)
        out['a_x'], out['a_y'] = (s['imu'], 1), (s['imu'], 2)
        if 'odom' in s:
            out['odom.yaw_rate'] = (s['odom'], 5)
    elif 'odom' in s:
        out['yaw_rate'] = (s['odom'], 5)
    if 'wheel_encoders' in s:
        for j, w in enumerate(WHEELS):
            out[f'omega_{w}'] = (s['wheel_encoders'], j)
    if 'steering_measured' in s:
        out['steering'] = (s['steering_measured'], 0)
    return out


def _model_signal(name: str, rp: Replay) -> np.ndarray:
    from ..core.model.vehicle import (OMEGA_FL, STEERING, VX, VY, X, Y, YAW, YAW_RATE)

    cols = {'x': X, 'y': Y, 'yaw': YAW, 'v_x': VX, 'v_y': VY, 'yaw_rate': YAW_RATE,
            'odom.yaw_rate': YAW_RATE, 'omega_fl': OMEGA_FL, 'omega_fr': OMEGA_FL + 1,
            'omega_rl': OMEGA_FL + 2, 'omega_rr': OMEGA_FL + 3}
    if name == 'a_x':
        return rp.ax
    if name == 'a_y':
        return rp.ay
    if name == 'steering':
        return rp.u[:, STEERING]
    return rp.x[:, cols[name]]


def encoder_speeds(rp: Replay, t: np.ndarray, wheel: int) -> np.ndarray:
    """
    Return the model's encoder reading at t (rad/s), as an encoder measures.

    The angle turned since the previous sample over the time between them (the first
    sample: the wheel's speed).
    """
    from ..core.model.vehicle import OMEGA_FL

    angle = np.interp(t, rp.t, rp.travel[:, wheel])
    out = np.empty(t.size)
    out[0] = np.interp(t[0], rp.t, rp.x[:, OMEGA_FL + wheel])
    out[1:] = np.diff(angle) / np.diff(t)
    return out


def _floor(name: str) -> float:
    return WHEEL_FIT_FLOOR_RAD_S if name.startswith('omega_') else FIT_FLOOR[SIGNAL_UNITS[name]]


def _lag(t: np.ndarray, y: np.ndarray, y_sim: np.ndarray, duration: float) -> float:
    """Lag (s) of the model behind the measurement: the peak of their cross-correlation."""
    dt = max(float(np.median(np.diff(t))), OUTPUT_STEP_S) if t.size > 1 else OUTPUT_STEP_S
    grid = np.arange(t[0], t[-1], dt)
    if grid.size < 8:
        return 0.0
    a = np.interp(grid, t, y)
    b = np.interp(grid, t, y_sim)
    a, b = a - a.mean(), b - b.mean()
    m = max(1, min(int(MAX_LAG_S / dt), int(0.25 * duration / dt), grid.size - 2))
    lags = np.arange(-m, m + 1)
    c = [float(np.dot(a[max(0, -k):a.size - max(0, k)], b[max(0, k):b.size - max(0, -k)]))
         for k in lags]
    return float(lags[int(np.argmax(c))] * dt)


def compare(rec: Recording, rp: Replay, window_s: float) -> dict:
    """Return validation.json's document for a replay of a recording."""
    t0, t1 = float(rp.t[0]), float(rp.t[-1])
    duration = t1 - t0
    edges = t0 + window_s * np.arange(int(math.ceil(duration / window_s - 1e-9)) + 1)
    edges = np.append(edges[edges < t1 - 1e-9], t1)
    signals: dict[str, dict] = {}
    errors: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    for name, (s, col) in _measured(rec).items():
        inside = (s.t >= t0 - 1e-9) & (s.t <= t1 + 1e-9)
        t, y = s.t[inside], s.y[inside, col]
        if t.size < 2:
            continue
        model = _model_signal(name, rp)
        if name == 'yaw':
            y, model = np.unwrap(y), np.unwrap(model)
        y_sim = np.interp(t, rp.t, model)
        if name.startswith('omega_') and s is rec.series.get('wheel_encoders'):
            y_sim = encoder_speeds(rp, t, WHEELS.index(name[-2:]))
        if name in ('x', 'y', 'yaw'):
            # re-anchored per window: the model's pose at each window's start is measured
            w = np.clip(np.searchsorted(edges, t, side='right') - 1, 0, edges.size - 2)
            y_sim = y_sim - np.interp(edges[w], rp.t, model) + np.interp(edges[w], t, y)
        err = y - y_sim
        errors[name] = (t, err)
        spread = float(np.std(y))
        fit = None
        if spread >= _floor(name):
            fit = 100.0 * (1.0 - float(np.linalg.norm(err) / np.linalg.norm(y - y.mean())))
        signals[name] = {
            'source': s.source, 'unit': SIGNAL_UNITS[name],
            'rms': float(np.sqrt(np.mean(err ** 2))), 'max': float(np.max(np.abs(err))),
            'fit_percent': fit,
            'lag_s': _lag(t, y, y_sim, duration) if fit is not None else None}
    windows = []
    for a, b in zip(edges[:-1], edges[1:]):
        rms = {}
        for name, (t, err) in errors.items():
            sel = (t >= a - 1e-9) & (t < b - 1e-9) if b < t1 else (t >= a - 1e-9)
            rms[name] = float(np.sqrt(np.mean(err[sel] ** 2))) if sel.any() else None
        windows.append({'t0': float(a - t0), 't1': float(b - t0), 'rms': rms})
    return {'signals': signals, 'duration_s': duration, 'windows': windows}


def worst_windows(doc: dict, n: int = WORST_WINDOWS) -> list[int]:
    """Return the windows where the model departs most (rms over the signal's, summed)."""
    overall = {k: v['rms'] for k, v in doc['signals'].items() if v['rms'] > 0.0}
    score = [sum(w['rms'][k] / overall[k] for k in overall if w['rms'].get(k) is not None)
             for w in doc['windows']]
    return sorted(np.argsort(score)[::-1][:n].tolist())


# -- the command ----------------------------------------------------------------------------
def default_command_timeout_s() -> float:
    """Return the simulator's default ``command_timeout_s`` (s): how replays hold commands."""
    from ..params.node_settings import NODE_SPECS

    return float({sp.key: sp.default for sp in NODE_SPECS['simulator']}['command_timeout_s'])


def validate(bag: str | Path, params: ModelParams, out: str | Path,
             sources: dict[str, Source] | None = None, namespace: str | None = None,
             window_s: float = 2.0, command_timeout_s: float | None = None,
             log=print) -> dict:
    """Replay a bag's commands through the model, compare, write validation.json and report.md."""
    if not (math.isfinite(window_s) and window_s > 0.0):
        raise ValidationError(f'--window: must be > 0 s, got {window_s!r}')
    if namespace is not None and namespace and not namespace.startswith('/'):
        raise ValidationError(f'--namespace: must start with /, got {namespace!r}')
    timeout = default_command_timeout_s() if command_timeout_s is None else command_timeout_s
    rec = read_recording(bag, sources or topic_map(), namespace)
    measured = [k for k in ('odom', 'imu', 'wheel_encoders', 'steering_measured')
                if k in rec.series]
    if not measured:
        raise ValidationError(f'{bag}: no measurement to compare with (odom, imu, '
                              'wheel_encoders or steering_measured)')
    starts = [rec.series[k].t[0] for k in measured]
    ends = [rec.series[k].t[-1] for k in measured]
    t0 = max(min(starts), rec.series['torques'].t[0])
    t1 = max(ends)
    if t1 - t0 < 10 * OUTPUT_STEP_S:
        raise ValidationError(f'{bag}: {max(t1 - t0, 0.0):.3f} s of commands with measurements '
                              'is too short to validate')
    for note in rec.notes:
        log(f'validate: {note}')
    rp = replay(params, rec, t0, t1, window_s, timeout)
    if rp.rejected:
        log(f'validate: {rp.rejected} command(s) the simulator would refuse were skipped')
    doc = compare(rec, rp, window_s)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    (out / 'validation.json').write_text(json.dumps(doc, indent=2) + '\n')
    write_report(doc, rec, rp, out, str(bag))
    return doc


def write_report(doc: dict, rec: Recording, rp: Replay, out: Path, bag: str) -> None:
    """report.md: per signal an overlay of measurement and model, the worst windows shaded."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    worst = worst_windows(doc)
    t0 = float(rp.t[0])
    lines = [f'# Validation of the model against {bag}\n',
             f"{doc['duration_s']:.2f} s replayed from the measured initial state; the "
             f'{len(worst)} windows where the model departs most are shaded.\n',
             '| signal | source | unit | rms | max | fit % | lag s |',
             '|---|---|---|---|---|---|---|']
    for name, v in doc['signals'].items():
        fit = '-' if v['fit_percent'] is None else f"{v['fit_percent']:.1f}"
        lag = '-' if v['lag_s'] is None else f"{v['lag_s']:.3f}"
        lines.append(f"| {name} | {v['source']} | {v['unit']} | {v['rms']:.4g} | "
                     f"{v['max']:.4g} | {fit} | {lag} |")
    lines.append('')
    for name, (s, col) in _measured(rec).items():
        if name not in doc['signals']:
            continue
        model = _model_signal(name, rp)
        fig, ax = plt.subplots(figsize=(8, 2.6))
        inside = (s.t >= rp.t[0]) & (s.t <= rp.t[-1])
        y = s.y[inside, col]
        if name == 'yaw':
            y, model = np.unwrap(y), np.unwrap(model)
        ax.plot(s.t[inside] - t0, y, lw=1.0, label=f'measured ({s.source})')
        if name not in ('x', 'y', 'yaw'):
            ax.plot(rp.t - t0, model, '--', lw=1.0, label='model')
        else:
            edges = [w['t0'] for w in doc['windows']] + [doc['windows'][-1]['t1']]
            for a, b in zip(edges[:-1], edges[1:]):
                sel = (rp.t - t0 >= a) & (rp.t - t0 <= b)
                anchor = float(np.interp(a + t0, s.t[inside], y))
                seg = model[sel] - model[sel][0] + anchor
                ax.plot(rp.t[sel] - t0, seg, '--', color='C1', lw=1.0,
                        label='model (re-anchored)' if a == 0 else None)
        for i in worst:
            w = doc['windows'][i]
            ax.axvspan(w['t0'], w['t1'], color='red', alpha=0.08)
        ax.set_ylabel(f'{name} ({SIGNAL_UNITS[name]})')
        ax.set_xlabel('t (s)')
        ax.legend(fontsize=7, loc='best')
        fig.tight_layout()
        png = f"{name.replace('.', '_')}.png"
        fig.savefig(out / png, dpi=80)
        plt.close(fig)
        lines.append(f'![{name}: measured and model]({png})\n')
    (out / 'report.md').write_text('\n'.join(lines) + '\n')


def print_summary(doc: dict, stream=sys.stdout) -> None:
    """One line per signal: rms, fit, lag."""
    for name, v in doc['signals'].items():
        fit = '   -  ' if v['fit_percent'] is None else f"{v['fit_percent']:6.1f}"
        lag = '-' if v['lag_s'] is None else f"{v['lag_s']:+.3f} s"
        print(f"{name:14s} rms {v['rms']:10.4g} {v['unit']:6s} fit {fit} %  lag {lag}",
              file=stream)


__all__ = ['BagError', 'FIT_FLOOR', 'SIGNAL_UNITS', 'Source', 'ValidationError', 'compare',
           'load_topic_map', 'read_recording', 'replay', 'topic_map', 'validate']
