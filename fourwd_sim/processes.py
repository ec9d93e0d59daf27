"""
Start the package's nodes as processes (the demo, benchmarks and tests use this).

``ros2 launch`` is not available from PyPI; this is the small part of it we need.
"""
from __future__ import annotations

import os
from pathlib import Path
import signal
import subprocess
import sys
import time
from typing import Any, Callable, Sequence


class NodeProcess:
    """
    One node as a child process, its output in a log file.

    By default the node's module runs under this interpreter; ``entry_point`` runs an
    installed console script instead (what tests of the installed executables want).
    """

    def __init__(self, exe: str, ros_args: Sequence[str], log_path: Path,
                 env: dict[str, str] | None = None, entry_point: Path | None = None) -> None:
        self.name = exe
        self.log_path = log_path
        self._fh = open(log_path, 'w')
        head = ([str(entry_point)] if entry_point
                else [sys.executable, '-m', 'fourwd_sim.entry', exe])
        cmd = [*head, '--ros-args', *ros_args]
        self.proc = subprocess.Popen(cmd, stdout=self._fh, stderr=subprocess.STDOUT,
                                     env=dict(os.environ if env is None else env,
                                              PYTHONUNBUFFERED='1'))

    @property
    def pid(self) -> int:
        return self.proc.pid

    def alive(self) -> bool:
        return self.proc.poll() is None

    def stop(self, sig: int = signal.SIGINT, timeout: float = 10.0) -> int:
        """Signal, wait, and kill if it does not go."""
        if self.alive():
            self.proc.send_signal(sig)
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)
        self._fh.close()
        return self.proc.returncode


def stop_all(nodes: Sequence[NodeProcess], sig: int = signal.SIGINT,
             timeout: float = 10.0) -> dict[str, int]:
    """
    Signal every node at once, then wait for each (killing what outlives ``timeout``).

    One after the other, each node's shutdown (rclpy's, the recorder closing its bag)
    added to the next's; at once they overlap. Returns name -> exit code.
    """
    for node in nodes:
        if node.alive():
            node.proc.send_signal(sig)
    deadline = time.monotonic() + timeout
    for node in nodes:
        try:
            node.proc.wait(max(0.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            node.proc.kill()        # never a second ``sig``: it would interrupt the first
            node.proc.wait(5)
    return {node.name: node.stop() for node in nodes}


def wait_for(pred: Callable[[], Any], timeout: float, what: str, spin: Callable[[], Any],
             procs: Sequence[NodeProcess], logs: Path, error: type[Exception],
             may_exit: str = '') -> None:
    """
    Spin until pred() holds; ``error`` after ``timeout`` s or when a node process exits.

    ``spin`` runs one turn of the caller's executor; ``may_exit`` names the one process
    that is meant to end by itself (the driver). Messages name ``what`` and the logs.
    """
    deadline = time.monotonic() + timeout
    while not pred():
        if time.monotonic() >= deadline:
            raise error(f'{what} within {timeout:g} s; see {logs}')
        spin()
        dead = [p.name for p in procs if not p.alive() and p.name != may_exit]
        if dead:
            raise error(f'node(s) exited early: {dead}; see {logs}')


class Probe:
    """
    An rclpy node in this process, on its own context and ROS domain.

    Tests, benchmarks and the demo use it to talk to the node processes over
    real DDS; waits are bounded loops, never fixed sleeps.
    """

    def __init__(self, domain_id: int, name: str = 'probe') -> None:
        import rclpy
        from rclpy.context import Context

        from .nodes.common import make_executor

        self._rclpy = rclpy
        self.domain_id = domain_id
        self.ctx = Context()
        rclpy.init(context=self.ctx, domain_id=domain_id)
        self.node = rclpy.create_node(f'{name}_{domain_id}', context=self.ctx)
        self.executor = make_executor(self.ctx)
        self.executor.add_node(self.node)

    def spin_until(self, pred: Callable[[], bool], timeout: float,
                   every: Callable[[], Any] | None = None) -> bool:
        """Spin until pred() is true or timeout (s); ``every`` runs each turn."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if every is not None:
                every()
            if pred():
                return True
            self.executor.spin_once(timeout_sec=0.002)
        return bool(pred())

    def spin_for(self, seconds: float) -> None:
        """Spin for a while (processing callbacks)."""
        self.spin_until(lambda: False, seconds)

    def close(self) -> None:
        """Destroy the node and shut its context down."""
        self.executor.shutdown()
        self.node.destroy_node()
        self._rclpy.try_shutdown(context=self.ctx)
