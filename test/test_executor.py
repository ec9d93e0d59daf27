"""
The executor the nodes spin in (nodes/executor.py): everything rclpy's does, over real DDS.

Each test builds nodes on its own context and ROS domain inside this process and spins
them in a :class:`FastExecutor` (in the loopback namespace, as every test that starts
ROS nodes).
"""
from __future__ import annotations

import re
import threading
import time
import warnings

from fourwd_sim.nodes import executor
from fourwd_sim.nodes.executor import FastExecutor
import pytest
import rclpy
from rclpy.context import Context
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.qos import QoSProfile, ReliabilityPolicy
from ros_harness import next_domain, require_loopback_namespace
from std_msgs.msg import Int64
from std_srvs.srv import Trigger

RELIABLE = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)


@pytest.fixture
def ctx():
    """Yield a context on a fresh domain, shut down afterwards."""
    require_loopback_namespace()
    c = Context()
    rclpy.init(context=c, domain_id=next_domain())
    yield c
    rclpy.try_shutdown(context=c)


def spin_until(ex: FastExecutor, pred, timeout: float = 10.0) -> bool:
    """Spin until pred() holds (bounded)."""
    end = time.monotonic() + timeout
    while time.monotonic() < end and not pred():
        ex.spin_once(timeout_sec=0.01)
    return bool(pred())


def make(ctx, *names: str):
    """Return an executor and the named nodes on ctx, spun by it."""
    ex = FastExecutor(context=ctx)
    nodes = [rclpy.create_node(n, context=ctx) for n in names]
    for n in nodes:
        ex.add_node(n)
    return ex, nodes


def test_messages_arrive_in_order_once_each(ctx) -> None:
    ex, (a, b) = make(ctx, 'talker', 'listener')
    got: list[int] = []
    b.create_subscription(Int64, 'numbers', lambda m: got.append(m.data), RELIABLE)
    pub = a.create_publisher(Int64, 'numbers', RELIABLE)
    assert spin_until(ex, lambda: pub.get_subscription_count() == 1)
    for k in range(50):
        pub.publish(Int64(data=k))
        ex.spin_once(timeout_sec=0.0)
    assert spin_until(ex, lambda: len(got) >= 50)
    ex.spin_once(timeout_sec=0.05)
    assert got == list(range(50))


def test_timers_fire_at_their_period_and_cancelled_ones_do_not(ctx) -> None:
    ex, (n,) = make(ctx, 'timers')
    ticks: list[float] = []
    cancelled: list[float] = []
    n.create_timer(0.01, lambda: ticks.append(time.monotonic()))
    t2 = n.create_timer(0.01, lambda: cancelled.append(1.0))
    t2.cancel()
    assert spin_until(ex, lambda: len(ticks) >= 30)
    assert not cancelled
    span = ticks[-1] - ticks[0]
    # 29 periods of 10 ms: a timer that fired at every wake-up would be far faster
    assert span >= 0.2, span


def test_service_call_from_a_client_completes(ctx) -> None:
    ex, (srv_node, cli_node) = make(ctx, 'server', 'client')
    srv_node.create_service(Trigger, 'ping', lambda req, res: setattr(res, 'success', True)
                            or setattr(res, 'message', 'pong') or res)
    cli = cli_node.create_client(Trigger, 'ping')
    assert spin_until(ex, cli.service_is_ready)
    done: list[str] = []
    future = cli.call_async(Trigger.Request())
    future.add_done_callback(lambda f: done.append(f.result().message))   # an executor task
    assert spin_until(ex, lambda: bool(done))
    assert future.result().success and done == ['pong']


def test_entities_made_and_destroyed_in_callbacks(ctx) -> None:
    ex, (a, b) = make(ctx, 'talker', 'listener')
    first: list[int] = []
    second: list[int] = []
    pub = a.create_publisher(Int64, 'numbers', RELIABLE)
    state: dict = {}

    def on_first(m: Int64) -> None:
        first.append(m.data)
        if m.data == 3:
            # swap: this subscription goes, another one comes, within a callback
            b.destroy_subscription(state['sub'])
            state['sub'] = b.create_subscription(Int64, 'numbers',
                                                 lambda m: second.append(m.data), RELIABLE)

    state['sub'] = b.create_subscription(Int64, 'numbers', on_first, RELIABLE)
    assert spin_until(ex, lambda: pub.get_subscription_count() == 1)
    k = 0

    def send() -> bool:
        nonlocal k
        pub.publish(Int64(data=k))
        k += 1
        return len(second) >= 5

    end = time.monotonic() + 10.0
    while time.monotonic() < end and not send():
        ex.spin_once(timeout_sec=0.01)
    assert first[:4] == [0, 1, 2, 3] and len(first) == 4
    assert len(second) >= 5 and all(x > 3 for x in second)


def test_a_callback_exception_propagates(ctx) -> None:
    ex, (a, b) = make(ctx, 'talker', 'listener')

    def boom(m: Int64) -> None:
        raise RuntimeError(f'bad message {m.data}')

    b.create_subscription(Int64, 'numbers', boom, RELIABLE)
    pub = a.create_publisher(Int64, 'numbers', RELIABLE)
    assert spin_until(ex, lambda: pub.get_subscription_count() == 1)
    pub.publish(Int64(data=7))
    with pytest.raises(RuntimeError, match='bad message 7'):
        spin_until(ex, lambda: False, timeout=5.0)


def test_coroutine_callbacks_run(ctx) -> None:
    ex, (a, b) = make(ctx, 'talker', 'listener')
    got: list[int] = []

    async def on(m: Int64) -> None:
        got.append(m.data)

    b.create_subscription(Int64, 'numbers', on, RELIABLE)
    pub = a.create_publisher(Int64, 'numbers', RELIABLE)
    assert spin_until(ex, lambda: pub.get_subscription_count() == 1)
    for k in range(5):
        pub.publish(Int64(data=k))
    assert spin_until(ex, lambda: len(got) == 5)
    assert got == list(range(5))


def test_qos_events_reach_their_callbacks(ctx) -> None:
    # QoS events are not in the fast wait set: rclpy's spin takes them within a sweep
    ex, (a, b) = make(ctx, 'talker', 'listener')
    events: list = []
    b.create_subscription(Int64, 'numbers', lambda m: None, RELIABLE,
                          event_callbacks=SubscriptionEventCallbacks(
                              incompatible_qos=events.append))
    a.create_publisher(Int64, 'numbers',
                       QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT))
    assert spin_until(ex, lambda: bool(events))
    assert events[0].total_count >= 1


def test_spin_ends_on_shutdown(ctx) -> None:
    ex, (n,) = make(ctx, 'quitter')
    n.create_timer(0.05, lambda: rclpy.try_shutdown(context=ctx))
    t0 = time.monotonic()
    with pytest.raises(ExternalShutdownException):
        while time.monotonic() - t0 < 10.0:
            ex.spin_once()          # blocks: only the shutdown can end it
    assert time.monotonic() - t0 < 10.0


def test_shutdown_from_another_thread_wakes_a_blocked_spin(ctx) -> None:
    ex, (n,) = make(ctx, 'sleeper')
    n.create_subscription(Int64, 'numbers', lambda m: None, RELIABLE)
    ex.spin_once(timeout_sec=0.0)
    threading.Timer(0.2, lambda: rclpy.try_shutdown(context=ctx)).start()
    t0 = time.monotonic()
    with pytest.raises(ExternalShutdownException):
        for _ in range(1000):
            ex.spin_once()          # nothing to do: blocks until the shutdown
    assert time.monotonic() - t0 < 5.0


# -- the fence: what the fast path reads of rclpy --------------------------------------
def test_the_installed_rclpy_has_everything_the_fast_path_reads(ctx) -> None:
    # fails loudly (naming the attribute) when an rclpy update removes one
    assert executor.fast_path_unsupported(SingleThreadedExecutor(context=ctx)) is None
    assert executor.rclpy_version() is not None
    with warnings.catch_warnings():
        warnings.simplefilter('error', executor.FastPathWarning)
        assert FastExecutor(context=ctx).fallback_reason is None


def _delivers(ex, a, b) -> list[int]:
    got: list[int] = []
    b.create_subscription(Int64, 'numbers', lambda m: got.append(m.data), RELIABLE)
    pub = a.create_publisher(Int64, 'numbers', RELIABLE)
    assert spin_until(ex, lambda: pub.get_subscription_count() == 1)
    for k in range(20):
        pub.publish(Int64(data=k))
    assert spin_until(ex, lambda: len(got) == 20)
    return got


@pytest.mark.parametrize('what, patch', [
    ('_rclpy.WaitSet', lambda mp: mp.setattr(executor, '_rclpy', object())),
    ('WaitSet.get_ready_entities', lambda mp: mp.delattr(
        executor._rclpy.WaitSet, 'get_ready_entities')),
    ('Subscription._callback_type', lambda mp: mp.setattr(
        executor.Subscription, 'callback', property(lambda self: self._callback))),
    ('outside the tested range', lambda mp: mp.setattr(executor, 'rclpy_version',
                                                       lambda: '8.0.0')),
])
def test_a_missing_internal_falls_back_to_rclpys_executor_with_one_warning(
        ctx, monkeypatch, what, patch) -> None:
    patch(monkeypatch)
    with pytest.warns(executor.FastPathWarning, match=re.escape(what)) as record:
        ex = FastExecutor(context=ctx)
    assert len(record) == 1 and what in ex.fallback_reason
    monkeypatch.undo()        # the nodes below are rclpy's own again
    nodes = [rclpy.create_node(n, context=ctx) for n in ('talker', 'listener')]
    for n in nodes:
        ex.add_node(n)
    assert _delivers(ex, *nodes) == list(range(20))     # rclpy's path, the same messages


def test_the_rclpy_version_comes_from_package_xml_without_metadata(monkeypatch,
                                                                   tmp_path) -> None:
    import importlib.metadata

    def no_metadata(name: str) -> str:
        raise importlib.metadata.PackageNotFoundError(name)
    monkeypatch.setattr(importlib.metadata, 'version', no_metadata)
    share = tmp_path / 'share' / 'rclpy'
    share.mkdir(parents=True)
    (share / 'package.xml').write_text('<package><name>rclpy</name>'
                                       '<version>7.1.9</version></package>')
    pkg = tmp_path / 'lib' / 'python3' / 'site-packages' / 'rclpy'
    pkg.mkdir(parents=True)
    monkeypatch.setattr(executor.rclpy, '__file__', str(pkg / '__init__.py'))
    assert executor.rclpy_version() == '7.1.9'


def test_executor_internals_are_checked_by_name() -> None:
    # rclpy uses them itself, so their loss is seen at construction, named
    reason = executor.fast_path_unsupported(object())
    for attr in ('_is_shutdown', '_context', '_guard', '_sigint_gc'):
        assert f'SingleThreadedExecutor.{attr}' in reason
