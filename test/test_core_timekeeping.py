"""Time keeping of the loop, in process (no ROS): pacing, lockstep, timeouts, resets, matching."""
from __future__ import annotations


from fourwd_sim.core.control.reference import ReferenceGenerator
from fourwd_sim.core.loop.control_loop import ControlScheduler
from fourwd_sim.core.loop.reference_loop import ReferenceRunner, Target
from fourwd_sim.core.loop.timekeeping import (arrival_time, LOCKSTEP, LockstepGate, PACED, Pacer,
                                              RateCap, Throttle)
from fourwd_sim.errors import InputError
from fourwd_sim.params.files import default_params
import numpy as np
import pytest

CAR = default_params()


# -- Pacer: modes, rate changes, stalls ------------------------------------------
def test_a_new_real_time_factor_applies_from_the_next_tick() -> None:
    p = Pacer(0.01, True, 1.0, wall=100.0)
    assert p.mode == PACED and p.timer_period_s() == pytest.approx(0.01)
    assert p.periods_due(0.0, 100.05) == 5
    p.set_real_time_factor(2.0, 0.05, wall=100.05)
    assert p.periods_due(0.05, 100.10) == 10                       # 0.1 s sim in 0.05 s
    assert p.timer_period_s() == pytest.approx(0.005)
    p.set_real_time_factor(0.0, 0.15, wall=100.10)
    assert p.mode == LOCKSTEP and p.periods_due(0.15, 200.0) == 0  # the gate steps it
    with pytest.raises(InputError, match='needs publish_clock'):
        Pacer(0.01, False, 2.0, wall=0.0)


def test_a_paced_stall_is_slowed_down_not_skipped() -> None:
    p = Pacer(0.01, True, 1.0, wall=0.0, max_burst=10)
    assert p.periods_due(0.0, 3.0) == 10                           # 3 s stall
    assert p.dropped_s == pytest.approx(2.9)
    assert p.periods_due(0.1, 3.0) == 0                            # re-anchored


# -- LockstepGate --------------------------------------------------------------------
def test_the_gate_waits_for_every_driven_car_and_ignores_undriven_ones() -> None:
    g = LockstepGate(2)
    assert not g.ready([0, 0], [0, 0])                             # nobody: time stands
    g.torques(0)
    assert not g.ready([1, 0], [1, 0])                             # steering publisher too
    g.steering(0)
    assert g.ready([1, 0], [1, 0])                                 # car 2 is not driven
    assert not g.ready([1, 1], [1, 0]) and g.waiting_for([1, 1], [1, 0]) == [1]
    g.torques(1)
    assert g.ready([1, 1], [1, 0])                                 # car 2 steers not
    g.stepped()
    assert not g.ready([1, 1], [1, 0]) and g.steps == 1


def test_the_gate_decides_without_counts_only_where_counts_cannot_change_it() -> None:
    rng = np.random.default_rng(5)
    for _ in range(2000):
        n = int(rng.integers(1, 4))
        g = LockstepGate(n)
        for k in range(n):
            if rng.random() < 0.6:
                g.torques(k)
            if rng.random() < 0.6:
                g.steering(k)
        quick = g.decided()
        if quick is None:
            continue
        # whatever the graph shows, as long as every car that sent torques has a publisher
        for _ in range(10):
            tq = [int(rng.integers(1 if g._torques[k] else 0, 3)) for k in range(n)]
            st = [int(rng.integers(0, 3)) for k in range(n)]
            assert g.ready(tq, st) == quick, (g._torques, g._steering, tq, st)
    g = LockstepGate(1)
    assert g.decided() is False
    g.steering(0)
    assert g.decided() is False                 # the controller's order: steering first
    g.torques(0)
    assert g.decided() is True
    g = LockstepGate(1)
    g.torques(0)
    assert g.decided() is None                  # does anything publish steering? ask


def test_rate_cap_lets_jittery_odometry_through_and_cuts_a_fast_stream() -> None:
    rng = np.random.default_rng(3)
    cap = RateCap(100.0)
    # stamps on a 10 ms grid with +-4 ms jitter (a timer's ticks, late or early)
    t = np.sort(np.arange(2000) * 0.01 + rng.uniform(-0.004, 0.004, 2000))
    passed = sum(cap.allow(float(x)) for x in t)
    assert passed == len(t)                                        # jitter never trips it
    late = np.arange(2000) * 0.01
    late[500::100] += 0.05                                         # ticks 50 ms late, now and then
    cap = RateCap(100.0)
    assert sum(cap.allow(float(x)) for x in np.sort(late)) == len(late)
    cap = RateCap(100.0)
    passed = sum(cap.allow(k * 0.002) for k in range(5000))        # 500 Hz stream for 10 s
    assert abs(passed - 1000) <= 12                                # 100 Hz (after the burst)


def test_throttle_is_per_topic_and_kind_and_bounded() -> None:
    th = Throttle(period_s=2.0, max_keys=8)
    reported = [th.take_suppressed('cmd/steering', 'beyond +-pi/#') for k in range(250)
                if th.should_log('cmd/steering', 'beyond +-pi/#', k * 0.02)]
    assert reported == [0, 99, 99]                                 # 5 s at 50 Hz: 3 lines
    assert th.take_suppressed('cmd/steering', 'beyond +-pi/#') == 49
    for k in range(1000):
        th.should_log(f'topic{k}', 'kind', 0.0)
    assert len(th) == 8


# -- ReferenceRunner: driver timeout, stamped demands, reset -----------------------------
def _runner(**kw) -> ReferenceRunner:
    return ReferenceRunner(ReferenceGenerator(CAR, 0.0), 0.01, **kw)


def test_a_dead_driver_brakes_the_reference_to_standstill_and_a_new_demand_resumes() -> None:
    r = _runner(timeout_s=0.5, decel_m_s2=2.0)
    r.advance(0.0)
    for k in range(100):                      # 2 m/s^2 for 1 s, then the driver dies
        r.demand(k * 0.01, steering=0.05, accel=2.0)
        r.advance((k + 1) * 0.01)
    assert r.gen.state[0] == pytest.approx(2.0, rel=1e-6)
    samples = [r.advance(1.0 + k * 0.01) for k in range(1, 400)]
    v = np.array([s.v_r for s in samples])
    t = np.array([s.t for s in samples])
    # the last demand holds for driver_timeout_s (0.99 + 0.5 s), then 2 m/s^2 down to 0
    assert v[t <= 1.5 + 1e-9][-1] == pytest.approx(3.0, abs=1e-9)
    braking = (t > 1.52) & (t < 2.9)
    np.testing.assert_allclose(np.diff(v[braking]) / 0.01, -2.0, rtol=1e-6)
    assert np.all(v[t >= 3.0 - 1e-9] < 1e-12) and np.all(v[t >= 3.01] == 0.0)
    assert r.steering == 0.05                                      # steering held
    r.demand(r.t, accel=1.0)                                       # a fresh demand
    assert r.advance(r.t + 0.1).v_r == pytest.approx(0.1)


def test_stamped_demands_wait_for_their_input_and_apply_from_their_stamp() -> None:
    r = _runner(wait_for_first_demand=True)
    assert r.advance(0.0, stamped_source=True) is None             # no driver yet
    r.demand_stamped(0.0, 0.0, 1.0)
    assert r.advance(0.0, stamped_source=True).v_r == 0.0
    assert r.advance(0.01, stamped_source=True).v_r == pytest.approx(0.01)
    assert r.advance(0.02, stamped_source=True) is None            # input for 0.01 missing
    r.demand_stamped(0.01, 0.0, 3.0)
    r.demand_stamped(0.01, 0.0, 9.0)                               # a repeat: ignored
    assert r.advance(0.02, stamped_source=True).v_r == pytest.approx(0.04)
    r.reset()
    s = r.advance(0.03, stamped_source=True)
    assert (s.t, s.v_r) == (0.03, 0.0)                             # restarts at the new stamp


def test_a_waiting_reference_starts_on_a_speed_demand_not_on_steering_alone() -> None:
    # a restarted reference_model whose driver/steering matched before driver/acceleration
    # started on steering alone and braked under the timeout: 1.26 m/s instead of 4 m/s
    r = _runner(wait_for_first_demand=True)
    r.demand(0.0, steering=0.05)
    assert not r.ready() and r.advance(0.0) is None
    r.demand(0.0, accel=1.0)
    assert r.advance(0.0).v_r == 0.0 and r.advance(0.5).v_r == pytest.approx(0.5)
    target = _runner(wait_for_first_demand=True)
    target.demand_target(0.0, Target(2.0))                         # cmd_vel: a speed
    assert target.ready()


def test_with_a_stamped_source_the_first_step_waits_for_its_first_input() -> None:
    r = _runner(wait_for_first_demand=True)
    r.demand(0.0, steering=0.0, accel=0.0)                          # the plain half came first
    assert r.ready() and not r.can_start(stamped_source=True)
    assert r.advance(1.0, stamped_source=True) is None
    r.demand_stamped(1.0, 0.0, 1.0)
    assert r.advance(1.0, stamped_source=True).v_r == 0.0
    assert r.advance(1.5, stamped_source=True).t == pytest.approx(1.01)   # 1.01's is not in
    for k in range(1, 51):
        r.demand_stamped(1.0 + k * 0.01, 0.0, 1.0)
    assert r.advance(1.5, stamped_source=True).v_r == pytest.approx(0.5)


def test_stamped_and_plain_sources_give_the_same_reference() -> None:
    rng = np.random.default_rng(7)
    demands = rng.uniform([-0.2, -3.0], [0.2, 3.0], (200, 2))
    a, b = _runner(), _runner()
    a.advance(0.0)
    b.advance(0.0)
    for k, (s, acc) in enumerate(demands):
        a.demand(k * 0.01, steering=s, accel=acc)
        b.demand_stamped(k * 0.01, s, acc)
        sa, sb = a.advance((k + 1) * 0.01), b.advance((k + 1) * 0.01, stamped_source=True)
        assert (sa.v_r, sa.beta_r, sa.r_r) == (sb.v_r, sb.beta_r, sb.r_r)


# -- ControlScheduler --------------------------------------------------------------------
REF = np.array([1.0, 0.0, 0.0])
OMEGA = np.full(4, 20.0)


def test_a_late_state_is_answered_with_the_reference_of_its_own_time() -> None:
    # the controller on sensors answers the IMU sample of t = 0.01 when it arrives, one
    # period late: the reference of 0.02 is in by then, the one of 0.01 is the answer
    s = ControlScheduler(True, 100.0, 0.3)
    for k, v in enumerate((1.0, 1.02, 1.05)):
        s.reference(k * 0.01, [v, 0.0, 0.0], now=0.0)
    s.wheels(0.01, OMEGA)
    (job,) = s.odometry(0.01, (1.0, 0.0, 0.0), now=0.0)
    np.testing.assert_array_equal(job.ref, [1.02, 0.0, 0.0])
    assert job.accel_ff == pytest.approx(2.0)              # (1.02 - 1.0) / 0.01, not 3.0
    wall = ControlScheduler(False, 100.0, 0.3)              # the wall clock: the newest
    for k, v in enumerate((1.0, 1.02, 1.05)):
        wall.reference(k * 0.01, [v, 0.0, 0.0], now=0.0)
    wall.wheels(0.01, OMEGA)
    (job,) = wall.odometry(0.01, (1.0, 0.0, 0.0), now=0.0)
    np.testing.assert_array_equal(job.ref, [1.05, 0.0, 0.0])


def test_on_sim_time_a_state_waits_for_its_reference_and_wheels_however_long() -> None:
    s = ControlScheduler(True, 100.0, 0.3)
    assert s.odometry(0.0, (0.0, 0.0, 0.0), now=0.0) == []         # no reference yet
    s.wheels(0.0, OMEGA)
    assert s.poll(now=100.0) == []                                 # wall time decides nothing
    s.reference(0.0, REF, now=100.0)
    (job,) = s.poll(now=100.0)
    assert job.track and job.t == 0.0
    assert s.odometry(0.0, (0.0, 0.0, 0.0), now=101.0) == []       # a re-announced state
    s.reference(0.01, [1.02, 0.0, 0.0], now=101.0)
    s.wheels(0.01, OMEGA)
    (job,) = s.odometry(0.01, (0.0, 0.0, 0.0), now=101.0)
    assert job.accel_ff == pytest.approx(2.0)                      # dv_r/dt of the reference
    assert job.dt == pytest.approx(0.01)


def test_on_sim_time_a_vanished_reference_model_gives_the_safe_command_after_the_timeout() -> None:
    s = ControlScheduler(True, 100.0, 0.05)
    s.reference(0.0, REF, 0.0)
    s.wheels(0.0, OMEGA)
    assert s.odometry(0.0, (1.0, 0.0, 0.0), 0.0)[0].track
    jobs = []
    for k in range(1, 11):
        s.wheels(k * 0.01, OMEGA)
        assert s.odometry(k * 0.01, (1.0, 0.0, 0.0), 0.0, reference_present=True) == []
        jobs += s.poll(1.0, reference_present=False)
    assert [j.track for j in jobs] == [True] * 5 + [False] * 5


def test_on_the_wall_clock_every_state_is_answered_at_once() -> None:
    s = ControlScheduler(False, 100.0, 0.3)
    rng = np.random.default_rng(11)
    t = 1.7e9 + np.sort(np.arange(500) * 0.01 + rng.uniform(-0.004, 0.004, 500))
    answered = 0
    for k, tk in enumerate(t):
        s.reference(float(tk), REF, now=float(tk))
        s.wheels(float(tk), OMEGA)
        answered += len(s.odometry(float(tk), (1.0, 0.0, 0.0), now=float(tk)))
    assert answered == len(t)
    # without a fresh reference: the safe command
    (job,) = s.odometry(float(t[-1]) + 1.0, (1.0, 0.0, 0.0), now=float(t[-1]) + 1.0)
    assert not job.track


def test_arrival_time_counts_a_queued_message_from_its_arrival() -> None:
    # received 0.8 s before its callback ran: it arrived 0.8 s ago on the steady clock
    assert arrival_time(100.0, 5000.0, 4999.2) == pytest.approx(99.2)
    # no reception stamp, or one after now (the system clock stepped back): now
    assert arrival_time(100.0, 5000.0, 0.0) == 100.0
    assert arrival_time(100.0, 5000.0, 5000.5) == 100.0


def test_wall_clock_controller_goes_safe_on_a_backlog_of_old_references() -> None:
    # the reference model died 0.5 s ago; its last references waited in this
    # process's queue and are handed over only now: timed by their arrival
    # they are stale (the safe command), timed by the callback they look fresh
    s = ControlScheduler(False, 100.0, reference_timeout_s=0.3)
    now, wall = 50.0, 1000.0
    for k in range(10):
        s.reference(0.01 * k, (2.0, 0.0, 0.0), arrival_time(now, wall, wall - 0.59 + 0.01 * k))
    s.wheels(1.0, [40.0] * 4)
    (job,) = s.odometry(1.0, (2.0, 0.0, 0.0), now)
    assert not job.track
    fresh = ControlScheduler(False, 100.0, reference_timeout_s=0.3)
    fresh.reference(0.0, (2.0, 0.0, 0.0), now)
    fresh.wheels(1.0, [40.0] * 4)
    assert fresh.odometry(1.0, (2.0, 0.0, 0.0), now)[0].track
