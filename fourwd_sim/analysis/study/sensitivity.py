"""
Sobol indices of every measure by SALib (``calc_second_order: false``), per condition.

The rows of one condition in car order are the Saltelli sample's N (D + 2) model runs.
"""
from __future__ import annotations

import math
import sys
from typing import Any, TextIO

import numpy as np

from .spec import Study

#: Columns that are conditions or labels, not measures.
NOT_MEASURES = ('car', 'speed', 'surface')


def condition_key(speed: float, surface: str) -> str:
    """Return the key of one condition in sensitivity.json: ``speed=<v>,surface=<name>``."""
    return f'speed={speed!r},surface={surface}'


def sobol_indices(study: Study, table: Any, stream: TextIO = sys.stderr) -> dict:
    """Return {measure: {parameter: {S1, S1_ci95, ST, ST_ci95}}} (per condition if many)."""
    from SALib.analyze import sobol

    assert study.sobol is not None
    problem = {'num_vars': len(study.keys), 'names': list(study.keys),
               'bounds': [list(r) for r in study.ranges]}
    data = table.to_pydict()
    measures = [c for c in data if c not in NOT_MEASURES and c not in study.keys]
    out: dict[str, dict] = {}
    skipped: dict[str, str] = {}
    for surface in study.surfaces:
        for speed in study.speeds:
            rows = [i for i in range(len(data['car']))
                    if data['surface'][i] == surface and data['speed'][i] == speed]
            rows.sort(key=lambda i: data['car'][i])
            result: dict[str, dict] = {}
            for m in measures:
                y = [data[m][i] for i in rows]
                if m == 'max_steering_uncertain' or any(isinstance(v, (str, bool)) for v in y):
                    skipped[m] = 'text or a flag'
                    continue
                if any(v is None or (isinstance(v, float) and math.isnan(v)) for v in y):
                    skipped[m] = 'null for some car'
                    continue
                arr = np.array(y, dtype=float)
                if np.ptp(arr) == 0.0:
                    skipped[m] = 'the same for every car'
                    continue
                si = sobol.analyze(problem, arr, calc_second_order=False, conf_level=0.95,
                                   print_to_console=False, seed=study.sobol['seed'])
                result[m] = {p: {'S1': float(si['S1'][j]), 'S1_ci95': float(si['S1_conf'][j]),
                                 'ST': float(si['ST'][j]), 'ST_ci95': float(si['ST_conf'][j])}
                             for j, p in enumerate(study.keys)}
            out[condition_key(speed, surface)] = result
    for m, why in skipped.items():
        stream.write(f'study: warning: {m} left out of the Sobol indices ({why})\n')
    if len(out) == 1:
        return next(iter(out.values()))
    return out
