"""
Dotted keys (``vehicle.mass`` ...) <-> the model dataclasses, and their YAML form.

The form of ROS 2 parameters and of the ``model_parameters`` text bags carry.
"""
from __future__ import annotations

from typing import Any, Iterable, Mapping

from .groups import group_specs, GROUPS, MODEL_SPECS
from .model_params import ModelParams
from .schema import by_key
from .surfaces import surface, SURFACES, TyreParams
from ..errors import ParameterError


_MODEL = by_key(MODEL_SPECS)
MODEL_PREFIXES = ('vehicle.', 'tyre.', 'reference.', 'actuators.')


def from_flat(values: Mapping[str, Any]) -> ModelParams:
    """
    Build :class:`ModelParams` from dotted keys (``vehicle.mass`` ...).

    Keys outside ``vehicle.``, ``tyre.``, ``reference.`` and ``actuators.`` are ignored (they
    belong to the nodes); unknown keys inside them are an error, so a typo in
    a parameters file is never silently dropped. Absent keys take the
    schema's default (the default car); ``None`` means absent.
    """
    groups: dict[str, dict[str, Any]] = {name: {} for name, _, _ in GROUPS}
    tyre: dict[str, Any] = {}
    for key, value in values.items():
        if not key.startswith(MODEL_PREFIXES):
            continue
        spec = _MODEL.get(key)
        if spec is None:
            raise ParameterError(f'{key}: unknown parameter{did_you_mean(key, _MODEL)}')
        if value is None:
            continue
        if key.startswith('tyre.'):
            tyre[key.partition('.')[2]] = spec.check(value)
            continue
        name, prefix = next((n, pre) for n, _, pre in GROUPS if key.startswith(pre))
        groups[name][key[len(prefix):]] = spec.check(value)
    explicit = [k for k in ('c1', 'c2', 'c3') if k in tyre]
    if explicit:
        if len(explicit) != 3:
            lacking = sorted({'c1', 'c2', 'c3'} - set(explicit))[0]
            raise ParameterError(f'tyre.{lacking}: missing (give all of c1, c2, c3)')
        t = TyreParams(tyre['c1'], tyre['c2'], tyre['c3'], 'custom')
    else:
        t = surface(tyre.get('surface', _MODEL['tyre.surface'].default))
    parts = {name: cls(**groups[name]) for name, cls, _ in GROUPS}
    return ModelParams(tyre=t, **parts)


def to_flat(p: ModelParams) -> dict[str, Any]:
    """Inverse of :func:`from_flat` (``None`` left out; a Table 2 curve by its name)."""
    out: dict[str, Any] = {}
    for name, _, prefix in GROUPS:
        group = getattr(p, name)
        for s in group_specs(prefix):
            value = getattr(group, s.key[len(prefix):])
            if value is not None:
                out[s.key] = value
        if name == 'reference':
            if SURFACES.get(p.tyre.surface) == p.tyre:
                out['tyre.surface'] = p.tyre.surface
            else:
                out['tyre.c1'], out['tyre.c2'], out['tyre.c3'] = p.tyre.c1, p.tyre.c2, p.tyre.c3
    return out


def did_you_mean(key: str, known: Iterable[str]) -> str:
    """`` (did you mean 'x'?)`` for the closest known key, or ''."""
    import difflib

    close = difflib.get_close_matches(key, list(known), n=1, cutoff=0.6)
    return f" (did you mean '{close[0]}'?)" if close else ''


def parameters_yaml(params: ModelParams) -> str:
    """Return the flat keys of a car as YAML (``key: value`` lines; what bags carry)."""
    import yaml

    return yaml.safe_dump(to_flat(params), sort_keys=False)


def ros_params_yaml(flat: Mapping[str, Any]) -> str:
    """Return flat keys as a parameters file every node takes (``/**: ros__parameters``)."""
    import yaml

    ros: dict[str, dict[str, Any]] = {}
    for key, value in flat.items():
        group, _, name = key.partition('.')
        ros.setdefault(group, {})[name] = value
    return yaml.safe_dump({'/**': {'ros__parameters': ros}}, sort_keys=False)


def params_from_yaml(text: str, where: str = 'parameters') -> ModelParams:
    """Return the car of :func:`parameters_yaml` text (validated like every file)."""
    import yaml

    try:
        flat = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ParameterError(f'{where}: not YAML ({str(exc).splitlines()[0]})') from None
    if not isinstance(flat, dict):
        raise ParameterError(f'{where}: expected key: value lines')
    return from_flat(flat)


#: The custom tyre curve's keys: all three, or none (the surface's curve).
TYRE_CURVE_KEYS = ('tyre.c1', 'tyre.c2', 'tyre.c3')


def tyre_rule(values: dict[str, Any], changed: Iterable[str]) -> dict[str, Any]:
    """
    Apply the run-time rule of the tyre keys to ``values`` after ``changed`` were set.

    Setting ``tyre.surface`` (and none of c1, c2, c3) clears a custom curve: the surface is
    in force. Setting some of c1, c2, c3 without a custom curve in force takes the others
    from the current surface (``ros2 param set`` sets one at a time). Unsetting one of them
    unsets all three (back to the surface). Returns the new values (a copy).
    """
    out = dict(values)
    changed = set(changed)
    curve = changed & set(TYRE_CURVE_KEYS)
    if 'tyre.surface' in changed and not curve:
        for k in TYRE_CURVE_KEYS:
            out[k] = None
    elif curve:
        if any(out.get(k) is None for k in curve):
            for k in TYRE_CURVE_KEYS:
                out[k] = None
        elif any(out.get(k) is None for k in TYRE_CURVE_KEYS):
            base = surface(out.get('tyre.surface', _MODEL['tyre.surface'].default))
            for k in TYRE_CURVE_KEYS:
                if out.get(k) is None:
                    out[k] = getattr(base, k.partition('.')[2])
    return out
