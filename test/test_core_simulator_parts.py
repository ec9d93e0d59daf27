"""The simulator node's ROS-free parts: its health report, reset sequence, clock check."""
from __future__ import annotations

from fourwd_sim.core.loop.health import ERROR, HealthMonitor, OK, WARN
from fourwd_sim.core.loop.resets import PendingReset, PendingResets
from fourwd_sim.core.loop.timekeeping import clock_conflict, UNKNOWN_NODE_NAME
import pytest


class Call:

    def __init__(self, done: bool = False) -> None:
        self.finished = done

    def done(self) -> bool:
        return self.finished


def test_health_levels_follow_the_worst_condition_and_log_each_failure_once() -> None:
    h = HealthMonitor(now_s=0.0)
    ok = h.report(2.0, 1.0, 1000, 0, [], 'dry_asphalt', 0, {'received[cmd/steering]': 3})
    assert (ok.level, ok.message, ok.log_error) == (OK, 'ok', None)
    assert ok.values['real_time_factor_achieved'] == '0.500'
    assert ok.values['received[cmd/steering]'] == '3'
    assert list(ok.values)[:6] == ['sim_time_s', 'steps', 'real_time_factor_achieved',
                                   'newton_failures', 'rejected_total', 'surface']
    warn = h.report(3.0, 2.0, 2000, 0, ['car1'], 'dry_asphalt', 0, {})
    assert warn.level == WARN and 'car1' in warn.message
    err = h.report(4.0, 3.0, 3000, 2, ['car1'], 'dry_asphalt', 0, {})
    assert err.level == ERROR and err.log_error.startswith('2 integrator steps')
    again = h.report(5.0, 4.0, 4000, 2, [], 'dry_asphalt', 0, {})
    assert again.level == ERROR and again.log_error is None       # logged once
    more = h.report(6.0, 5.0, 5000, 3, [], 'dry_asphalt', 0, {})
    assert more.log_error.startswith('1 integrator steps') and '(total 3)' in more.log_error
    h.forget_failures()
    assert h.report(7.0, 6.0, 6000, 3, [], 'dry_asphalt', 0, {}).log_error is not None


def test_a_reset_waits_for_every_loop_call_or_the_timeout() -> None:
    resets = PendingResets(timeout_s=2.0)
    assert not resets and resets.take_due(0.0) == {}
    a, b = Call(), Call()
    resets.add(0, PendingReset([a, b], 10.0, None, None))
    resets.add(1, PendingReset([], 10.0, (1.0, 2.0, 0.5), 0.0))
    a.finished = True
    assert resets.take_due(10.5) == {} and resets      # b has not answered
    b.finished = True
    due = resets.take_due(10.6)
    assert sorted(due) == [0, 1] and due[1].pose == (1.0, 2.0, 0.5) and not resets
    resets.add(0, PendingReset([Call()], 20.0, None, None))
    assert resets.take_due(21.9) == {}
    assert list(resets.take_due(22.0)) == [0]           # nobody answered: on without it


@pytest.mark.parametrize('others, names_due, expected', [
    ([], True, None),
    ([('sim2', '/')], False, 'another node publishes /clock (/sim2)'),
    ([(UNKNOWN_NODE_NAME, '/')], False, None),
    ([(UNKNOWN_NODE_NAME, '/')], True, 'another node publishes /clock (an unnamed node)'),
    ([('gz', '/world/')], False, 'another node publishes /clock (/world/gz)'),
])
def test_a_second_clock_is_named(others, names_due, expected) -> None:
    msg = clock_conflict(others, '/clock', names_due)
    if expected is None:
        assert msg is None
    else:
        assert msg.startswith(expected) and 'cars parameter' in msg
