"""
A procedure's values from the bag of its run through the nodes (``fourwd-sim analyze``).

The bag of ``fourwd-sim maneuver NAME --loop closed --ros`` holds the latched
``maneuver`` topic (the options and the plan ``path_driver`` drove), the car
(``model_parameters``) and, at every period of the lockstep loop, the state (``odom``),
the reference (``reference``), the driver's demand (``driver/input``) and the
controller's answer (``cmd/steering``, ``cmd/wheel_torques`` and ``tracking_error``,
published together, the error stamped with the state it answers).

The procedures' values need the car at every 1 ms physics step, and the bag has it every
period: each period's command is integrated again from the state it answers, as the
lockstep simulator applied it, and every recorded state must come out of that replay
bit for bit (a recorder that lost a message, a bag not run in lockstep or another car:
one line naming the first state that differs). The values then are those of the
recorded run, and equal the offline ``--loop closed`` ones bit for bit.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

from .maneuver import (Answer, ClosedPlan, LOOP_PERIOD_S, ManeuverError, replay_closed, Run,
                       run_closed, write_run)
from .. import topics
from ..bag.reader import BagError, read_bag
from ..core.loop.procedure_driver import odom_view, OdomView, quaternion_yaw
from ..core.model.vehicle import speed_and_side_slip
from ..params.flat_keys import params_from_yaml

#: What a maneuver bag must hold (relative names; the namespace is found).
NEEDED = (topics.MANEUVER, topics.MODEL_PARAMETERS, topics.ODOM, topics.REFERENCE,
          topics.DRIVER_INPUT, topics.CMD_STEERING, topics.CMD_TORQUES, topics.TRACKING_ERROR)


def _stamp_ns(m) -> int:
    return int(m.header.stamp.sec) * 1_000_000_000 + int(m.header.stamp.nanosec)


def _first_per_stamp(msgs: list) -> dict[int, object]:
    """Stamp (ns) -> the first message with it (lockstep re-announces a waiting state)."""
    out: dict[int, object] = {}
    for _, m in msgs:
        out.setdefault(_stamp_ns(m), m)
    return out


def holds_maneuver(bag: str | Path) -> bool:
    """Tell whether a bag holds a ``maneuver`` message (False for what is no bag at all)."""
    try:
        data = read_bag(bag)
    except BagError:
        return False
    return any(t.rsplit('/', 1)[-1] == topics.MANEUVER and msgs for t, msgs in data.items())


def _topic(data: dict[str, list], name: str, namespace: str) -> list:
    full = f"{namespace.rstrip('/')}/{name}" if namespace.strip('/') else f'/{name}'
    return data.get(full, [])


def read_maneuver(data: dict[str, list]) -> tuple[dict, str]:
    """Return the ``maneuver`` document of a bag's topics and the namespace it was in."""
    found = [(t, msgs) for t, msgs in data.items()
             if t.rsplit('/', 1)[-1] == topics.MANEUVER and msgs]
    if not found:
        raise ManeuverError('no maneuver topic in the bag (record a fourwd-sim maneuver '
                            '--ros run)')
    if len(found) > 1:
        raise ManeuverError(f'the bag holds {len(found)} maneuver topics '
                            f"({', '.join(t for t, _ in found)}): one car per bag")
    topic, msgs = found[0]
    try:
        doc = json.loads(msgs[-1][1].data)
    except ValueError as exc:
        raise ManeuverError(f'{topic}: not JSON ({exc})') from None
    if not isinstance(doc, dict):
        raise ManeuverError(f'{topic}: expected a JSON object')
    return doc, topic[:-len(topics.MANEUVER)].rstrip('/') or '/'


def _answers(data: dict[str, list], ns: str) -> list[Answer]:
    """Each period's command, the reference and the demand the loop read, in time order."""
    errors = [m for _, m in _topic(data, topics.TRACKING_ERROR, ns)]
    steer = [m for _, m in _topic(data, topics.CMD_STEERING, ns)]
    torques = [m for _, m in _topic(data, topics.CMD_TORQUES, ns)]
    if not (len(errors) == len(steer) == len(torques)) or not errors:
        raise ManeuverError(f'the bag holds {len(errors)} tracking errors, {len(steer)} '
                            f'steering and {len(torques)} torque commands: the controller '
                            'publishes the three together, so the recorder lost some')
    refs = _first_per_stamp(_topic(data, topics.REFERENCE, ns))
    demands = _first_per_stamp(_topic(data, topics.DRIVER_INPUT, ns))
    if not demands:
        raise ManeuverError(f'the bag has no {topics.DRIVER_INPUT}: path_driver was not '
                            'recorded')
    driven_until = max(demands)
    out: list[Answer] = []
    seen: set[int] = set()
    for e, s, q in zip(errors, steer, torques):
        ns_ = _stamp_ns(e)
        if ns_ in seen or ns_ > driven_until:
            continue                    # a re-announced state, or after the procedure
        ref, demand = refs.get(ns_), demands.get(ns_)
        t = ns_ * 1e-9
        if ref is None or demand is None:
            missing = topics.REFERENCE if ref is None else topics.DRIVER_INPUT
            raise ManeuverError(f'the bag has no {missing} stamped t = {t:.3f} s, which the '
                                'controller answered')
        tw = ref.twist
        v_r, beta_r = speed_and_side_slip(tw.linear.x, tw.linear.y)
        out.append(Answer(t, float(s.data), tuple(float(x) for x in q.data),
                          (float(v_r), float(beta_r), float(tw.angular.z)),
                          float(demand.vector.x)))
    out.sort(key=lambda a: a.t_s)
    for k, a in enumerate(out):
        expected = round(k * LOOP_PERIOD_S, 9)
        if abs(a.t_s - expected) > 1e-9:
            raise ManeuverError(f'the bag has no answer to the state at t = {expected:.3f} s '
                                f'(next: {a.t_s:.3f} s): not a lockstep run from t = 0, or '
                                'the recorder lost it')
    return out


def _check_replay(states, answers: list[Answer], odom: dict[int, object]) -> None:
    """Every recorded state must be the replay's at its time, bit for bit."""
    for x, a in zip(states, answers):
        m = odom.get(int(round(a.t_s * 1e9)))
        if m is None:
            raise ManeuverError(f'the bag has no odom at t = {a.t_s:.3f} s')
        p, tw = m.pose.pose, m.twist.twist
        o = p.orientation
        got = OdomView(a.t_s, p.position.x, p.position.y, quaternion_yaw(o.x, o.y, o.z, o.w),
                       tw.linear.x, tw.linear.y, tw.angular.z)
        want = odom_view(a.t_s, x)
        if got != want:
            field = next(f for f in ('x_m', 'y_m', 'yaw_rad', 'vx_m_s', 'vy_m_s',
                                     'yaw_rate_rad_s') if getattr(got, f) != getattr(want, f))
            diff = getattr(got, field) - getattr(want, field)
            raise ManeuverError(f'odom at t = {a.t_s:.3f} s is not the replay of the recorded '
                                f'commands ({field} differs by {diff:.3g}): another car or '
                                'controller, or a bag not recorded in lockstep')


def analyze_maneuver_bag(bag: str | Path, out: Path) -> Run:
    """Write trajectory.csv, metrics.json and report.md of a maneuver bag into ``out``."""
    try:
        data = read_bag(bag)
    except BagError as exc:
        raise ManeuverError(str(exc)) from None
    doc, ns = read_maneuver(data)
    if doc.get('loop') != 'closed':
        raise ManeuverError(f"maneuver: loop {doc.get('loop')!r}: a bag holds closed-loop "
                            'runs only')
    plan = ClosedPlan.from_dict(doc.get('plan'))
    params_msgs = _topic(data, topics.MODEL_PARAMETERS, ns)
    if not params_msgs:
        raise ManeuverError('the bag has no model_parameters: the car it ran is unknown')
    params = params_from_yaml(params_msgs[-1][1].data, f'{bag}: model_parameters')
    answers = _answers(data, ns)
    needed = math.ceil(plan.duration_s / LOOP_PERIOD_S - 1e-9)
    rows, states, stopped = replay_closed(params, plan, answers)
    if len(states) < needed and not stopped:
        raise ManeuverError(f'the bag ends at t = {answers[-1].t_s:.3f} s, before the '
                            f"procedure's {plan.duration_s:.3f} s")
    _check_replay(states, answers, _first_per_stamp(_topic(data, topics.ODOM, ns)))
    return write_run(out, run_closed(params, plan, rows), params, plan, 'closed')
