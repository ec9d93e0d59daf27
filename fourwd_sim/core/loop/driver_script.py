"""
A driver's scripted inputs, played by the ``driver`` executable (no ROS here).

File format (YAML with rcl's number rules, or JSON by extension)::

    inputs:
      - {t: 0.0, steering: 0.0, acceleration: 1.5}   # s, rad, m/s^2
      - {t: 2.0, acceleration: 0.0}                   # steering holds 0.0
      - {t: 4.0, steering: 0.1}

Each input holds from its ``t`` until the next one (zero-order hold); a
missing field holds its previous value (0 before the first).
"""
from __future__ import annotations

import bisect
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .scenario import finite_number
from ..model.commands import ABSURD_STEERING_RAD
from ...errors import InputError
from ...params.rcl_yaml import load_document

#: Largest driver script read, bytes.
MAX_DRIVER_SCRIPT_BYTES = 16 * 1024 ** 2
#: A demand beyond this is not an acceleration (the reference clamps to max_acceleration).
ABSURD_ACCELERATION_M_S2 = 1.0e3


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


def parse_driver_script(doc: Any, where: str = 'driver script') -> DriverScript:
    """Validate a driver script mapping (see the module docstring)."""
    if not isinstance(doc, dict) or set(doc) != {'inputs'}:
        keys = sorted(doc) if isinstance(doc, dict) else type(doc).__name__
        raise InputError(f'{where}: expected a mapping with the one key inputs, got {keys}')
    raw = doc['inputs']
    if not isinstance(raw, list) or not raw:
        raise InputError(f'{where}.inputs: expected a non-empty list of '
                         '{t, steering, acceleration}')
    times: list[float] = []
    steering: list[float] = []
    accel: list[float] = []
    s_held = a_held = 0.0
    for i, item in enumerate(raw):
        w = f'{where}.inputs[{i}]'
        if not isinstance(item, dict):
            raise InputError(f'{w}: expected a mapping {{t, steering, acceleration}}')
        extra = set(item) - {'t', 'steering', 'acceleration'}
        if extra:
            raise InputError(f'{w}: unknown key {sorted(extra)[0]!r} '
                             '(known: t, steering, acceleration)')
        if 't' not in item:
            raise InputError(f'{w}.t: missing')
        t = finite_number(f'{w}.t', item['t'])
        if t < 0.0 or (times and t <= times[-1]) or t > 1e6:
            raise InputError(f'{w}.t: times must be in [0, 1e6] s and strictly increasing, '
                             f'got {t!r}')
        if 'steering' in item:
            s_held = finite_number(f'{w}.steering', item['steering'])
            if abs(s_held) > ABSURD_STEERING_RAD:
                raise InputError(f'{w}.steering: {s_held!r} rad is beyond +-pi/2')
        if 'acceleration' in item:
            a_held = finite_number(f'{w}.acceleration', item['acceleration'])
            if abs(a_held) > ABSURD_ACCELERATION_M_S2:
                raise InputError(f'{w}.acceleration: {a_held!r} m/s^2 is beyond '
                                 f'+-{ABSURD_ACCELERATION_M_S2:g}')
        times.append(t)
        steering.append(s_held)
        accel.append(a_held)
    return DriverScript(tuple(times), tuple(steering), tuple(accel))


def load_driver_script(path: str | Path) -> DriverScript:
    """Read a driver script (YAML, or JSON by extension)."""
    doc = load_document(path, 'driver script', MAX_DRIVER_SCRIPT_BYTES, InputError)
    return parse_driver_script(doc, str(path))
