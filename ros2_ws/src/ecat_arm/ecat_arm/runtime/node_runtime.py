"""What every ecat_arm node process shares: the ``main`` loop (topics and QoS: ecat_arm.topics).

``run_node`` is the body of each node's ``main(args)``, as in demo_nodes_py: initialise rclpy
with the node's arguments, spin on the executor of :func:`make_executor` until the node says it is
finished (``node.finished``, a Future) or the process is stopped, and exit cleanly on Ctrl-C,
SIGTERM and external shutdown. A bad parameter or config found at start-up is one line on stderr
and exit code 2, never a traceback.

:func:`report_progress` feeds the launcher's progress line at no cost to the 1 kHz cycle.
"""
from __future__ import annotations

import gc
import os
import signal
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import rclpy
from rclpy.clock import Clock
from rclpy.clock_type import ClockType
from rclpy.duration import Duration
from rclpy.executors import Executor, ExternalShutdownException
from rclpy.signals import SignalHandlerOptions

from ecat_arm.ethernet import WireError
from ecat_arm.runtime.environment import DEFAULTS, PROGRESS_FILE, PROGRESS_PERIOD, apply_defaults
from ecat_arm.runtime.lean_executor import LeanExecutor


class StopRequest:
    """SIGINT/SIGTERM as a request: the handler only sets a flag, so a cycle in progress
    (a state half published, a command half handled) always completes; the spin loop sees
    the flag between callbacks and the node is torn down with a live context.

    The launcher starts its children with SIGINT blocked (``launcher._child_setup``): a stop
    it sent while this process was still starting is delivered here, as a request."""

    def __init__(self) -> None:
        self.requested = False
        self._previous = {s: signal.signal(s, self._handle) for s in (signal.SIGINT,
                                                                      signal.SIGTERM)}
        signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})

    def _handle(self, _signum: int, _frame: Any) -> None:
        if self.requested:  # a second Ctrl-C: stop now
            raise KeyboardInterrupt
        self.requested = True

    def restore(self) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)


EXECUTORS = ('events', 'lean')


def executor_name() -> str:
    """``ECAT_ARM_EXECUTOR`` (default ``lean``), checked: ValueError for an unknown one."""
    name = os.environ.get('ECAT_ARM_EXECUTOR', DEFAULTS['ECAT_ARM_EXECUTOR'])
    if name not in EXECUTORS:
        raise ValueError(f'ECAT_ARM_EXECUTOR={name!r}: use one of {", ".join(EXECUTORS)}')
    return name


def make_executor(context: Any = None) -> Executor:
    """The executor named by ``ECAT_ARM_EXECUTOR`` (default ``lean``).

    ``lean``: :class:`LeanExecutor`. ``events``: rclpy's experimental C++ EventsExecutor. It
    works on this graph when spun with ``spin_once(timeout)`` (its ``spin()`` would not return
    to Python for the SIGINT/SIGTERM flag) and without guard conditions (it refuses them; no
    node of the project uses one). Measured on a 2-core machine it is not the faster choice
    here: the full lock-step graph runs about 10 % slower composed, and in real-time mode its
    state-to-command latency is several times longer; only on a loaded machine did it come out
    ahead (README, Performance).
    """
    if executor_name() == 'events':
        from rclpy.experimental import EventsExecutor
        return EventsExecutor(context=context)
    return LeanExecutor(context=context)


def report_progress(node: Any) -> None:
    """When ``ECAT_ARM_PROGRESS_FILE`` is set, rewrite that file every PROGRESS_PERIOD (wall
    clock) with ``node``'s time in ns: simulated time for a node on ``/clock``."""
    path = os.environ.get(PROGRESS_FILE)
    if not path:
        return
    target = Path(path)
    staged = target.with_name(target.name + '.tmp')
    clock = node.get_clock()

    def write() -> None:
        try:
            staged.write_text(str(clock.now().nanoseconds))
            os.replace(staged, target)  # the reader never sees half a number
        except OSError:
            pass  # the launcher is gone or cleaning up: nobody reads it any more

    node.create_timer(PROGRESS_PERIOD, write, clock=Clock(clock_type=ClockType.STEADY_TIME))


def spin_until_stopped(executor: Executor, stop: StopRequest, finished: Any = None) -> None:
    """Spin until ``finished`` (a Future) is done, the stop is requested or ROS shuts down
    (``spin_once`` raises ExternalShutdownException then).

    What start-up allocated (nodes, models, the physics) lives until the end: frozen out of
    the garbage collector's reach, so its full collections stop walking it every few seconds
    in the middle of a 1 ms cycle."""
    gc.collect()
    gc.freeze()
    while not stop.requested and not (finished is not None and finished.done()):
        executor.spin_once(0.05)


ACK_TIMEOUT = 2.0  # s, for every publisher of a node together


def deliver_published(node: Any, timeout: float = ACK_TIMEOUT) -> None:
    """Wait until the readers have acknowledged what ``node`` published (at most ``timeout``
    for all its publishers together). A publisher destroyed with samples still unacknowledged
    drops them: a reader in another process, the recorder above all, would miss the end of the
    stream (the impedance node's last desired torques, what ``close()`` logged)."""
    deadline = time.monotonic() + timeout
    for pub in list(node.publishers):
        remaining = max(0.0, deadline - time.monotonic())
        try:
            pub.wait_for_all_acked(Duration(seconds=remaining))
        except Exception:  # rclpy's RCLError: the context is already shut down
            return


def run_node(factory: Callable[[], Any], args: list[str] | None = None) -> int:
    """Create the node, spin it, tear it down; returns the process exit code."""
    apply_defaults()
    stop = StopRequest()
    code = 0
    # Jazzy's rclpy.init is not a context manager yet (it is from Kilted on): try/finally.
    # rclpy's own signal handler would shut the context down before close() runs (a recorder
    # could not finalise its bag, a publisher not wait for its acks): StopRequest instead.
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    try:
        try:
            executor = make_executor()
            node = factory()
        except ValueError as exc:
            print(f'error: {exc}', file=sys.stderr)
            return 2
        except WireError as exc:  # hardware.bus: wire could not come up
            print(f'error: {exc}', file=sys.stderr)
            return 1
        executor.add_node(node)
        report_progress(node)
        try:
            finished = getattr(node, 'finished', None)
            spin_until_stopped(executor, stop, finished)
            if finished is not None and finished.done():
                code = int(finished.result() or 0)
        except (KeyboardInterrupt, ExternalShutdownException):
            pass
        finally:
            close = getattr(node, 'close', None)
            if close is not None:
                close()
            deliver_published(node)
            executor.shutdown()
            node.destroy_node()
    except KeyboardInterrupt:
        pass
    finally:
        stop.restore()
        rclpy.try_shutdown()
    return code
