"""
ROS 2 parameters files for the CLI, read exactly as a node reads them.

A node started with ``--params-file F`` gets the ``/**`` section and its own
section (which wins); the CLI stands for the ``simulator`` node. Numbers
follow rcl's rules (:mod:`fourwd_sim.params.rcl_yaml`), every key is checked
against the one schema (:mod:`fourwd_sim.params.node_settings`), and a key no
fourwd_sim node knows is an error naming the closest known key.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping, Sequence, TYPE_CHECKING

from .flat_keys import from_flat
from .model_params import ModelParams
from .node_settings import check_known_key, node_specs
from .rcl_yaml import load_yaml
from ..errors import ParameterError

if TYPE_CHECKING:
    from .sensor_settings import SensorSuite

#: Largest parameters file read, bytes (real ones are a few kB).
MAX_PARAMS_FILE_BYTES = 1024 ** 2


def _flatten(prefix: str, tree: Mapping[str, Any], out: dict[str, Any]) -> None:
    for k, v in tree.items():
        key = f'{prefix}{k}'
        if isinstance(v, Mapping):
            _flatten(key + '.', v, out)
        else:
            out[key] = v


def _sections(node_name: str) -> tuple[str, ...]:
    return ('/**', f'/**/{node_name}', node_name, f'/{node_name}')


def read_params_file(path: str | Path, node_name: str = 'simulator') -> dict[str, Any]:
    """
    Read a ROS 2 parameters file into flat dotted keys, checked against the schema.

    The wildcard section ``/**`` is read first, then the section of
    ``node_name`` on top, as ``--params-file`` does for that node.
    """
    path = Path(path)
    doc = load_yaml(path, 'parameters file', MAX_PARAMS_FILE_BYTES, ParameterError)
    if not isinstance(doc, dict):
        raise ParameterError(f'{path}: expected a mapping of node sections with ros__parameters')
    flat: dict[str, Any] = {}
    found = False
    for name in _sections(node_name):
        sec = doc.get(name)
        if sec is None:
            continue
        if not isinstance(sec, dict) or not isinstance(sec.get('ros__parameters'), dict):
            raise ParameterError(f'{path}: section {name!r} has no ros__parameters mapping')
        _flatten('', sec['ros__parameters'], flat)
        found = True
    if not found:
        raise ParameterError(f"{path}: no '/**' or '{node_name}' section with ros__parameters")
    specs = node_specs(node_name)
    try:
        for key, value in flat.items():
            check_known_key(key)
            if key in specs:
                specs[key].check(value)
    except ParameterError as exc:
        raise ParameterError(f'{path}: {exc}') from None
    return flat


def check_params_file(path: str | Path, node_names: Sequence[str]) -> None:
    """
    Check a parameters file for every node that will read it, as ``--params-file`` gives it.

    An unknown key or a bad value raises :class:`ParameterError` naming the file and key;
    a node with no section of its own and no ``/**`` is skipped (it reads nothing there).
    """
    doc = load_yaml(Path(path), 'parameters file', MAX_PARAMS_FILE_BYTES, ParameterError)
    if not isinstance(doc, dict):
        raise ParameterError(f'{path}: expected a mapping of node sections with ros__parameters')
    for name in node_names:
        if any(sec in doc for sec in _sections(name)):
            read_params_file(path, name)


def load_params(path: str | Path, node_name: str = 'simulator') -> ModelParams:
    """Load the car (:class:`ModelParams`) of a parameters file, as ``node_name`` sees it."""
    flat = read_params_file(path, node_name)
    try:
        return from_flat(flat)
    except ParameterError as exc:
        raise ParameterError(f'{path}: {exc}') from None


def node_setting(flat: Mapping[str, Any], key: str, node_name: str = 'simulator') -> Any:
    """Return a node setting of a file read by :func:`read_params_file`, or its default."""
    spec = node_specs(node_name)[key]
    return spec.check(flat[key]) if key in flat else spec.default


def default_params_path() -> Path:
    """Return the path of ``config/model_car.yaml`` (share dir or source tree)."""
    from .. import config_path

    return config_path('model_car.yaml')


def default_params() -> ModelParams:
    """Load the default 1:10 car of ``config/model_car.yaml``."""
    return load_params(default_params_path())


def load_sensors(path: str | Path) -> 'SensorSuite | None':
    """Return the simulator's sensors of a parameters file (None unless IMU and encoders)."""
    from .sensor_settings import SensorSuite

    flat = read_params_file(path, 'simulator')
    values = {k: node_setting(flat, k) for k in node_specs('simulator')
              if k.startswith('sensors.')}
    return SensorSuite.from_values(values)
