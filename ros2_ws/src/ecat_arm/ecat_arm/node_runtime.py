"""What every ecat_arm node process shares: QoS of the graph's topics and the ``main`` loop.

``run_node`` is the body of each node's ``main(args)``, as in demo_nodes_py: initialise rclpy
with the node's arguments, spin on the project's :class:`LeanExecutor` until the node says it is
finished (``node.finished``, a Future) or the process is stopped, and exit cleanly on Ctrl-C,
SIGTERM and external shutdown. A bad parameter or config found at start-up is one line on stderr
and exit code 2, never a traceback.
"""
from __future__ import annotations

import signal
import sys
from collections.abc import Callable
from typing import Any

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions

from ecat_arm.environment import apply_defaults
from ecat_arm.lean_executor import LeanExecutor

# Lossless in lock-step: reliable, deep enough that a slow reader never drops a cycle.
STATE_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                       reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.VOLATILE)


def _sigterm_as_interrupt(_signum: int, _frame: Any) -> None:
    raise KeyboardInterrupt


def run_node(factory: Callable[[], Any], args: list[str] | None = None) -> int:
    """Create the node, spin it, tear it down; returns the process exit code."""
    apply_defaults()
    signal.signal(signal.SIGTERM, _sigterm_as_interrupt)
    code = 0
    # Jazzy's rclpy.init is not a context manager yet (it is from Kilted on): try/finally.
    # rclpy's own SIGINT handler would shut the context down before close() runs (a recorder
    # could not finalise its bag, a publisher not wait for its acks): Ctrl-C is Python's
    # KeyboardInterrupt instead, SIGTERM the same, and the context goes down last.
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    try:
        try:
            node = factory()
        except ValueError as exc:
            print(f'error: {exc}', file=sys.stderr)
            return 2
        executor = LeanExecutor()
        executor.add_node(node)
        try:
            finished = getattr(node, 'finished', None)
            if finished is not None:
                executor.spin_until_future_complete(finished)
                code = int(finished.result() or 0) if finished.done() else 0
            else:
                executor.spin()
        except (KeyboardInterrupt, ExternalShutdownException):
            pass
        finally:
            close = getattr(node, 'close', None)
            if close is not None:
                close()
            executor.shutdown()
            node.destroy_node()
    except KeyboardInterrupt:
        pass
    finally:
        rclpy.try_shutdown()
    return code
