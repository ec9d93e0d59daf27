"""
What a simulated car's ROS stack is, once, for ``launch/sim.launch.py`` and ``fourwd-sim up``.

:func:`stack` lists the nodes (executable, arguments) for a parameters file, namespace and
clock; the launch file turns them into ``launch_ros`` actions on a Jazzy install, and
:func:`up` starts them as processes where ``ros2 launch`` is not installed (plain pip),
waiting until every node is up and connected before it says so.
"""
from __future__ import annotations

from dataclasses import dataclass
import os
from pathlib import Path
import signal
import sys
import time
from typing import Callable, Mapping, Sequence

from . import topics
from .errors import FourWDError

#: Wall seconds every node gets to come up and connect (a fresh numba cache compiles).
START_TIMEOUT_S = 120.0
#: after a node died at start-up, how long the others get to die too (to name them all)
OTHERS_EXIT_WAIT_S = 5.0


@dataclass(frozen=True)
class StackNode:
    """One node of the stack: its executable and its ``--ros-args`` parameters."""

    executable: str
    parameters: tuple[tuple[str, bool | str], ...] = ()

    def ros_args(self, params_file: Path, namespace: str) -> list[str]:
        """Return the node's arguments after ``--ros-args``."""
        out = ['--params-file', str(params_file)]
        if namespace:
            out += ['-r', f'__ns:={namespace}']
        for key, value in self.parameters:
            text = str(value).lower() if isinstance(value, bool) else str(value)
            out += ['-p', f'{key}:={text}']
        return out


def check_namespace(namespace: str) -> str:
    """Return a namespace as ROS wants it ('' or '/name'); raise on a bad one."""
    ns = namespace.strip()
    if not ns:
        return ''
    ns = '/' + ns.strip('/')
    if not all(part and (part[0].isalpha() or part[0] == '_')
               and all(c.isalnum() or c == '_' for c in part) for part in ns[1:].split('/')):
        raise FourWDError(f'namespace: {namespace!r} is not a ROS namespace (letters, digits, '
                          '_, parts separated by /, not starting with a digit)')
    return ns


def stack(use_sim_time: bool = False, record: str | Path | None = None) -> list[StackNode]:
    """
    Return the nodes of one car: simulator, reference model, controller, state publisher.

    On sim time the simulator is the clock (at real time) and the others follow it.
    ``record``: a recorder writing that bag directory ('': the recorder's own dated name;
    None: no recorder).
    """
    sim: tuple[tuple[str, bool | str], ...] = (('use_sim_time', True),) if use_sim_time else ()
    nodes = [StackNode('simulator', (('publish_clock', True),) if use_sim_time else ()),
             StackNode('reference_model', sim),
             StackNode('controller', sim),
             StackNode('state_publisher', sim)]
    if record is not None:
        nodes.append(StackNode('recorder', sim + ((('output', str(record)),) if str(record)
                                                  else ())))
    return nodes


def up(params_file: Path, namespace: str = '', use_sim_time: bool = False,
       record: Path | None = None, log_dir: Path | None = None,
       start_timeout_s: float = START_TIMEOUT_S, run_for_s: float | None = None) -> int:
    """Start the stack, wait until it is connected, run until Ctrl-C; returns an exit code."""
    from .processes import NodeProcess, Probe, stop_all

    from .params.files import check_params_file

    ns = check_namespace(namespace)
    if not params_file.is_file():
        raise FourWDError(f'{params_file}: no such parameters file')
    # as the CLI checks it, before anything starts: a typo is one line and exit 2, not a
    # node that runs on defaults with its warning in a log file
    check_params_file(params_file, [n.executable for n in stack(use_sim_time, record)])
    if record is not None and record.exists():
        raise FourWDError(f'{record}: exists already; a bag is never overwritten')
    log_dir = log_dir or Path(os.environ.get('TMPDIR', '/tmp')) / f'fourwd_up_{os.getpid()}'
    log_dir.mkdir(parents=True, exist_ok=True)
    domain = int(os.environ.get('ROS_DOMAIN_ID', '0') or 0)
    nodes = stack(use_sim_time, record)
    procs = [NodeProcess(n.executable, n.ros_args(params_file, ns),
                         log_dir / f'{n.executable}.log') for n in nodes]
    tails = [LogTail(p.name, p.log_path) for p in procs]

    def say() -> None:
        for tail in tails:
            for line in tail.news():
                print(line, file=sys.stderr, flush=True)
    probe = Probe(domain, 'fourwd_up')
    stop = {'now': False}

    def on_signal(signum, frame) -> None:     # noqa: ANN001 - signal handler signature
        stop['now'] = True
    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        from geometry_msgs.msg import TwistStamped
        from nav_msgs.msg import Odometry

        name = lambda t: f'{ns}/{t}' if ns else f'/{t}'  # noqa: E731
        got = {'odom': [], 'reference': []}
        probe.node.create_subscription(Odometry, name(topics.ODOM), got['odom'].append, 10)
        # on sim time the reference model publishes from the first driver demand on:
        # it is connected once its publisher is matched
        ref_sub = probe.node.create_subscription(TwistStamped, name(topics.REFERENCE),
                                                 got['reference'].append, 10)
        torques = name(topics.CMD_TORQUES)
        recording: dict[str, tuple[int, int]] = {}
        if record is not None:
            from .nodes.recorder import watch_status
            recording = watch_status(probe.node, name('recorder'))

        def waiting_for() -> str:
            """Return what the stack is not connected on yet ('' once it is)."""
            node = probe.node
            if not got['odom']:
                return f'no {name(topics.ODOM)} yet'
            if not (got['reference'] or ref_sub.get_publisher_count() > 0):
                return f'no {name(topics.REFERENCE)} publisher yet'
            if node.count_publishers(torques) == 0 or node.count_subscribers(torques) == 0:
                return f'{torques} has no publisher or no subscriber'
            if node.count_publishers(topics.TF) < 2:
                return f'{topics.TF} has fewer than 2 publishers'
            if record is None:
                return ''
            if not recording:
                return 'no status from the recorder yet'
            short = unmatched({t: n for t, (n, _) in recording.items()}, node.count_publishers)
            return f"the recorder is not matched on {', '.join(short)}" if short else ''
        started = time.monotonic()
        while waiting_for():
            dead = [p.name for p in procs if not p.alive()]
            if dead or stop['now'] or time.monotonic() - started > start_timeout_s:
                if dead:
                    # the others may be going for the same reason (a bad parameters file:
                    # the simulator, loading its kernels, refuses it last): name them all
                    probe.spin_until(lambda: not any(p.alive() for p in procs),
                                     OTHERS_EXIT_WAIT_S)
                why = (_exited(procs) if dead else 'interrupted' if stop['now']
                       else f'not connected after {start_timeout_s:g} s: {waiting_for()}')
                print(f'fourwd-sim up: error: {why}; logs in {log_dir}', file=sys.stderr)
                return 1
            say()
            probe.spin_for(0.05)
        say()
        print(f"fourwd-sim up: {', '.join(p.name for p in procs)} connected in "
              f'{time.monotonic() - started:.1f} s (namespace {ns or "/"}, '
              f"{'sim' if use_sim_time else 'wall'} time); logs in {log_dir}; Ctrl-C stops",
              flush=True)
        end = None if run_for_s is None else time.monotonic() + run_for_s
        while not stop['now'] and (end is None or time.monotonic() < end):
            say()
            if any(not p.alive() for p in procs):
                print(f'fourwd-sim up: error: {_exited(procs)}; logs in {log_dir}',
                      file=sys.stderr)
                return 1
            probe.spin_for(0.1)
        say()
        return 0
    finally:
        # all at once: each node's shutdown (the recorder closing its bag) overlaps the
        # others'; a node that got the terminal's Ctrl-C already ignores this one
        codes = stop_all(procs)
        probe.close()
        for s, handler in old.items():
            signal.signal(s, handler)
        unclean = {n: c for n, c in codes.items() if c not in (0, -signal.SIGINT)}
        if unclean:
            print(f'fourwd-sim up: warning: nodes exited uncleanly: {unclean}; logs in '
                  f'{log_dir}', file=sys.stderr)


class LogTail:
    """The warnings and errors a node wrote to its log since the last look (for the terminal)."""

    MARKS = ('[WARN]', '[ERROR]', '[FATAL]', 'error:', 'Traceback')

    def __init__(self, name: str, path: Path) -> None:
        self.name, self.path = name, path
        self._offset = 0
        self._partial = ''

    def news(self) -> list[str]:
        """Return the new warning and error lines, each prefixed with the node's name."""
        try:
            with self.path.open('r', errors='replace') as f:
                f.seek(self._offset)
                text = f.read()
                self._offset = f.tell()
        except OSError:
            return []
        lines = (self._partial + text).split('\n')
        self._partial = lines.pop()            # an unfinished last line waits
        return [f'{self.name}: {ln}' for ln in lines if any(m in ln for m in self.MARKS)]


def unmatched(recording: Mapping[str, int], publishers: Callable[[str], int]) -> list[str]:
    """
    Return the topics the recorder is matched with fewer publishers on than ``publishers``.

    ``recording``: topic -> publishers the recorder is matched with (its status).
    The recorder discovers the others on its own, sometimes seconds after the probe
    that counts ``publishers``: connected means it records every publisher seen.
    """
    return [f'{t} ({n} of {publishers(t)} publishers)' for t, n in recording.items()
            if n < publishers(t)]


def _exited(procs: list) -> str:
    """Name the nodes that exited and the first one's own error line, if it wrote one."""
    dead = [p for p in procs if not p.alive()]
    text = f"{', '.join(p.name for p in dead)} exited"
    for p in dead:
        try:
            errors = [ln for ln in p.log_path.read_text().splitlines()
                      if ln.startswith('error:')]
        except OSError:
            errors = []
        if errors:
            return f'{text} ({p.name}: {errors[0]})'
    return text


def node_main(argv: Sequence[str]) -> int:
    """``fourwd-sim node NAME [ROS args]``: run one node (no clash with other ``simulator``s)."""
    from .entry import NODE_MODULES

    if not argv or argv[0] not in NODE_MODULES:
        raise FourWDError(f"node: expected one of {', '.join(NODE_MODULES)}, got "
                          f'{argv[0] if argv else "nothing"!r}')
    # a fresh interpreter: numpy is loaded here already, the node wants one BLAS thread
    os.execv(sys.executable, [sys.executable, '-m', 'fourwd_sim.entry', *argv])
    return 0    # pragma: no cover - execv does not return
    return 0
