"""
Start nodes as processes and talk to them over real Fast DDS (no mocks).

Each harness has its own ROS_DOMAIN_ID; the whole test run is inside
tools/loopback-only, so nothing leaves the machine.
"""
from __future__ import annotations

import itertools
import os
from pathlib import Path
import signal
import subprocess
import sys
import time
from typing import Any

from fourwd_sim.processes import NodeProcess, Probe, stop_all
from rclpy.qos import QoSProfile, ReliabilityPolicy

ROOT = Path(__file__).resolve().parent.parent
PARAMS = ROOT / 'config' / 'model_car.yaml'
BIN = Path(sys.executable).parent
RELIABLE = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
#: pytest-xdist's workers (gw0, gw1 ...) each take their own band of domains
_WORKER = int(os.environ.get('PYTEST_XDIST_WORKER', 'gw0')[2:] or 0)
_WORKERS = int(os.environ.get('PYTEST_XDIST_WORKER_COUNT', '1'))
_BAND = 100 // max(1, _WORKERS)
_domains = itertools.count(int(os.environ.get('FOURWD_TEST_DOMAIN_BASE', '0')))


#: ``make test-long`` (FOURWD_TEST_LONG=1, the tests marked ``window``): the wall-clock
#: windows that ``make test`` shortens, at their full length, with the same assertions.
LONG = os.environ.get('FOURWD_TEST_LONG') == '1'


def window_s(short: float, full: float) -> float:
    """Return a wall-clock window's length (s): ``short`` in ``make test``, else ``full``."""
    return full if LONG else short


def require_loopback_namespace() -> None:
    """
    With FOURWD_REQUIRE_LOOPBACK=1 (make test, CI) node tests must run in tools/loopback-only.

    Without it (e.g. ``colcon test`` on an ordinary Jazzy machine) they run on
    the machine's network, as any ROS test does.
    """
    if os.environ.get('FOURWD_REQUIRE_LOOPBACK') == '1':
        assert os.environ.get('FOURWD_IN_LOOPBACK_NS') == '1', (
            'run node tests through tools/loopback-only (make test)')


def next_domain() -> int:
    """Return a ROS_DOMAIN_ID that no other test running now uses (1 .. 100)."""
    return _WORKER * _BAND + next(_domains) % _BAND + 1


class Harness:
    """Processes under test plus an in-process probe node on the same domain."""

    def __init__(self, name: str = 'probe') -> None:
        require_loopback_namespace()
        assert os.environ.get('FOURWD_NODES_FORBIDDEN') != '1', (
            'a test that starts node processes is marked @pytest.mark.ros')
        self.domain_id = next_domain()
        self.env = dict(os.environ, ROS_DOMAIN_ID=str(self.domain_id), PYTHONUNBUFFERED='1')
        self.probe = Probe(self.domain_id, name)
        self.node = self.probe.node
        self.executor = self.probe.executor
        self.spin_until = self.probe.spin_until
        self.spin_for = self.probe.spin_for
        self.procs: dict[str, subprocess.Popen] = {}
        self.subscriptions: dict[str, Any] = {}
        self.logs: dict[str, Path] = {}
        self._nodes: list[NodeProcess] = []

    # -- processes ----------------------------------------------------------
    def start(self, exe: str, *ros_args: str, key: str | None = None,
              params: Path | None = PARAMS, log_dir: Path | None = None,
              env: dict[str, str] | None = None) -> subprocess.Popen:
        """Start an installed executable with ``--ros-args``; its log under ``key``."""
        key = key or exe
        args = (['--params-file', str(params)] if params is not None else []) + list(ros_args)
        log = (log_dir or Path(os.environ.get('TMPDIR', '/tmp'))) / (
            f"fourwd_{self.domain_id}_{key.replace('/', '_')}.log")
        self.logs[key] = log
        node = NodeProcess(exe, args, log, self.env | (env or {}), entry_point=BIN / exe)
        self._nodes.append(node)
        self.procs[key] = node.proc
        return node.proc

    def log(self, key: str) -> str:
        return self.logs[key].read_text()

    def stop(self, key: str, sig: int = signal.SIGINT, timeout: float = 10.0) -> int:
        p = self.procs[key]
        if p.poll() is None:
            p.send_signal(sig)
            try:
                p.wait(timeout)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(5)
        return p.returncode

    # -- probe --------------------------------------------------------------
    def collect(self, msg_type: Any, topic: str, qos: QoSProfile = RELIABLE) -> list:
        """Subscribe; received (monotonic time, msg) pairs accumulate in the list."""
        box: list = []
        self.subscriptions[topic] = self.node.create_subscription(
            msg_type, topic, lambda m: box.append((time.monotonic(), m)), qos)
        return box

    def wait_for_publishers(self, *topics: str, timeout: float = 30.0) -> None:
        """Wait until each collected topic is matched with a publisher (before a fast run)."""
        for topic in topics:
            sub = self.subscriptions[topic]
            assert self.spin_until(lambda: sub.get_publisher_count() > 0, timeout), (
                f'no publisher matched on {topic} after {timeout} s')

    def publisher(self, msg_type: Any, topic: str, qos: QoSProfile = RELIABLE):
        return self.node.create_publisher(msg_type, topic, qos)

    def wait_for_subscribers(self, pub, n: int = 1, timeout: float = 20.0) -> None:
        assert self.spin_until(lambda: pub.get_subscription_count() >= n, timeout), (
            f'no subscriber on {pub.topic_name} after {timeout} s')

    def set_params(self, node: str, timeout: float = 10.0, **values: Any) -> list:
        """Set parameters of a node process over its service; returns the results."""
        from rcl_interfaces.srv import SetParameters
        from rclpy.parameter import Parameter

        client = self.node.create_client(SetParameters, f'{node}/set_parameters')
        try:
            assert self.spin_until(client.service_is_ready, timeout), f'{node}: no parameters'
            req = SetParameters.Request(parameters=[Parameter(k, value=v).to_parameter_msg()
                                                    for k, v in values.items()])
            future = client.call_async(req)
            assert self.spin_until(future.done, timeout), f'{node}: set_parameters timed out'
            return list(future.result().results)
        finally:
            self.node.destroy_client(client)

    def trigger(self, service: str, timeout: float = 10.0):
        """Call a std_srvs/Trigger service; returns the response."""
        from std_srvs.srv import Trigger

        client = self.node.create_client(Trigger, service)
        try:
            assert self.spin_until(client.service_is_ready, timeout), f'no service {service}'
            future = client.call_async(Trigger.Request())
            assert self.spin_until(future.done, timeout), f'{service} timed out'
            return future.result()
        finally:
            self.node.destroy_client(client)

    def close(self) -> None:
        stop_all(self._nodes)
        self.probe.close()
