"""
Zero-order-held input tables, ``inputs: [{t, ...}]``: one parser for scenarios and scripts.

A scenario (``fourwd-sim simulate``) holds ``steering`` and ``torques``; a driver script
(the ``driver`` executable, the one-process loop) holds ``steering`` and
``acceleration``. One rule for both: each row holds from its ``t`` until the next one,
and a field a row leaves out holds its last value, 0 before the first. Times are in
[0, 1e6] s and strictly increasing.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from ...checks import finite, vector
from ...errors import InputError

#: Largest input time, s (a scenario's duration has its own, smaller bound).
MAX_INPUT_TIME_S = 1.0e6


@dataclass(frozen=True)
class HeldField:
    """One held field of a row: a number (size 1) or a list of ``size`` numbers."""

    name: str
    size: int = 1
    names: str = ''                                       #: the list's items, for errors
    check: Callable[[str, float], None] | None = None     #: bound of each value


def parse_held_inputs(raw: Any, where: str, fields: tuple[HeldField, ...]
                      ) -> tuple[np.ndarray, np.ndarray]:
    """
    Return the times (n,) s and the held rows (n, total size) of an ``inputs`` list.

    ``where`` names the list (``scenario.inputs``); every error names the row and field.
    """
    keys = ('t',) + tuple(f.name for f in fields)
    shape = '{' + ', '.join(keys) + '}'
    if not isinstance(raw, list):
        raise InputError(f'{where}: expected a list of {shape}')
    width = sum(f.size for f in fields)
    held = np.zeros(width)
    times = np.empty(len(raw))
    rows = np.empty((len(raw), width))
    for i, item in enumerate(raw):
        w = f'{where}[{i}]'
        if not isinstance(item, dict):
            raise InputError(f'{w}: expected a mapping {shape}')
        for k in item:
            if k not in keys:
                raise InputError(f"{w}: unknown key {k!r} (known: {', '.join(keys)})")
        if 't' not in item:
            raise InputError(f'{w}.t: missing')
        t = finite(f'{w}.t', item['t'])
        if not 0.0 <= t <= MAX_INPUT_TIME_S or (i and t <= times[i - 1]):
            raise InputError(f'{w}.t: times must be in [0, {MAX_INPUT_TIME_S:g}] s and '
                             f'strictly increasing, got {t!r}')
        col = 0
        for f in fields:
            if f.name in item:
                fw = f'{w}.{f.name}'
                values = ([finite(fw, item[f.name])] if f.size == 1
                          else vector(fw, item[f.name], f.size, f.names))
                if f.check is not None:
                    for j, v in enumerate(values):
                        f.check(fw if f.size == 1 else f'{fw}[{j}]', v)
                held[col:col + f.size] = values
            col += f.size
        times[i] = t
        rows[i] = held
    return times, rows
