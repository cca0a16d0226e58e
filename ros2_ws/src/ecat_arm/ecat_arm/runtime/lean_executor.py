"""A single-threaded executor with less per-message machinery, for the 1 kHz lock-step graph.

rclpy's SingleThreadedExecutor builds a new wait set and wraps every callback in a Task for each
message; measured on a 2-core machine that machinery, not DDS, limits a 1-state/7-command
lock-step cycle to ~445 cycles/s. This executor keeps the same public interface (``add_node``,
``spin``, ``spin_once``, ``spin_until_future_complete``, ``shutdown``) and semantics for plain
(non-coroutine) callbacks, but

- waits on subscriptions, timers and guard conditions with one reused wait set and calls their
  callbacks directly, draining every queued message of a ready subscription;
- serves services and clients (parameter services) from a second wait set polled without
  blocking every ``slow_period`` seconds (a parameter change still lands within milliseconds,
  without 7 services per node on the 1 kHz path), and waitables (QoS event handlers: two per
  publisher and subscription) every ``event_period``;
- rebuilds its entity lists only when a node is added or removed or the executor is woken
  (rclpy wakes it whenever a node creates or destroys an entity).

Callbacks run in the calling thread, one at a time, in a fixed order for a given set of ready
entities; coroutine callbacks are not supported (none of the project's nodes uses them).
"""
from __future__ import annotations

import os
import threading
import time
from collections.abc import Callable
from contextlib import ExitStack
from typing import Any

from rclpy.exceptions import InvalidHandle
from rclpy.executors import Executor, ExternalShutdownException, ShutdownException
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.subscription import Subscription

from ecat_arm.runtime.intra_process import IntraProcessRouter
from ecat_arm.runtime.realtime import IdleCollection

WAIT_CHECK_PERIOD = 0.005  # s


def _run(coro_or_value: Any) -> None:
    """Drive a coroutine that never awaits a pending future (rclpy's waitables) to its end."""
    if hasattr(coro_or_value, 'send'):
        try:
            coro_or_value.send(None)
        except StopIteration:
            pass


class LeanExecutor(Executor):
    """Executor for many nodes in one process at a high message rate (see module docstring)."""

    def __init__(self, *, context: Any = None, slow_period: float = 0.05,
                 event_period: float = 0.5, intra_process: bool | None = None) -> None:
        super().__init__(context=context)
        if intra_process is None:
            intra_process = os.environ.get('ECAT_ARM_INTRA_PROCESS', '1') != '0'
        self._intra = IntraProcessRouter(self._mark_dirty) if intra_process else None
        self._slow_period = slow_period
        self._event_period = event_period
        self._next_slow = self._next_events = 0.0
        self._dirty = True
        self._fast_ws: Any = None
        self._slow_ws: Any = None
        # The handles waited on stay entered (in use) until the next rebuild or shutdown, so an
        # entity destroyed meanwhile (executor.shutdown() from another thread, a node torn
        # down) is freed only once no wait set refers to it.
        self._hold = ExitStack()
        self._release_lock = threading.Lock()  # shutdown() and the spinning thread both release
        self._in_wait = False
        self._sub_waits: list = []
        self._waited: list = []
        self._next_wait_check = 0.0
        self._full_poll = True
        #: In-memory delivery passes per spin_once at most, and the wall time (s) after which
        #: no further pass starts: in lock-step the chain never runs dry, and the wait set
        #: (what DDS, timers and services need) costs ~0.4 ms on the full graph.
        self.intra_passes = 1000
        self.intra_budget = 0.01
        #: Real-time mode: the garbage collector runs here, when idle (ecat_arm.runtime.realtime).
        self.idle_collection: IdleCollection | None = None

    # -- entity bookkeeping ---------------------------------------------------------------
    def _held(self, entities: list) -> list:
        kept = []
        for e in entities:
            try:
                self._hold.enter_context(e.handle)
                kept.append(e)
            except InvalidHandle:
                pass
        return kept

    def _rebuild(self) -> None:
        self._hold.close()
        self._hold = ExitStack()
        self._dirty = False
        nodes = self.get_nodes()
        self._subs = self._held([s for n in nodes for s in n.subscriptions])
        self._timers = self._held([t for n in nodes for t in n.timers])
        self._guards = self._held([g for n in nodes for g in n.guards]
                                  + [self._guard, self._sigint_gc])
        self._services = self._held([s for n in nodes for s in n.services])
        self._clients = self._held([c for n in nodes for c in n.clients])
        self._waitables = [w for n in nodes for w in n.waitables]
        # Per subscription what draining it needs, looked up once here: rclpy's properties
        # (handle, callback) cost more than the take itself at ~40 messages per cycle.
        self._drain_by_ptr = {
            s.handle.pointer: (s.handle.take_message, s.callback, s.msg_type, s.raw,
                               s._callback_type is not Subscription.CallbackType.MessageOnly)
            for s in self._subs}
        if self._intra is not None:
            self._intra.route(nodes, self._subs, self._drain_by_ptr)
            self._sub_waits = self._intra.wait_entries(self._subs)
            self._next_wait_check = 0.0
            self._full_poll = True
        self._timer_by_ptr = {t.handle.pointer: t for t in self._timers}
        self._srv_by_ptr = {s.handle.pointer: s for s in self._services}
        self._cli_by_ptr = {c.handle.pointer: c for c in self._clients}
        with self._context.handle:  # type: ignore[union-attr]
            self._fast_ws = _rclpy.WaitSet(len(self._subs), len(self._guards), len(self._timers),
                                           0, 0, 0, self._context.handle)
            n_events = sum(w.get_num_entities().num_events for w in self._waitables)
            n_subs = sum(w.get_num_entities().num_subscriptions for w in self._waitables)
            self._slow_ws = _rclpy.WaitSet(0, 0, 0, len(self._clients), len(self._services), 0,
                                           self._context.handle)
            self._event_ws = _rclpy.WaitSet(n_subs, 0, 0, 0, 0, n_events, self._context.handle)

    # -- spinning ---------------------------------------------------------------------------
    def spin_once(self, timeout_sec: float | None = None) -> None:
        """Wait up to ``timeout_sec`` (None: forever) for work and execute all that is ready."""
        if self._is_shutdown or not self._context.ok():
            self._release()
            raise ShutdownException() if self._is_shutdown else ExternalShutdownException()
        if self._fast_ws is None or self._dirty:
            self._rebuild()
        intra = self._intra
        if intra is not None:
            intra.spinning_in(threading.get_ident())
        now = time.monotonic()
        if now >= self._next_slow:
            self._next_slow = now + self._slow_period
            self._serve_slow()
            if now >= self._next_events:
                self._next_events = now + self._event_period
                self._serve_events()
        wait_ns = -1 if timeout_sec is None or timeout_sec < 0 else int(timeout_sec * 1e9)
        # Never block past the next slow poll, so services stay responsive.
        slow_ns = int((self._next_slow - now) * 1e9)
        wait_ns = slow_ns if wait_ns < 0 else min(wait_ns, slow_ns)
        if intra is not None and intra.pending:
            wait_ns = 0  # messages in memory: only look at what DDS has too
        elif self.idle_collection is not None and self.idle_collection.due():
            self.idle_collection.collect(self._time_to_next_timer)
        ws = self._fast_ws
        ws.clear_entities()
        if intra is None or self._full_poll:
            # Also the first poll after (re)building: what DDS brought before the routes
            # existed (a publish before the first spin) is taken, whatever the filter says.
            self._full_poll = False
            for s in self._subs:
                ws.add_subscription(s.handle)
        else:
            # Which subscriptions DDS can feed, looked at again every WAIT_CHECK_PERIOD (an
            # outside publisher's first message waits at most that long) or at once when a
            # local publish went through DDS.
            if intra.waits_changed or now >= self._next_wait_check:
                intra.waits_changed = False
                self._next_wait_check = now + WAIT_CHECK_PERIOD
                self._waited = list(intra.subscriptions_to_wait(self._sub_waits))
            for handle in self._waited:
                ws.add_subscription(handle)
        for g in self._guards:
            ws.add_guard_condition(g.handle)
        for t in self._timers:
            ws.add_timer(t.handle)
        self._in_wait = True
        try:
            ws.wait(max(wait_ns, 0))
        finally:
            self._in_wait = False
        if self._is_shutdown or not self._context.ok():
            self._release()
            raise ShutdownException() if self._is_shutdown else ExternalShutdownException()
        for ptr in ws.get_ready_entities('timer'):
            tmr = self._timer_by_ptr.get(ptr)
            if tmr is not None and tmr.handle.is_timer_ready():
                tmr.handle.call_timer()
                tmr.callback()
        drains = self._drain_by_ptr
        for ptr in ws.get_ready_entities('subscription'):
            entry = drains.get(ptr)
            if entry is not None:
                self._drain(*entry)
        ready_guards = ws.get_ready_entities('guard_condition')
        if ready_guards:
            if self._guard.handle.pointer in ready_guards:
                self._dirty = True  # woken: a node added, removed or changed its entities
            for g in self._guards:
                if g.handle.pointer in ready_guards and g.callback is not None:
                    g.callback()
        if intra is not None:
            # A chain of in-memory hand-offs (state → impedance → servos → command) in this
            # call, not one wait-set round per link; bounded, so timers and services still run.
            until = time.monotonic() + self.intra_budget
            for _ in range(self.intra_passes):
                intra.deliver()
                if not intra.pending or time.monotonic() > until:
                    break

    @property
    def intra_process(self) -> IntraProcessRouter | None:
        """The in-memory delivery of this executor (None when disabled)."""
        return self._intra

    def _time_to_next_timer(self) -> float | None:
        """Wall time (s) until the soonest timer is due; None without timers."""
        due = [t.handle.time_until_next_call() for t in self._timers]
        known = [ns for ns in due if ns is not None]
        return min(known) * 1e-9 if known else None

    def _mark_dirty(self) -> None:
        self._dirty = True

    @staticmethod
    def _drain(take: Callable[..., Any], callback: Callable[..., None], msg_type: Any,
               raw: bool, with_info: bool) -> None:
        while True:
            taken = take(msg_type, raw)
            if taken is None:
                return
            if with_info:
                callback(taken[0], taken[1])
            else:
                callback(taken[0])

    def _serve_slow(self) -> None:
        """Poll services and clients without blocking."""
        if not (self._services or self._clients):
            return
        ws = self._slow_ws
        ws.clear_entities()
        for s in self._services:
            ws.add_service(s.handle)
        for c in self._clients:
            ws.add_client(c.handle)
        ws.wait(0)
        for ptr in ws.get_ready_entities('service'):
            srv = self._srv_by_ptr.get(ptr)
            if srv is None:
                continue
            request, header = srv.handle.service_take_request(srv.srv_type.Request)
            if header is not None:
                response = srv.callback(request, srv.srv_type.Response())
                srv.send_response(response, header)
        for ptr in ws.get_ready_entities('client'):
            cli = self._cli_by_ptr.get(ptr)
            if cli is None:
                continue
            header, response = cli.handle.take_response(cli.srv_type.Response)
            if header is not None:
                try:
                    future = cli.get_pending_request(header.request_id.sequence_number)
                except KeyError:
                    continue
                # Completed with no executor attached: its done callbacks run here and now
                # (rclpy's removal of the pending request among them); attached, rclpy would
                # schedule them as tasks, which this executor does not run.
                future.set_result(response)

    def _serve_events(self) -> None:
        """Poll the waitables (QoS events such as incompatible-QoS warnings)."""
        if not self._waitables:
            return
        ws = self._event_ws
        ws.clear_entities()
        for w in self._waitables:
            w.add_to_wait_set(ws)
        ws.wait(0)
        for w in self._waitables:
            if w.is_ready(ws):
                _run(w.execute(w.take_data()))

    def spin_until_future_complete(self, future: Any, timeout_sec: float | None = None) -> None:
        deadline = None if timeout_sec is None else time.monotonic() + timeout_sec
        while self._context.ok() and not future.done():
            remaining = None if deadline is None else deadline - time.monotonic()
            if remaining is not None and remaining <= 0:
                return
            self.spin_once(remaining)

    def spin(self) -> None:
        try:
            while self._context.ok() and not self._is_shutdown:
                self.spin_once()
        except ShutdownException:
            pass

    def _release(self) -> None:
        with self._release_lock:
            if self._intra is not None:
                self._intra.unroute()
            self._hold.close()
            self._fast_ws = None
            self._dirty = True

    def shutdown(self, timeout_sec: float | None = None) -> bool:
        """Stop spinning and let go of every handle held for the wait sets.

        A handle held in use is not destroyed by ``destroy_node()``, only marked for
        destruction when released; unreleased, the node, its entities and the DDS participant
        outlive ``rclpy.shutdown()`` and are torn down, if at all, while the interpreter exits,
        where the middleware can hang the process. So the handles go here, whether or not a
        thread is spinning, and whether the nodes are destroyed before or after."""
        if self._in_wait:
            # Wake the spinning thread, which releases the handles before the entities go.
            self._is_shutdown = True
            self._guard.trigger()
            deadline = time.monotonic() + (1.0 if timeout_sec is None else timeout_sec)
            while self._in_wait and time.monotonic() < deadline:
                time.sleep(0.001)
        self._release()
        return super().shutdown(timeout_sec)

    def add_node(self, node: Node) -> bool:
        added = super().add_node(node)
        self._dirty = True
        return added

    def remove_node(self, node: Node) -> None:
        super().remove_node(node)
        self._dirty = True
