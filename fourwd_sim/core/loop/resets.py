"""
Car resets in sim time, without ROS: the loop is reset first, then the car.

In sim time a reset waits until every loop-reset call (reference model, controller)
answered, or ``timeout_s`` of wall time passed; then one period on, the car is put at its
initial state (or a pose at rest) and published at the new stamp. Nothing steps in
lockstep meanwhile.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, Sequence


class Done(Protocol):
    """Anything with ``done()``: an rclpy future of a service call."""

    def done(self) -> bool:  # noqa: D102
        ...


@dataclass(frozen=True)
class PendingReset:
    """One car's reset: the calls it waits on and the state it ends in."""

    calls: Sequence[Done]
    started_s: float                                    #: monotonic wall time
    pose: tuple[float, float, float] | None             #: x, y (m), yaw (rad); None: initial
    speed_m_s: float | None                             #: None: the initial speed


class PendingResets:
    """The cars waiting for their loop to reset."""

    def __init__(self, timeout_s: float) -> None:
        self.timeout_s = timeout_s
        self._pending: dict[int, PendingReset] = {}

    def __bool__(self) -> bool:
        return bool(self._pending)

    def add(self, car: int, reset: PendingReset) -> None:
        """Wait for this car's loop (a later reset of the same car replaces it)."""
        self._pending[car] = reset

    def take_due(self, now_s: float) -> dict[int, PendingReset]:
        """Return and forget every pending reset once all answered or timed out, else {}."""
        for r in self._pending.values():
            if not all(c.done() for c in r.calls) and now_s - r.started_s < self.timeout_s:
                return {}
        due, self._pending = self._pending, {}
        return due
