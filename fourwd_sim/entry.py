"""
The nodes' console entry points (``simulator``, ``ros2 run fourwd_sim simulator``, ...).

A node's numerical work is tiny (3x3 matrices, one car): multi-threaded BLAS would only
spin idle threads on the other core after every call, stealing it from the other nodes.
BLAS reads its thread count when numpy loads, so each entry point sets one thread here,
before it imports its node (and numpy); importing a node module has no such side effect.
``python -m fourwd_sim.entry NAME [ROS args]`` runs a node the same way.
"""
from __future__ import annotations

from functools import partial
import importlib
import os
import sys
from typing import Sequence

#: Node executable -> its module (each has a ``main(args)``).
NODE_MODULES = {
    'simulator': 'fourwd_sim.nodes.simulator',
    'reference_model': 'fourwd_sim.nodes.reference_model',
    'controller': 'fourwd_sim.nodes.controller',
    'recorder': 'fourwd_sim.nodes.recorder',
    'driver': 'fourwd_sim.nodes.driver',
    'path_driver': 'fourwd_sim.nodes.path_driver',
    'state_publisher': 'fourwd_sim.nodes.state_publisher',
    'teleop': 'fourwd_sim.nodes.teleop',
    'closed_loop': 'fourwd_sim.nodes.closed_loop',
}


def _answered(name: str, argv: Sequence[str]) -> bool:
    """
    Answer ``--help`` or ``--version`` (before ``--ros-args``) without starting the node.

    rclpy would pass them on as non-ROS arguments and the node would start (``recorder
    --help`` recorded a bag into the working directory).
    """
    own = list(argv[1:])
    if '--ros-args' in own:
        own = own[:own.index('--ros-args')]
    if '--version' in own:
        from . import __version__

        print(f'{name} (fourwd_sim) {__version__}')
        return True
    if '-h' in own or '--help' in own:
        doc = (importlib.import_module(NODE_MODULES[name]).__doc__ or '').strip()
        summary = doc.split('\n\n')[0].replace('``', '')
        print(f'usage: {name} [--help] [--version] [--ros-args [--params-file FILE] '
              '[-p KEY:=VALUE ...] [-r __ns:=/NAMESPACE]]\n')
        print(summary + '\n')
        print(f'Parameters: fourwd-sim params --node {name} (and docs/parameters.md).')
        return True
    return False


def run_node(name: str, argv: Sequence[str] | None = None) -> None:
    """Run one node by its executable name with one BLAS thread."""
    for var in ('OPENBLAS_NUM_THREADS', 'OMP_NUM_THREADS', 'MKL_NUM_THREADS'):
        os.environ.setdefault(var, '1')
    if _answered(name, sys.argv if argv is None else argv):
        return
    importlib.import_module(NODE_MODULES[name]).main(None if argv is None else list(argv))


# the console scripts (setup.py): each a call of run_node with its name
simulator = partial(run_node, 'simulator')
reference_model = partial(run_node, 'reference_model')
controller = partial(run_node, 'controller')
recorder = partial(run_node, 'recorder')
driver = partial(run_node, 'driver')
path_driver = partial(run_node, 'path_driver')
state_publisher = partial(run_node, 'state_publisher')
teleop = partial(run_node, 'teleop')
closed_loop = partial(run_node, 'closed_loop')


if __name__ == '__main__':
    if len(sys.argv) < 2 or sys.argv[1] not in NODE_MODULES:
        sys.exit(f"usage: python -m fourwd_sim.entry {{{','.join(NODE_MODULES)}}} "
                 '[--ros-args ...]')
    run_node(sys.argv[1], [sys.argv[0]] + sys.argv[2:])
