"""
The executor every node of the package spins in: rclpy's, with a fast path for messages.

rclpy's ``SingleThreadedExecutor`` rebuilds its wait set in Python at every wake-up:
it filters every entity of the node through its callback group, enters each handle in a
context stack, asks every QoS-event handler to add itself, then walks every entity again
to find the ready ones. A node with a few dozen entities (parameter services, QoS-event
handlers of every publisher) pays ~100 µs of CPU for that per message, which is most of
what one hop of a lockstep loop costs (`benchmarks/bench_nodes.py`).

Here a wake-up that only brings messages or timers is handled directly: one wait set
holding the handles of the nodes' subscriptions, timers, services, clients and guard
conditions, refilled from a cached list (rebuilt only when an entity is created or
destroyed); each ready subscription's message is taken and its callback called, each due
timer called, as rclpy's executor does. Everything else that wakes it (a service request,
a response, a task or the executor's guard; a coroutine callback) and, at least every
``sweep_period_s``, QoS events (which are not in the fast wait set) goes to rclpy's own
``spin_once``, so those keep rclpy's exact semantics. Callbacks run one at a time in
this thread, as in rclpy's single-threaded executor; an exception raised by a callback
propagates out of ``spin_once``; a shutdown raises ``ExternalShutdownException``.

How it differs from rclpy's ``SingleThreadedExecutor``:

* callback groups are not consulted on the fast path (every callback runs in this one
  thread, one at a time, so a group could only forbid what cannot happen here);
* waitables (QoS events) and what the fast wait set does not hold are serviced at the
  sweeps, up to ``sweep_period_s`` (50 ms) late;
* ``spin_once(None)`` returns within a sweep period even when nothing came;
* ``spin_until_future_complete`` runs on rclpy's own path (it calls ``spin_once`` with
  rclpy's timeouts, and the futures it waits on complete in rclpy's tasks).

It reaches into rclpy where rclpy's own ``wait_for_message`` does (``_rclpy.WaitSet``,
the entities' handles), into a subscription's ``_callback_type`` and into the executor's
``_is_shutdown``, ``_context`` and guard conditions. Those are feature-detected at
construction, and rclpy's version must be in :data:`RCLPY_TESTED` (the range
``test/test_executor.py`` holds it to rclpy's behaviour on): otherwise the executor warns
once and is rclpy's ``SingleThreadedExecutor`` unchanged. ``FOURWD_SIM_EXECUTOR=rclpy``
runs every node in rclpy's executor anyway.
"""
from __future__ import annotations

import importlib.metadata
from inspect import iscoroutinefunction
from pathlib import Path
import re
import time
from typing import Any, Callable
import warnings

import rclpy
from rclpy.exceptions import InvalidHandle
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.subscription import Subscription
from rclpy.timer import Timer

#: at least this often rclpy's own spin handles what the fast path does not wait on
SWEEP_PERIOD_S = 0.05
#: rclpy versions the fast path is tested on: >= the first, < the second
RCLPY_TESTED = ((7, 1), (7, 2))
#: what the fast path reads of rclpy: (object, attribute) pairs, checked at construction
_WAIT_SET_METHODS = ('add_subscription', 'add_timer', 'add_service', 'add_client',
                     'add_guard_condition', 'clear_entities', 'wait', 'get_ready_entities',
                     'destroy_when_not_in_use')
_EXECUTOR_ATTRIBUTES = ('_is_shutdown', '_context', '_guard', '_sigint_gc')


class FastPathWarning(RuntimeWarning):
    """The fast path is off: this rclpy lacks what it reads, or is not a tested version."""


def rclpy_version() -> str | None:
    """
    Return the installed rclpy's version, or None if it cannot be told.

    rclpy has no ``__version__``: the distribution's metadata (the PyPI wheels), else the
    ``package.xml`` of a ROS install (share/rclpy beside the prefix).
    """
    try:
        return importlib.metadata.version('rclpy')
    except importlib.metadata.PackageNotFoundError:
        pass
    here = Path(rclpy.__file__).resolve()
    for parent in here.parents:
        xml = parent / 'share' / 'rclpy' / 'package.xml'
        if xml.is_file():
            m = re.search(r'<version>\s*([^<\s]+)\s*</version>', xml.read_text())
            return m.group(1) if m else None
    return None


def _version_tuple(version: str) -> tuple[int, ...]:
    return tuple(int(x) for x in re.findall(r'\d+', version)[:3])


def fast_path_unsupported(executor: Any = None) -> str | None:
    """Return why the fast path cannot run on this rclpy, or None if it can."""
    version = rclpy_version()
    if version is None:
        return 'the version of rclpy cannot be told'
    lo, hi = RCLPY_TESTED
    if not lo <= _version_tuple(version) < hi:
        return (f'rclpy {version} is outside the tested range >={".".join(map(str, lo))},'
                f'<{".".join(map(str, hi))}')
    wait_set = getattr(_rclpy, 'WaitSet', None)
    if wait_set is None:
        return 'rclpy has no _rclpy.WaitSet'
    missing = [f'WaitSet.{m}' for m in _WAIT_SET_METHODS if not hasattr(wait_set, m)]
    callback_type = getattr(Subscription, 'CallbackType', None)
    if callback_type is None or not hasattr(callback_type, 'MessageOnly'):
        missing.append('Subscription.CallbackType.MessageOnly')
    # set by the callback's setter: no instance to look at yet, so look at its code
    setter = getattr(getattr(Subscription, 'callback', None), 'fset', None)
    if setter is None or '_callback_type' not in setter.__code__.co_names:
        missing.append('Subscription._callback_type')
    if executor is not None:
        missing += [f'SingleThreadedExecutor.{a}' for a in _EXECUTOR_ATTRIBUTES
                    if not hasattr(executor, a)]
    return f"rclpy lacks {', '.join(missing)}" if missing else None


class FastExecutor(SingleThreadedExecutor):
    """A ``SingleThreadedExecutor`` that takes messages and runs timers without rclpy's wait."""

    def __init__(self, *, context: Any = None, sweep_period_s: float = SWEEP_PERIOD_S) -> None:
        super().__init__(context=context)
        #: why the fast path is off (this is then rclpy's executor), or None
        self.fallback_reason = fast_path_unsupported(self)
        if self.fallback_reason is not None:
            warnings.warn(f"FastExecutor: {self.fallback_reason}; running rclpy's "
                          'SingleThreadedExecutor instead', FastPathWarning, stacklevel=2)
        self._sweep_period_s = sweep_period_s
        self._next_sweep = 0.0
        self._key: tuple = ()
        self._subs: list[Subscription] = []      # taken here
        self._timers: list[Timer] = []           # called here
        self._adds: list[tuple[Callable, Any]] = []
        self._wait_set: Any = None

    def _entities(self) -> tuple:
        """Return everything the fast wait set holds, as objects (compared by identity)."""
        out: list = []
        for node in self.get_nodes():
            out.extend(node.subscriptions)
            out.extend(node.timers)
            out.extend(node.services)
            out.extend(node.clients)
            out.extend(node.guards)
        return tuple(out)

    def _rebuild(self, key: tuple) -> None:
        """Make a new wait set for these entities (an entity was created or destroyed)."""
        self._key = key
        nodes = self.get_nodes()
        subs = [s for n in nodes for s in n.subscriptions]
        timers = [t for n in nodes for t in n.timers]
        services = [s for n in nodes for s in n.services]
        clients = [c for n in nodes for c in n.clients]
        guards = [g for n in nodes for g in n.guards]
        guards += [g for g in (self._guard, self._sigint_gc) if g is not None]
        # a coroutine callback needs rclpy's tasks: it is waited on here, run there
        self._subs = [s for s in subs if not iscoroutinefunction(s.callback)]
        self._timers = [t for t in timers if not iscoroutinefunction(t.callback)]
        ws = _rclpy.WaitSet(len(subs), len(guards), len(timers), len(clients), len(services),
                            0, self._context.handle)
        self._adds = ([(ws.add_subscription, s.handle) for s in subs]
                      + [(ws.add_timer, t.handle) for t in timers]
                      + [(ws.add_service, s.handle) for s in services]
                      + [(ws.add_client, c.handle) for c in clients]
                      + [(ws.add_guard_condition, g.handle) for g in guards])
        self._wait_set = ws

    def spin_once(self, timeout_sec: float | None = None) -> None:
        """Wait for work up to ``timeout_sec`` (None: forever) and do it."""
        if self.fallback_reason is not None:
            super().spin_once(timeout_sec=timeout_sec)
            return
        if self._is_shutdown:
            return                      # rclpy's spin_once returns quietly then too
        if not self._context.ok():
            self._release()
            raise ExternalShutdownException()   # what rclpy's wait raises
        now = time.monotonic()
        if now >= self._next_sweep:
            # rclpy's own path for QoS events (not in the fast wait set)
            self._next_sweep = now + self._sweep_period_s
            super().spin_once(timeout_sec=0.0)
            return
        key = self._entities()
        if key != self._key:
            self._rebuild(key)
        wait_s = self._next_sweep - now
        if timeout_sec is not None and 0.0 <= timeout_sec < wait_s:
            wait_s = timeout_sec
        ws = self._wait_set
        ws.clear_entities()
        for add, handle in self._adds:
            add(handle)
        ws.wait(int(wait_s * 1e9))
        if not self._context.ok():
            self._release()
            raise ExternalShutdownException()   # shut down while waiting (its guard woke us)
        subs_ready = ws.get_ready_entities('subscription')
        timers_ready = ws.get_ready_entities('timer')
        guards_ready = ws.get_ready_entities('guard_condition')
        others_ready = ws.get_ready_entities('service') or ws.get_ready_entities('client')
        # hold no entity while callbacks run: one may destroy another (rclpy's wait set
        # lives for one wait only, for the same reason)
        ws.clear_entities()
        taken = 0
        for sub in self._subs:
            try:
                if sub.handle.pointer in subs_ready:
                    taken += 1
                    self._take_and_call(sub)
            except InvalidHandle:
                pass                  # destroyed by an earlier callback of this wake-up
        for tmr in self._timers:
            try:
                if tmr.handle.pointer in timers_ready:
                    taken += 1
                    # rclpy checks again: a timer cancelled meanwhile must not fire
                    if tmr.handle.is_timer_ready():
                        tmr.handle.call_timer()
                        tmr.callback()
            except InvalidHandle:
                pass
        if guards_ready or others_ready or len(subs_ready) + len(timers_ready) > taken:
            for node in self.get_nodes():
                for gc in node.guards:
                    if gc.handle.pointer in guards_ready:
                        gc.trigger()  # this wait consumed it: rclpy's wait must see it
            # one of the batch; what is still ready wakes the next wait at once
            super().spin_once(timeout_sec=0.0)

    def _release(self) -> None:
        """
        Let go of the wait set and the handles it was filled with.

        rclpy's wait sets live for one wait, inside the context; this one would otherwise
        outlive the context and the nodes, and finalising it then crashes the process.
        """
        ws, self._wait_set = self._wait_set, None
        self._key, self._subs, self._timers, self._adds = (), [], [], []
        if ws is not None:
            ws.destroy_when_not_in_use()

    def shutdown(self, timeout_sec: float | None = None) -> bool:
        """Release the fast path's wait set, then shut down as rclpy's executor does."""
        self._release()
        return super().shutdown(timeout_sec)

    @staticmethod
    def _take_and_call(sub: Subscription) -> None:
        """Take one message of a ready subscription and run its callback (rclpy's way)."""
        with sub.handle:
            msg_info = sub.handle.take_message(sub.msg_type, sub.raw)
        if msg_info is None:
            return
        if sub._callback_type is Subscription.CallbackType.MessageOnly:
            sub.callback(msg_info[0])
        else:
            sub.callback(*msg_info)
