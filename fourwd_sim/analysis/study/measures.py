"""
One task of a study: its cars under every condition, as rows (plain dicts).

Runs on a Dask worker: everything it needs comes in the :class:`~.spec.Study` it is given.
"""
from __future__ import annotations

import math

import numpy as np

from .spec import Study
from ..limits import compute_limits, LIMITS_COLUMNS, limits_rows
from ..maneuver import (DLC_KEYS, ManeuverError, procedure, RAMP_KEYS, STEP_KEYS,
                        SWD_KEYS, SWEEP_KEYS)

#: The maneuvers a study runs, and the scalar keys each gives (its columns, prefixed).
MANEUVER_KEYS = {'step-steer': STEP_KEYS, 'slowly-increasing-steer': RAMP_KEYS,
                 'sine-with-dwell': SWD_KEYS, 'swept-sine': SWEEP_KEYS,
                 'double-lane-change': DLC_KEYS}
#: The Ishigami function's constants (a = 7, b = 0.1: the usual ones).
ISHIGAMI_A, ISHIGAMI_B = 7.0, 0.1


def ishigami(x: np.ndarray) -> float:
    """Return sin x1 + a sin^2 x2 + b x3^4 sin x1 for x in [-pi, pi]^3."""
    return float(math.sin(x[0]) + ISHIGAMI_A * math.sin(x[1]) ** 2
                 + ISHIGAMI_B * x[2] ** 4 * math.sin(x[0]))


def ishigami_indices() -> dict[str, tuple[float, float]]:
    """Return the analytic (S1, ST) of x1, x2, x3 (Saltelli et al., Global Sensitivity)."""
    a, b, pi = ISHIGAMI_A, ISHIGAMI_B, math.pi
    v1 = 0.5 * (1 + b * pi ** 4 / 5) ** 2
    v2 = a ** 2 / 8
    v13 = b ** 2 * pi ** 8 * (1 / 18 - 1 / 50)
    var = v1 + v2 + v13
    return {'x1': (v1 / var, (v1 + v13) / var), 'x2': (v2 / var, v2 / var),
            'x3': (0.0, v13 / var)}


def run_task(study: Study, task: int) -> list[dict]:
    """Return the rows of one task: per car, surface and speed, every measure's columns."""
    rows = []
    slip = math.radians(study.max_side_slip_deg)
    speeds = np.array(study.speeds)
    for car in study.task_cars(task):
        varied = {k: float(v) for k, v in zip(study.keys, study.values[car])}
        for surface in study.surfaces:
            per_speed: list[dict] = [{} for _ in speeds]
            if 'limits' in study.measures:
                lim = compute_limits(study.car(car, surface), slip, speeds, show_progress=False)
                for out, row in zip(per_speed, limits_rows(lim)):
                    out.update({k: row[k] for k in LIMITS_COLUMNS if k != 'speed'})
            for name, keys in MANEUVER_KEYS.items():
                if name not in study.measures:
                    continue
                params = study.car(car, surface)
                for v, out in zip(speeds, per_speed):
                    try:
                        values = procedure(params, name, float(v), slip).metrics
                    except ManeuverError:        # a condition it refuses: null there
                        values = {}
                    out.update({f'{name}.{k}': values.get(k) for k in keys})
            if 'test-ishigami' in study.measures:
                x = [-math.pi + 2 * math.pi * (float(v) - lo) / (hi - lo)
                     for v, (lo, hi) in zip(study.values[car][:3], study.ranges[:3])]
                for out in per_speed:
                    out['test-ishigami.y'] = ishigami(np.array(x))
            for v, out in zip(speeds, per_speed):
                rows.append({'car': car, **varied, 'speed': float(v), 'surface': surface,
                             **out})
    return rows
