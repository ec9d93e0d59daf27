"""
A study's SPEC.yaml: the base car, what varies, the conditions, the measures.

Every car of the study is built (and so checked by the parameter schema) here, before any
work: a refused combination fails the whole spec with one line naming it.
"""
from __future__ import annotations

from dataclasses import dataclass
import hashlib
import itertools
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from ... import config_path
from ...errors import FourWDError
from ...params.files import load_params
from ...params.flat_keys import from_flat, to_flat, TYRE_CURVE_KEYS
from ...params.groups import MODEL_SPECS
from ...params.model_params import ModelParams
from ...params.rcl_yaml import load_yaml
from ...params.schema import by_key
from ...params.surfaces import SURFACES

#: A spec file larger than this is refused before it is parsed.
MAX_SPEC_BYTES = 1 << 20
TOP_KEYS = ('params', 'vary', 'sample', 'surfaces', 'speeds', 'measures', 'max_side_slip_deg')
#: A derived key a study may vary: l_r / (l_f + l_r) at the base car's wheelbase.
LOAD_SHARE = 'front_axle_load_share'
#: Measures, by name: ``limits`` is every column of ``fourwd-sim limits``; the test-only
#: ``test-ishigami`` (the Ishigami function of the first three varied keys, each mapped
#: from its range to [-pi, pi]) has known Sobol indices.
MEASURES = ('limits', 'step-steer', 'slowly-increasing-steer', 'sine-with-dwell',
            'swept-sine', 'double-lane-change', 'test-ishigami')
#: The standard procedures of ``fourwd-sim maneuver`` that it does not have yet.
MANEUVERS: tuple[str, ...] = ()
#: Cars per task, by the costliest measure (limits: about 2 s per car and surface); the
#: partition is fixed by the spec, never by the number of workers.
CARS_PER_TASK = {'limits': 2, 'step-steer': 4, 'slowly-increasing-steer': 4,
                 'sine-with-dwell': 2, 'swept-sine': 2, 'double-lane-change': 4,
                 'test-ishigami': 512}
_MODEL = by_key(MODEL_SPECS)


class StudyError(FourWDError):
    """A study spec (or its output directory) is refused; the message names what."""


@dataclass(frozen=True)
class Study:
    """A checked study: its cars (one row of ``values`` each) and conditions."""

    path: Path
    base: ModelParams
    keys: tuple[str, ...]               # the varied keys, as spelled in the spec
    values: np.ndarray                  # (n_cars, n_keys)
    ranges: tuple[tuple[float, float], ...]
    sobol: dict[str, Any] | None        # {'n': N, 'seed': s} for a Sobol sample
    surfaces: tuple[str, ...]
    speeds: tuple[float, ...]
    measures: tuple[str, ...]
    max_side_slip_deg: float
    digest: str                         # of the spec's content: a changed spec is refused

    @property
    def n_cars(self) -> int:
        """Return how many cars the study has."""
        return int(self.values.shape[0])

    @property
    def cars_per_task(self) -> int:
        """Return the cars of one task (:data:`CARS_PER_TASK` of the costliest measure)."""
        return min(CARS_PER_TASK[m] for m in self.measures)

    @property
    def n_tasks(self) -> int:
        """Return how many tasks it is cut into."""
        return -(-self.n_cars // self.cars_per_task)

    def task_cars(self, task: int) -> range:
        """Return the car indices of one task."""
        n = self.cars_per_task
        return range(task * n, min((task + 1) * n, self.n_cars))

    def car(self, index: int, surface: str) -> ModelParams:
        """Return car ``index`` on a surface (the checked build of :func:`build_car`)."""
        return build_car(self.base, self.keys, self.values[index], surface)


def _fail(msg: str) -> StudyError:
    return StudyError(msg)


def build_car(base: ModelParams, keys: tuple[str, ...], values: np.ndarray,
              surface: str) -> ModelParams:
    """
    Return the base car with the varied values set, on a surface.

    ``front_axle_load_share`` sets l_f and l_r at the base wheelbase. A varied tyre
    coefficient takes the others from the surface (the curve is then a custom one).
    """
    flat = to_flat(base)
    for k in TYRE_CURVE_KEYS:
        flat.pop(k, None)
    flat['tyre.surface'] = surface
    curve = {}
    for key, value in zip(keys, values):
        v = float(value)
        if key == LOAD_SHARE:
            wheelbase = base.vehicle.cog_to_front_axle + base.vehicle.cog_to_rear_axle
            flat['vehicle.cog_to_front_axle'] = wheelbase * (1.0 - v)
            flat['vehicle.cog_to_rear_axle'] = wheelbase * v
        elif key in TYRE_CURVE_KEYS:
            curve[key] = v
        else:
            flat[key] = int(round(v)) if _MODEL[key].kind == 'integer' else v
    if curve:
        t = SURFACES[surface]
        flat.pop('tyre.surface')
        flat.update({'tyre.c1': t.c1, 'tyre.c2': t.c2, 'tyre.c3': t.c3, **curve})
    return from_flat(flat)


def _number(where: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or \
            not math.isfinite(float(value)):
        raise _fail(f'{where}: must be a finite number, got {value!r}')
    return float(value)


def _check_range(key: str, lo: float, hi: float) -> None:
    if key == LOAD_SHARE:
        if not (0.0 < lo <= hi < 1.0):
            raise _fail(f'vary.{key}: the range must lie in (0, 1), got [{lo:g}, {hi:g}]')
        return
    spec = _MODEL[key]
    for v in (lo, hi):
        try:
            spec.check(int(round(v)) if spec.kind == 'integer' else v)
        except FourWDError as exc:
            raise _fail(f'vary.{key}: {lo:g}..{hi:g} is outside the schema '
                        f'({spec.range_text()}): {exc}') from None
    if hi < lo:
        raise _fail(f'vary.{key}: from {lo:g} is above to {hi:g}')


def _vary(doc: dict, sampling: bool) -> tuple[list[str], list[tuple[float, float]], list]:
    vary = doc.get('vary')
    if not isinstance(vary, dict) or not vary:
        raise _fail('vary: expected a mapping of parameter keys to {from, to[, steps]}')
    keys, ranges, axes = [], [], []
    for key, entry in vary.items():
        key = str(key)
        if key == 'tyre.surface':
            raise _fail('vary.tyre.surface: surfaces are conditions (surfaces: [...]), '
                        'not varied parameters')
        if key != LOAD_SHARE:
            spec = _MODEL.get(key)
            prefixes = ('vehicle.', 'tyre.', 'reference.', 'actuators.')
            if spec is None or not key.startswith(prefixes):
                raise _fail(f'vary.{key}: unknown model key (see docs/parameters.md, or '
                            f'{LOAD_SHARE})')
            if spec.kind not in ('double', 'integer'):
                raise _fail(f'vary.{key}: not a number ({spec.kind})')
        if not isinstance(entry, dict) or set(entry) - {'from', 'to', 'steps'}:
            raise _fail(f'vary.{key}: expected {{from, to, steps}}, got {entry!r}')
        if 'from' not in entry or 'to' not in entry:
            raise _fail(f'vary.{key}: needs from and to')
        lo = _number(f'vary.{key}.from', entry['from'])
        hi = _number(f'vary.{key}.to', entry['to'])
        _check_range(key, lo, hi)
        if sampling:
            if 'steps' in entry:
                raise _fail(f'vary.{key}: steps with sample: a Sobol sample takes ranges only')
        else:
            steps = entry.get('steps')
            if isinstance(steps, bool) or not isinstance(steps, int) or steps < 2:
                raise _fail(f'vary.{key}.steps: must be an integer >= 2, got {steps!r}')
            axes.append(np.linspace(lo, hi, steps))
        keys.append(key)
        ranges.append((lo, hi))
    if LOAD_SHARE in keys and ({'vehicle.cog_to_front_axle', 'vehicle.cog_to_rear_axle'}
                               & set(keys)):
        raise _fail(f'vary: {LOAD_SHARE} together with vehicle.cog_to_front_axle or '
                    'vehicle.cog_to_rear_axle (it sets both)')
    return keys, ranges, axes


def load_study(path: Path) -> Study:
    """Read, check and expand a SPEC.yaml; :class:`StudyError` names the first problem."""
    path = Path(path)
    doc = load_yaml(path, 'study spec', MAX_SPEC_BYTES, StudyError)
    if not isinstance(doc, dict):
        raise _fail(f'{path}: expected a mapping with params, vary, surfaces, speeds, '
                    'measures')
    for key in doc:
        if key not in TOP_KEYS:
            raise _fail(f'{key}: unknown key (known: {", ".join(TOP_KEYS)})')
    where = doc.get('params')
    if not isinstance(where, str):
        raise _fail("params: expected the path of the base car's parameters file")
    params_path = Path(where)
    if not params_path.is_absolute():
        # from the working directory, else beside the spec, else a shipped car by its name
        tries = [params_path, path.parent / params_path, config_path(params_path.name)]
        params_path = next((p for p in tries if p.is_file()), params_path)
    if not params_path.is_file():
        raise _fail(f'params: no such file {where!r}')
    base = load_params(params_path)
    sample = doc.get('sample')
    sobol = None
    if sample is not None:
        if not isinstance(sample, dict) or sample.get('method') != 'sobol' or \
                set(sample) - {'method', 'n', 'seed'}:
            raise _fail(f'sample: expected {{method: sobol, n: N, seed: S}}, got {sample!r}')
        n = sample.get('n')
        if isinstance(n, bool) or not isinstance(n, int) or n < 2 or n & (n - 1):
            raise _fail(f'sample.n: must be a power of 2 (SALib base sample size), got {n!r}')
        seed = sample.get('seed', 0)
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise _fail(f'sample.seed: must be an integer >= 0, got {seed!r}')
        sobol = {'n': n, 'seed': seed}
    keys, ranges, axes = _vary(doc, sobol is not None)
    surfaces = doc.get('surfaces', [base.tyre.surface])
    if not isinstance(surfaces, list) or not surfaces or \
            not all(isinstance(s, str) for s in surfaces):
        raise _fail('surfaces: expected a list of surface names')
    for s in surfaces:
        if s not in SURFACES:
            raise _fail(f"surfaces: unknown surface {s!r}; known: {', '.join(SURFACES)}")
    speeds = doc.get('speeds')
    if not isinstance(speeds, list) or not speeds:
        raise _fail('speeds: expected a list of speeds, m/s')
    speeds = [_number('speeds', v) for v in speeds]
    for v in speeds:
        if not 0.0 < v <= base.reference.max_speed:
            raise _fail(f'speeds: {v:g} m/s is outside (0, reference.max_speed = '
                        f'{base.reference.max_speed:g}]')
    measures = doc.get('measures')
    if not isinstance(measures, list) or not measures:
        raise _fail('measures: expected a list, e.g. [limits]')
    for m in measures:
        if m in MANEUVERS:
            raise _fail(f'measures: {m!r} is a maneuver of `fourwd-sim maneuver`, which this '
                        'version does not have yet')
        if m not in MEASURES:
            raise _fail(f'measures: unknown measure {m!r}; known: '
                        + ', '.join(x for x in MEASURES if not x.startswith('test-')))
    if 'test-ishigami' in measures and len(keys) < 3:
        raise _fail('measures: test-ishigami needs three varied keys')
    slip = _number('max_side_slip_deg', doc.get('max_side_slip_deg', 5.0))
    if not 0.0 < slip < 45.0:
        raise _fail(f'max_side_slip_deg: must be in (0, 45), got {slip:g}')
    if sobol is None:
        values = np.array(list(itertools.product(*axes)), dtype=float)
    else:
        from SALib.sample import sobol as sobol_sample

        problem = {'num_vars': len(keys), 'names': keys, 'bounds': [list(r) for r in ranges]}
        values = np.asarray(sobol_sample.sample(problem, sobol['n'], calc_second_order=False,
                                                seed=sobol['seed']), dtype=float)
    canonical = json.dumps({'doc': doc, 'base': repr(base)}, sort_keys=True, default=str)
    study = Study(path, base, tuple(keys), values, tuple(ranges), sobol, tuple(surfaces),
                  tuple(speeds), tuple(measures), slip,
                  hashlib.sha256(canonical.encode()).hexdigest()[:16])
    for i in range(study.n_cars):               # every car, before any work
        for s in study.surfaces:
            try:
                study.car(i, s)
            except FourWDError as exc:
                combo = ', '.join(f'{k} = {v:g}' for k, v in zip(keys, values[i]))
                raise _fail(f'car {i} ({combo}) on {s} is refused: {exc}') from None
    return study
