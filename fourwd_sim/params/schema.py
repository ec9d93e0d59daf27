"""
The parameter schema: one :class:`Spec` per key (name, type, unit, range, default, text).

Every key exists once. Model keys live on the core dataclasses' fields
(:func:`spec_field`), the nodes' own settings in :mod:`fourwd_sim.params.node_settings`;
the nodes declare their ROS parameters from these specs, the CLI checks
parameters files with them, and ``docs/parameters.md`` is generated from them.
A spec's range is the envelope the integrator is tested for.
"""
from __future__ import annotations

from dataclasses import dataclass, field, fields, MISSING
import math
from typing import Any, Iterable

from ..errors import ParameterError

DOUBLE, INTEGER, STRING, BOOL, STRING_ARRAY, DOUBLE_ARRAY = (
    'double', 'integer', 'string', 'bool', 'string[]', 'double[]')


@dataclass(frozen=True)
class Spec:
    """
    One parameter. ``default=None`` means optional: unset unless given.

    ``low``/``high`` bound numbers (``low_open`` makes the lower bound
    exclusive); ``allow_inf`` also accepts +inf ("no limit"); ``choices``
    restricts strings.
    """

    key: str
    kind: str
    default: Any
    unit: str
    description: str
    low: float | None = None
    high: float | None = None
    low_open: bool = False
    allow_inf: bool = False
    choices: tuple[str, ...] = ()
    read_only: bool = False

    def check(self, value: Any) -> Any:
        """Return the value in its canonical type; :class:`ParameterError` names the key."""
        if value is None and self.default is None:
            return None
        k = self.kind
        if k == DOUBLE:
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ParameterError(f'{self.key}: must be a number, got {value!r}')
            value = float(value)
            if value == math.inf and self.allow_inf:
                return value
            if not math.isfinite(value):
                raise ParameterError(f'{self.key}: must be finite, got {value!r}')
        elif k == INTEGER:
            if isinstance(value, bool) or not isinstance(value, int):
                raise ParameterError(f'{self.key}: must be an integer, got {value!r}')
        elif k == BOOL:
            if not isinstance(value, bool):
                raise ParameterError(f'{self.key}: must be true or false, got {value!r}')
            return value
        elif k == STRING:
            if not isinstance(value, str):
                raise ParameterError(f'{self.key}: must be a string, got {value!r}')
            if self.choices and value not in self.choices:
                known = ', '.join(self.choices)
                raise ParameterError(f'{self.key}: unknown value {value!r}; known: {known}')
            return value
        elif k == STRING_ARRAY:
            if not (isinstance(value, (list, tuple)) and all(isinstance(x, str) for x in value)):
                raise ParameterError(f'{self.key}: must be a list of strings, got {value!r}')
            return list(value)
        elif k == DOUBLE_ARRAY:
            if not (isinstance(value, (list, tuple)) and all(
                    isinstance(x, (int, float)) and not isinstance(x, bool) for x in value)):
                raise ParameterError(f'{self.key}: must be a list of numbers, got {value!r}')
            out = [float(x) for x in value]
            if not all(math.isfinite(x) for x in out):
                raise ParameterError(f'{self.key}: values must be finite, got {value!r}')
            return out
        if self.low is not None and (value <= self.low if self.low_open else value < self.low):
            raise ParameterError(f"{self.key}: must be {'>' if self.low_open else '>='} "
                                 f'{self.low:g}, got {value!r}')
        if self.high is not None and value > self.high:
            raise ParameterError(f'{self.key}: must be <= {self.high:g}, got {value!r}')
        return value

    def _number(self, value: float) -> str:
        # an integer parameter's bounds as integers: 1048576, not 1.04858e+06
        return str(int(value)) if self.kind == INTEGER else f'{value:g}'

    def range_text(self) -> str:
        """Return the valid values as text, e.g. ``(0, 50]`` or ``steer | torque_only``."""
        if self.choices:
            return ' | '.join(self.choices)
        if self.low is None and self.high is None:
            return ''
        lo = '-inf' if self.low is None else self._number(self.low)
        hi = 'inf' if self.high is None else self._number(self.high)
        text = f"{'(' if self.low_open else '['}{lo}, {hi}]"
        return text + ' or .inf' if self.allow_inf else text


def spec_field(default: Any, unit: str, description: str, **kw: Any) -> Any:
    """Return a dataclass field carrying its parameter :class:`Spec` (key filled in later)."""
    meta = {'unit': unit, 'description': description, **kw}
    if default is MISSING:
        return field(metadata={'spec': meta})
    return field(default=default, metadata={'spec': meta})


def dataclass_specs(cls: type, prefix: str) -> tuple[Spec, ...]:
    """Return the specs of a dataclass's :func:`spec_field` fields, keys ``prefix + name``."""
    out = []
    for f in fields(cls):
        meta = f.metadata.get('spec')
        if meta is None:
            continue
        meta = dict(meta)
        kind = meta.pop('kind', None)
        default = f.default
        if kind is None:
            kind = (BOOL if isinstance(default, bool) else STRING if isinstance(default, str)
                    else INTEGER if isinstance(default, int) else DOUBLE)
        out.append(Spec(prefix + f.name, kind, default, **meta))
    return tuple(out)


def by_key(specs: Iterable[Spec]) -> dict[str, Spec]:
    """Index specs by key; a key given twice is a programming error."""
    out: dict[str, Spec] = {}
    for s in specs:
        if s.key in out and out[s.key] != s:
            raise AssertionError(f'parameter {s.key} is defined twice, differently')
        out[s.key] = s
    return out
