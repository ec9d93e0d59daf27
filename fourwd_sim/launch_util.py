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
from typing import Sequence

NODE_MODULES = {
    'simulator': 'fourwd_sim.nodes.simulator',
    'reference_model': 'fourwd_sim.nodes.reference_model',
    'controller': 'fourwd_sim.nodes.controller',
    'recorder': 'fourwd_sim.nodes.recorder',
}


class NodeProcess:
    """One node as a child process, its output in a log file."""

    def __init__(self, exe: str, ros_args: Sequence[str], log_path: Path,
                 env: dict[str, str] | None = None) -> None:
        self.name = exe
        self.log_path = log_path
        self._fh = open(log_path, 'w')
        cmd = [sys.executable, '-m', NODE_MODULES[exe], '--ros-args', *ros_args]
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
