"""
What a node's command line asks for, and which of it a parameters file overrides (no ROS).

rcl gives a node's own section of a ``--params-file`` precedence over a bare ``-p``
(which counts for every node, like ``/**``): ``controller --ros-args --params-file
config/model_car_realistic.yaml -p feedback:=ground_truth`` stays on sensors. That is
rcl's rule and stays; :func:`shadowed` finds each such ``-p`` so that the node can say so.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

from .files import MAX_PARAMS_FILE_BYTES
from .rcl_yaml import load_yaml, parse_yaml
from ..errors import ParameterError


@dataclass(frozen=True)
class Shadowed:
    """A ``-p key:=value`` that a node section of a parameters file overrides."""

    key: str
    given: Any              #: what -p asked for
    in_force: Any           #: what the file's section sets
    path: Path
    section: str


def ros_arguments(argv: Sequence[str]) -> tuple[dict[str, str], list[Path]]:
    """Return the ``-p name:=value`` texts and ``--params-file`` paths after ``--ros-args``."""
    params: dict[str, str] = {}
    files: list[Path] = []
    inside = False
    it = iter(argv)
    for arg in it:
        if arg == '--ros-args':
            inside = True
        elif arg == '--':
            inside = False
        elif inside and arg in ('-p', '--param'):
            name, sep, value = next(it, '').partition(':=')
            if sep:
                params[name] = value
        elif inside and arg == '--params-file':
            files.append(Path(next(it, '')))
    return params, files


def _node_sections(doc: dict, name: str, namespace: str) -> list[tuple[str, dict]]:
    """Return the sections of ``doc`` for this node by its name, not ``/**``."""
    ns = namespace.rstrip('/')
    names = {name, f'/{name}', f'/**/{name}', f'{ns}/{name}'}
    out = []
    for key, sec in doc.items():
        tree = sec.get('ros__parameters') if isinstance(sec, dict) else None
        if key in names and isinstance(tree, dict):
            out.append((key, tree))
    return out


def _lookup(tree: dict, key: str) -> tuple[bool, Any]:
    node: Any = tree
    for part in key.split('.'):
        if not isinstance(node, dict) or part not in node:
            return False, None
        node = node[part]
    return (not isinstance(node, dict)), node


def shadowed(argv: Sequence[str], name: str, namespace: str = '/') -> list[Shadowed]:
    """Return each ``-p`` of ``argv`` that a node section of its parameters files overrides."""
    params, files = ros_arguments(argv)
    if not params or not files:
        return []
    out = []
    for path in files:
        try:
            doc = load_yaml(path, 'parameters file', MAX_PARAMS_FILE_BYTES, ParameterError)
        except ParameterError:
            continue            # the node reports a bad file itself
        if not isinstance(doc, dict):
            continue
        for section, tree in _node_sections(doc, name, namespace):
            for key, text in params.items():
                found, value = _lookup(tree, key)
                if found:
                    try:
                        given = parse_yaml(text) if text else ''
                    except Exception:       # noqa: BLE001 - not YAML: rcl takes the text
                        given = text
                    if given != value:
                        out.append(Shadowed(key, given, value, path, section))
    return out
