"""
Number checks at the package's entry points: one message per bad number, naming its field.

Each check returns the value as the type it promises or raises :class:`~.errors.InputError`
(a ``ValueError``) whose message starts with ``where``, the field's name as the user wrote
it (``scenario.inputs[3].torques[1]``, ``cmd/steering``).
"""
from __future__ import annotations

import math
from typing import Any, Sequence

from .errors import InputError


def finite(where: str, value: Any) -> float:
    """Return ``value`` as a finite float (bools and strings are not numbers)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise InputError(f'{where}: must be a finite number, got {value!r:.40}')
    try:
        x = float(value)
    except OverflowError:   # an integer beyond float range
        raise InputError(f'{where}: must be a finite number, got an integer of '
                         f'{len(str(abs(value)))} digits') from None
    if not math.isfinite(x):
        raise InputError(f'{where}: must be a finite number, got {value!r}')
    return x


def positive(where: str, value: Any) -> float:
    """Return ``value`` as a finite float > 0."""
    x = finite(where, value)
    if not x > 0.0:
        raise InputError(f'{where}: must be > 0, got {x!r}')
    return x


def within(where: str, value: Any, limit: float, unit: str) -> float:
    """Return ``value`` as a finite float with ``|value| <= limit``."""
    x = finite(where, value)
    if abs(x) > limit:
        raise InputError(f'{where}: {x!r} {unit} is beyond +-{limit:g} {unit}')
    return x


def vector(where: str, value: Any, n: int, names: str = '') -> list[float]:
    """Return ``value`` as a list of ``n`` finite floats (``names`` says which, for errors)."""
    if isinstance(value, (str, bytes)) or not isinstance(value, Sequence) or len(value) != n:
        got = f'{len(value)} values' if isinstance(value, Sequence) and \
            not isinstance(value, (str, bytes)) else repr(value)[:40]
        raise InputError(f'{where}: expected {n} values{f" [{names}]" if names else ""}, '
                         f'got {got}')
    return [finite(f'{where}[{j}]', v) for j, v in enumerate(value)]
