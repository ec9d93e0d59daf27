"""
``fourwd-sim set-param [--namespace NS] KEY VALUE``: one key on every node of a car.

``ros2 param set /simulator tyre.surface ice`` changes the simulator alone, and the
reference model and controller go on with dry asphalt: one car, two truths. This sets
the key on every running node of the namespace that declares it (the schema says which),
VALUE typed as rcl types ``-p`` values, and prints each node's answer. No ros2cli needed.
"""
from __future__ import annotations

import os
import time
from typing import Any

from .errors import InputError
from .params.node_settings import NODE_SPECS
from .params.rcl_yaml import parse_yaml


#: Seconds without a new node in the graph after which discovery is taken as complete.
GRAPH_SETTLE_S = 2.5


def typed(text: str) -> Any:
    """Return VALUE as rcl types a ``-p name:=VALUE`` (1 integer, 1.0 double, [a, b] list)."""
    try:
        return parse_yaml(text) if text.strip() else ''
    except Exception:       # noqa: BLE001 - not YAML: rcl takes the text as a string
        return text


def declaring_nodes(key: str) -> list[str]:
    """Return the package's nodes that declare ``key`` (from the schema)."""
    return [name for name, specs in NODE_SPECS.items() if any(s.key == key for s in specs)]


def set_param(key: str, text: str, namespace: str = '', timeout_s: float = 5.0,
              out: Any = None) -> int:
    """Set ``key`` on every node of ``namespace`` that declares it; return the exit code."""
    import sys

    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter

    from .processes import Probe

    out = out or sys.stdout
    names = declaring_nodes(key)
    if not names:
        raise InputError(f'{key}: no node of the package declares it '
                         '(fourwd-sim params --node NAME lists them)')
    value = typed(text)
    ns = '/' + namespace.strip('/') if namespace.strip('/') else '/'
    probe = Probe(int(os.environ.get('ROS_DOMAIN_ID', '0')), 'set_param')
    try:
        node = probe.node

        # every node that could declare the key: its parameter service, found by DDS
        # discovery (seconds apart in a fresh process, more on a busy machine): wait for
        # all of them or timeout_s, at least GRAPH_SETTLE_S after the first one came
        clients = {name: node.create_client(SetParameters,
                                            f"{ns.rstrip('/')}/{name}/set_parameters")
                   for name in names}

        def running() -> list[str]:
            return sorted(n for n, c in clients.items() if c.service_is_ready())
        start = time.monotonic()
        probe.spin_until(lambda: len(running()) == len(names), timeout_s)
        if running():
            # one node can be slow to be found: the others never stop a late one
            settle = GRAPH_SETTLE_S - (time.monotonic() - start)
            probe.spin_until(lambda: len(running()) == len(names), max(settle, 0.0))
        seen = running()
        if not seen:
            which = ', '.join(names)
            print(f'fourwd-sim set-param: error: no node declaring {key} runs in namespace '
                  f"'{ns}' (it would be one of {which})", file=sys.stderr)
            return 2
        code = 0
        for name in seen:
            path = f"{ns.rstrip('/')}/{name}"
            req = SetParameters.Request(
                parameters=[Parameter(key, value=value).to_parameter_msg()])
            future = clients[name].call_async(req)
            if not probe.spin_until(future.done, timeout_s):
                print(f'{path}: no answer within {timeout_s:g} s', file=out)
                code = 1
                continue
            (result,) = future.result().results
            if result.successful:
                print(f'{path}: {key} = {value!r}', file=out)
            else:
                print(f'{path}: refused: {result.reason}', file=out)
                code = 1
        return code
    finally:
        probe.close()
