"""
Time keeping of the nodes, free of ROS so that it is unit tested in milliseconds.

* :class:`Pacer`: how far the simulator advances at a tick of the steady clock
  (wall-clock mode, sim time at a real-time factor, lockstep);
* :class:`LockstepGate`: when a lockstep simulator may take its next step;
* :class:`RateCap`: the controller's rate cap, which clock jitter cannot trip;
* :class:`Throttle`: one warning per topic and kind of problem per period,
  in bounded memory;
* :func:`arrival_time`: when a message arrived, not when its callback ran.

All times are seconds; ``wall`` arguments are readings of a steady clock.
"""
from __future__ import annotations

from collections import OrderedDict
import math
from typing import Sequence

from ...errors import InputError

WALL, PACED, LOCKSTEP = 'wall', 'paced', 'lockstep'


class Pacer:
    """
    Targets of the simulated time for the simulator's timer.

    * ``WALL``: simulated time follows the steady clock one to one; a tick
      advances to "now" (a late tick catches up, so simulated time never
      drifts from the wall clock).
    * ``PACED`` (sim time, ``real_time_factor`` > 0): whole publish periods at
      ``real_time_factor`` times the steady clock; at most ``max_burst``
      periods per tick, beyond that the lag is dropped (the run goes slower
      than asked, it never skips simulated time).
    * ``LOCKSTEP`` (``real_time_factor`` 0): the timer never advances time;
      the :class:`LockstepGate` does, one period per answered step.

    A change of the factor re-anchors at the current time: it takes effect
    from the next tick, without a jump.
    """

    def __init__(self, period_s: float, sim_mode: bool, real_time_factor: float, wall: float,
                 max_burst: int = 10) -> None:
        if not (math.isfinite(period_s) and period_s > 0.0):
            raise InputError(f'period_s: must be > 0, got {period_s!r}')
        self.period_s = period_s
        self.sim_mode = sim_mode
        self.max_burst = max_burst
        self.dropped_s = 0.0            # simulated time not kept up with (PACED)
        self._rtf = 1.0
        self.set_real_time_factor(real_time_factor, 0.0, wall)

    @property
    def mode(self) -> str:
        """Return WALL, PACED or LOCKSTEP."""
        if not self.sim_mode:
            return WALL
        return LOCKSTEP if self._rtf == 0.0 else PACED

    @property
    def real_time_factor(self) -> float:
        """Return the factor in use (1 in wall-clock mode)."""
        return self._rtf

    def set_real_time_factor(self, rtf: float, sim_time_s: float, wall: float) -> None:
        """Use a new factor from now on (sim mode only; wall-clock mode runs at 1)."""
        if not (math.isfinite(rtf) and rtf >= 0.0):
            raise InputError(f'real_time_factor: must be >= 0, got {rtf!r}')
        if not self.sim_mode and rtf != 1.0:
            raise InputError(f'real_time_factor: {rtf:g} needs publish_clock (sim time); '
                             'wall-clock mode runs at 1')
        self._rtf = float(rtf)
        self.rebase(sim_time_s, wall)

    def rebase(self, sim_time_s: float, wall: float) -> None:
        """Anchor simulated time sim_time_s at the steady-clock reading wall."""
        self._sim0 = sim_time_s
        self._wall0 = wall

    def timer_period_s(self) -> float:
        """Steady-clock period of the simulator's timer in this mode."""
        if self.mode == WALL:
            return self.period_s
        if self.mode == PACED:
            return max(self.period_s / self._rtf, 1e-3)
        return 0.1   # lockstep: only re-announces the state while waiting

    def target(self, wall: float) -> float:
        """Return the simulated time to advance to at this tick (WALL: the steady clock's)."""
        return self._sim0 + (wall - self._wall0) * self._rtf

    def periods_due(self, sim_time_s: float, wall: float) -> int:
        """PACED: whole publish periods to take at this tick (at most ``max_burst``)."""
        if self.mode != PACED:
            return 0
        due = int(math.floor((self.target(wall) - sim_time_s) / self.period_s
                             + 1e-9))
        if due > self.max_burst:
            # too far behind (stall, overload): keep max_burst, re-anchor the rest
            self.dropped_s += (due - self.max_burst) * self.period_s
            self.rebase(sim_time_s + self.max_burst * self.period_s, wall)
            return self.max_burst
        return max(due, 0)


class LockstepGate:
    """
    When a lockstep simulator takes its next step: every car's command source answered.

    A car's source answered when a torque command, and a steering command if
    anything publishes steering for that car, arrived since the state was
    published. Cars nobody commands do not hold the others back (they get zero
    torque); with no command publisher at all, time stands still.
    """

    def __init__(self, n_cars: int) -> None:
        self.n_cars = n_cars
        self._torques = [False] * n_cars
        self._steering = [False] * n_cars
        self.steps = 0

    def torques(self, car: int) -> None:
        """Record a valid torque command for a car."""
        self._torques[car] = True

    def steering(self, car: int) -> None:
        """Record a valid steering command for a car."""
        self._steering[car] = True

    def answered(self, car: int, steering_publishers: int) -> bool:
        """Tell whether this car's source answered the current state."""
        return self._torques[car] and (self._steering[car] or steering_publishers == 0)

    def ready(self, torque_publishers: Sequence[int], steering_publishers: Sequence[int]) -> bool:
        """Tell whether to step, given each car's publisher counts (from the ROS graph)."""
        driven = [k for k in range(self.n_cars) if torque_publishers[k] > 0]
        return bool(driven) and all(self.answered(k, steering_publishers[k]) for k in driven)

    def decided(self) -> bool | None:
        """
        Tell ``ready`` without the publisher counts where the answers alone decide it.

        False while no car has its torques (no driven car can have answered); True once
        every car has both commands (whoever publishes, all answered); else None: the
        counts decide (:meth:`ready`). The simulator asks this first: in the usual order
        (steering, then torques) no step needs a graph query.
        """
        if not any(self._torques):
            return False
        if all(self._torques) and all(self._steering):
            return True
        return None

    def waiting_for(self, torque_publishers: Sequence[int],
                    steering_publishers: Sequence[int]) -> list[int]:
        """Return the cars whose answer is missing."""
        return [k for k in range(self.n_cars)
                if torque_publishers[k] > 0 and not self.answered(k, steering_publishers[k])]

    def stepped(self) -> None:
        """Record a step taken and its state published: every car owes a new answer."""
        self._torques = [False] * self.n_cars
        self._steering = [False] * self.n_cars
        self.steps += 1

    def forgive(self, car: int) -> None:
        """Count a car as answered (after its loop was reset, its answer is void)."""
        self._torques[car] = self._steering[car] = True


def arrival_time(now_s: float, now_wall_s: float, received_wall_s: float) -> float:
    """
    Return the steady-clock time (s) at which a message arrived.

    ``received_wall_s`` is the middleware's reception stamp on the system clock
    (``now_wall_s`` the same clock read now, ``now_s`` the steady clock). A
    message that waited in the queue while the process was busy or stalled is
    as old as it is, not as old as its callback; a missing stamp (0) or one
    after now counts as now.
    """
    waited = now_wall_s - received_wall_s
    if received_wall_s <= 0.0 or not waited > 0.0:
        return now_s
    return now_s - waited


class RateCap:
    """
    At most ``rate_hz`` events per second on average, whatever the jitter.

    A token bucket on the events' own stamps: each event earns
    ``rate_hz * dt`` tokens and one token lets it through. The bucket holds
    ``burst_s`` worth of tokens (at least 2), so a stream at the cap rate
    whose ticks come late or early by up to ``burst_s`` all passes; a faster
    stream is cut to the cap on average.
    """

    def __init__(self, rate_hz: float, burst_s: float = 0.1) -> None:
        if not (math.isfinite(rate_hz) and rate_hz > 0.0):
            raise InputError(f'rate_hz: must be > 0, got {rate_hz!r}')
        self.rate_hz = rate_hz
        self.burst = max(2.0, burst_s * rate_hz)
        self.reset()

    def reset(self) -> None:
        """Forget the history: the next event passes."""
        self._tokens = self.burst
        self._last = -math.inf

    def allow(self, t: float) -> bool:
        """Tell whether the event stamped t (s) passes."""
        if math.isfinite(self._last):
            self._tokens = min(self._tokens + (t - self._last) * self.rate_hz, self.burst)
        self._last = t
        if self._tokens >= 1.0 - 1e-9:
            self._tokens -= 1.0
            return True
        return False


class Throttle:
    """
    Whether to log a problem now: once per ``period_s`` per (topic, kind).

    ``kind`` names the sort of problem ("not finite", "out of range"), not the
    offending value, so a stream of changing bad values is one warning per
    period. At most ``max_keys`` keys are remembered (least recently used go).
    """

    def __init__(self, period_s: float = 2.0, max_keys: int = 256) -> None:
        self.period_s = period_s
        self.max_keys = max_keys
        self._last: OrderedDict[tuple[str, str], float] = OrderedDict()
        self.suppressed: dict[tuple[str, str], int] = {}

    def __len__(self) -> int:
        return len(self._last)

    def should_log(self, topic: str, kind: str, now: float) -> bool:
        """Tell whether to log now; counts what it suppresses."""
        key = (topic, kind)
        last = self._last.get(key)
        if last is not None and now - last < self.period_s:
            self.suppressed[key] = self.suppressed.get(key, 0) + 1
            return False
        self._last[key] = now
        self._last.move_to_end(key)
        while len(self._last) > self.max_keys:
            old, _ = self._last.popitem(last=False)
            self.suppressed.pop(old, None)
        return True

    def take_suppressed(self, topic: str, kind: str) -> int:
        """Return and clear how many were suppressed since the last log of this key."""
        return self.suppressed.pop((topic, kind), 0)


#: The node name the ROS graph reports for an endpoint before it knows the node.
UNKNOWN_NODE_NAME = '_NODE_NAME_UNKNOWN_'


def clock_conflict(others: list[tuple[str, str]], clock_topic: str,
                   names_due: bool) -> str | None:
    """
    Return why this simulator must not be a clock, or None.

    ``others`` are (node name, namespace) of the other publishers of ``clock_topic``; an
    endpoint may be known before its node's name, so while a name is unknown the answer
    waits for ``names_due`` (the caller's grace period is over).
    """
    if not others:
        return None
    if any(n == UNKNOWN_NODE_NAME for n, _ in others) and not names_due:
        return None
    who = ', '.join('an unnamed node' if n == UNKNOWN_NODE_NAME else f"{ns.rstrip('/')}/{n}"
                    for n, ns in others)
    return (f'another node publishes {clock_topic} ({who}): one simulator steps every car '
            'on one clock (use its cars parameter)')
