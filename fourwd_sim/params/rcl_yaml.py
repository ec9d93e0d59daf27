"""
YAML read the way rcl reads a parameters file, safely (no ROS needed).

ROS 2 nodes get their ``--params-file`` from rcl's C parser, whose scalar
rules differ from PyYAML's resolver: ``1e-05`` and ``1.0e3`` are doubles for
rcl but strings for PyYAML, ``yes``/``on`` are booleans, ``0x10`` is an
integer, quoted scalars are always strings. :func:`load_yaml` applies rcl's
rules (its ``get_value``: bool words, then ``strtol`` base 0, then ``strtod``,
a value out of range being a string) so that the CLI and the nodes read every
file alike.

Hostile files end in one :class:`~fourwd_sim.errors.FourWDError` naming
the file: anchors and aliases are refused (rcl refuses them too, and they make
"billion laughs" files), as are explicit tags, several documents, duplicate
keys, nesting deeper than :data:`MAX_DEPTH`, non-UTF-8 text and files larger
than the caller's cap. The document is built from libyaml's event stream
without recursion, so nothing here can exhaust the stack or the memory.
"""
from __future__ import annotations

import math
from pathlib import Path
import re
from typing import Any, Callable

from ..errors import FourWDError

#: Deepest nesting of mappings/sequences accepted (a parameters file needs ~6).
MAX_DEPTH = 64

_TRUE = frozenset(('Y', 'y', 'yes', 'Yes', 'YES', 'true', 'True', 'TRUE', 'on', 'On', 'ON'))
_FALSE = frozenset(('N', 'n', 'no', 'No', 'NO', 'false', 'False', 'FALSE', 'off', 'Off', 'OFF'))
_YAML_SPECIAL = {'.nan': math.nan, '.NaN': math.nan, '.NAN': math.nan}
_YAML_SPECIAL.update({f'{s}.{w}': (-math.inf if s == '-' else math.inf)
                      for s in ('', '+', '-') for w in ('inf', 'Inf', 'INF')})
# strtol(value, &end, 0) consuming the whole string (leading blanks allowed)
_INT = re.compile(r'[ \t\n\v\f\r]*[+-]?(?:0[xX][0-9a-fA-F]+|0[0-7]*|[1-9][0-9]*)\Z')
# strtod consuming the whole string: decimal, hex float, inf/infinity/nan[(chars)]
_DEC = re.compile(r'[ \t\n\v\f\r]*[+-]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?\Z')
_HEX = re.compile(r'[ \t\n\v\f\r]*([+-]?)0[xX]((?:[0-9a-fA-F]+\.?[0-9a-fA-F]*|\.[0-9a-fA-F]+)'
                  r'(?:[pP][+-]?[0-9]+)?)\Z')
_WORD = re.compile(r'[ \t\n\v\f\r]*([+-]?)(inf|infinity|nan(?:\([0-9A-Za-z_]*\))?)\Z',
                   re.IGNORECASE)
_INT64 = (-2 ** 63, 2 ** 63 - 1)


def rcl_scalar(text: str, quoted: bool) -> Any:
    """Type one YAML scalar as rcl's ``get_value`` does: bool, int, float or str."""
    if quoted:
        return text
    if text in _TRUE:
        return True
    if text in _FALSE:
        return False
    if len(text) <= 64 and _INT.match(text):   # longer: beyond int64 anyway
        ival = int(text.strip(), 8 if _is_octal(text) else 0)
        if _INT64[0] <= ival <= _INT64[1]:   # strtol sets ERANGE beyond int64
            return ival
    if text in _YAML_SPECIAL:
        return _YAML_SPECIAL[text]
    if _DEC.match(text):
        value = float(text)
        if math.isinf(value) or _underflows(value, text):
            return text   # strtod's ERANGE: rcl keeps it as a string
        return value
    m = _HEX.match(text)
    if m:
        mant = m.group(2)
        if 'p' not in mant.lower():
            mant += 'p0'
        try:
            value = float.fromhex(m.group(1) + '0x' + mant)
        except OverflowError:
            return text
        return value
    m = _WORD.match(text)
    if m:
        value = math.nan if m.group(2).lower().startswith('nan') else math.inf
        return -value if m.group(1) == '-' else value
    return text


def _is_octal(text: str) -> bool:
    s = text.strip().lstrip('+-')
    return len(s) > 1 and s[0] == '0' and s[1] not in 'xX'


def _underflows(value: float, text: str) -> bool:
    """Tell whether strtod reports ERANGE when a non-zero decimal rounds to a subnormal or zero."""
    if value != 0.0 and abs(value) >= 2.2250738585072014e-308:
        return False
    mantissa = re.split(r'[eE]', text.strip())[0]
    return any(c in '123456789' for c in mantissa)


def load_yaml(path: str | Path, what: str, max_bytes: int,
              error: Callable[[str], FourWDError] = FourWDError) -> Any:
    """
    Read one YAML document with rcl's scalar rules; ``error(msg)`` for every failure.

    ``what`` names the file's role in messages ("parameters file", "scenario").
    """
    path = Path(path)
    text = read_text(path, what, max_bytes, error)
    try:
        return parse_yaml(text)
    except _Refused as exc:
        raise error(f'{path}: {what}: {exc}') from None


def load_document(path: str | Path, what: str, max_bytes: int,
                  error: Callable[[str], FourWDError] = FourWDError) -> Any:
    """Read a YAML file (rcl's scalar rules) or, by its ``.json`` extension, a JSON one."""
    import json

    path = Path(path)
    if path.suffix.lower() != '.json':
        return load_yaml(path, what, max_bytes, error)
    text = read_text(path, what, max_bytes, error)
    try:
        return json.loads(text)
    except (json.JSONDecodeError, RecursionError, ValueError) as exc:
        raise error(f'{path}: {what} is not valid JSON '
                    f'({str(exc).splitlines()[0][:120]})') from None


def read_text(path: Path, what: str, max_bytes: int,
              error: Callable[[str], FourWDError] = FourWDError) -> str:
    """Return the UTF-8 text of a file no larger than max_bytes."""
    try:
        with open(path, 'rb') as fh:
            data = fh.read(max_bytes + 1)
    except OSError as exc:
        raise error(f'{path}: cannot read {what} ({exc.strerror})') from None
    if len(data) > max_bytes:
        raise error(f'{path}: {what} is larger than the {max_bytes // 1024 ** 2} MiB limit')
    try:
        return data.decode('utf-8')
    except UnicodeDecodeError as exc:
        raise error(f'{path}: {what} is not UTF-8 text (byte {exc.start})') from None


class _Refused(Exception):
    pass


def parse_yaml(text: str) -> Any:
    """Build the document from libyaml's events (iteratively); raises _Refused."""
    import yaml

    loader = getattr(yaml, 'CSafeLoader', yaml.SafeLoader)
    stack: list[tuple[Any, list]] = []   # (container, [pending key]) per open node
    root: list[Any] = []
    documents = 0

    def add(value: Any, line: int) -> None:
        if not stack:
            root.append(value)
            return
        container, pending = stack[-1]
        if isinstance(container, list):
            container.append(value)
        elif not pending:
            if isinstance(value, (dict, list)):
                raise _Refused(f'line {line}: a mapping key must be a scalar')
            pending.append(value)
        else:
            key = pending.pop()
            if key in container:
                raise _Refused(f'line {line}: duplicate key {key!r}')
            container[key] = value

    try:
        for ev in yaml.parse(text, Loader=loader):
            line = (ev.start_mark.line + 1) if ev.start_mark is not None else 0
            if isinstance(ev, yaml.AliasEvent) or getattr(ev, 'anchor', None):
                raise _Refused(f'line {line}: YAML anchors and aliases are not allowed')
            tag = getattr(ev, 'tag', None)
            if tag is not None:
                raise _Refused(f'line {line}: YAML tags ({tag}) are not allowed')
            if isinstance(ev, yaml.DocumentStartEvent):
                documents += 1
                if documents > 1:
                    raise _Refused(f'line {line}: more than one YAML document')
            elif isinstance(ev, yaml.ScalarEvent):
                is_key = bool(stack) and isinstance(stack[-1][0], dict) and not stack[-1][1]
                # keys are names (rcl keeps them as text: 'n' is no boolean there)
                add(ev.value if is_key else rcl_scalar(ev.value, ev.style in ("'", '"')), line)
            elif isinstance(ev, (yaml.MappingStartEvent, yaml.SequenceStartEvent)):
                if len(stack) >= MAX_DEPTH:
                    raise _Refused(f'line {line}: nested deeper than {MAX_DEPTH} levels')
                container: Any = {} if isinstance(ev, yaml.MappingStartEvent) else []
                add(container, line)
                stack.append((container, []))
            elif isinstance(ev, (yaml.MappingEndEvent, yaml.SequenceEndEvent)):
                stack.pop()
    except yaml.YAMLError as exc:
        raise _Refused(f'not valid YAML ({str(exc).splitlines()[0]})') from None
    return root[0] if root else None
