"""
A driver's scripted inputs, played by the ``driver`` executable (no ROS here).

File format (YAML with rcl's number rules, or JSON by extension)::

    inputs:
      - {t: 0.0, steering: 0.0, acceleration: 1.5}   # s, rad, m/s^2
      - {t: 2.0, acceleration: 0.0}                   # steering holds 0.0
      - {t: 4.0, steering: 0.1}

Each input holds from its ``t`` until the next one (zero-order hold); a
missing field holds its previous value (0 before the first): the rule of every
``inputs`` table (:mod:`.held_inputs`), scenarios too.
"""
from __future__ import annotations

import bisect
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .driver_inputs import refuse_absurd_acceleration
from .held_inputs import HeldField, parse_held_inputs
from ..model.commands import refuse_absurd_steering
from ...errors import InputError
from ...params.rcl_yaml import load_document

#: Largest driver script read, bytes.
MAX_DRIVER_SCRIPT_BYTES = 16 * 1024 ** 2


@dataclass(frozen=True)
class DriverScript:
    """Held (steering rad, acceleration m/s^2) from each time (s) on."""

    times: tuple[float, ...]
    steering: tuple[float, ...]
    acceleration: tuple[float, ...]

    @property
    def end_s(self) -> float:
        """Return the time of the last input, s."""
        return self.times[-1]

    def at(self, t: float) -> tuple[float, float]:
        """(steering, acceleration) held at script time t (before the first: 0, 0)."""
        i = bisect.bisect_right(self.times, t + 1e-9) - 1
        if i < 0:
            return 0.0, 0.0
        return self.steering[i], self.acceleration[i]


#: A driver script's held fields: steering (rad) and acceleration (m/s^2).
DRIVER_FIELDS = (HeldField('steering', check=refuse_absurd_steering),
                 HeldField('acceleration', check=refuse_absurd_acceleration))


def parse_driver_script(doc: Any, where: str = 'driver script') -> DriverScript:
    """Validate a driver script mapping (see the module docstring)."""
    if not isinstance(doc, dict) or set(doc) != {'inputs'}:
        keys = sorted(doc) if isinstance(doc, dict) else type(doc).__name__
        raise InputError(f'{where}: expected a mapping with the one key inputs, got {keys}')
    raw = doc['inputs']
    if not isinstance(raw, list) or not raw:
        raise InputError(f'{where}.inputs: expected a non-empty list of '
                         '{t, steering, acceleration}')
    times, rows = parse_held_inputs(raw, f'{where}.inputs', DRIVER_FIELDS)
    return DriverScript(tuple(float(t) for t in times), tuple(float(x) for x in rows[:, 0]),
                        tuple(float(x) for x in rows[:, 1]))


def load_driver_script(path: str | Path) -> DriverScript:
    """Read a driver script (YAML, or JSON by extension)."""
    doc = load_document(path, 'driver script', MAX_DRIVER_SCRIPT_BYTES, InputError)
    return parse_driver_script(doc, str(path))
