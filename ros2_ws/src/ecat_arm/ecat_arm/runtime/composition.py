"""Composed graph: every node of a run in one process, on one executor (see
:func:`ecat_arm.runtime.node_runtime.make_executor`).

``python -m ecat_arm.runtime.composition PARAMS_FILE NODE...`` creates the nodes with the
parameters of
PARAMS_FILE (a ROS parameter file keyed by node name, as the launcher writes it), spins them
together and exits with the hardware's exit code once it has run its duration, or 0 on
SIGINT/SIGTERM after tearing every node down (the recorder last, so its bag is finalised).
A recorder that cannot write its bag (disk full) ends the run at once with exit code 1, as the
recorder's own process does with one process per node; so does a write error while the bag is
finalised.
"""
from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Any

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.parameter import Parameter
from rclpy.signals import SignalHandlerOptions

from ecat_arm.ethernet import WireError
from ecat_arm.runtime import graph
from ecat_arm.runtime.environment import apply_defaults
from ecat_arm.runtime.node_runtime import (
    StopRequest,
    make_executor,
    report_progress,
    spin_until_stopped,
)
from ecat_arm_core.config import ConfigError, load_param_file

DRAIN_TIME = 0.3


class _AnyDone:
    """Done when any of the futures is: what ``spin_until_stopped`` waits on."""

    def __init__(self, *futures: Any) -> None:
        self._futures = futures

    def done(self) -> bool:
        return any(f.done() for f in self._futures)


def _failed(node: Any) -> bool:
    """A node whose ``finished`` future says it failed (a recorder after a write error)."""
    finished = getattr(node, 'finished', None)
    return finished is not None and finished.done() and bool(finished.result())


def build(nodes: list[str], params: dict[str, dict[str, object]], context: Any) -> dict[str, Any]:
    """Create the nodes (the hardware last: it waits for the others), in ``context``.

    Every node but the hardware (which publishes /clock) runs on simulated time, through ONE
    time source: the first node's subscribes /clock, the others' clocks are attached to it —
    ten /clock subscriptions per cycle would cost more than the servos' control laws."""
    created: dict[str, Any] = {}
    clock_source = None
    for name in sorted(nodes, key=lambda n: n == 'hardware'):
        overrides = [Parameter(k, value=v) for k, v in params.get(name, {}).items()]
        if name != 'hardware' and clock_source is None:
            overrides.append(Parameter('use_sim_time', value=True))
        node = graph.create_node(name, context=context, parameter_overrides=overrides)
        if name != 'hardware':
            if clock_source is None:
                clock_source = node._time_source
            else:
                clock_source.attach_clock(node.get_clock())
        created[name] = node
    return created


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) < 2:
        print('usage: python -m ecat_arm.runtime.composition PARAMS_FILE NODE...', file=sys.stderr)
        return 2
    apply_defaults()
    stop = StopRequest()
    try:
        params = load_param_file(Path(argv[0]))
    except ConfigError as exc:
        print(f'error: {exc}', file=sys.stderr)
        return 2
    code = 0
    context = rclpy.Context()
    rclpy.init(context=context, signal_handler_options=SignalHandlerOptions.NO)  # see run_node
    created: dict[str, Any] = {}
    executor = None
    drained = False
    try:
        executor = make_executor(context)
        created = build(argv[1:], params, context)
        for node in created.values():
            executor.add_node(node)
        on_clock = [n for name, n in created.items() if name != 'hardware']
        if on_clock:
            report_progress(on_clock[0])
        hardware = created.get('hardware')
        recorder = created.get('recorder')
        spin_until_stopped(executor, stop, _AnyDone(*(
            n.finished for n in (hardware, recorder) if n is not None)))
        if recorder is not None and _failed(recorder):
            print('error: the recorder cannot write its bag: stopping the run', file=sys.stderr)
            code = 1
        elif hardware is not None and hardware.finished.done():
            code = int(hardware.finished.result() or 0)
            # Let the last cycle's messages reach the recorder before tearing down.
            drain(executor, DRAIN_TIME)
            drained = True
    except ValueError as exc:
        print(f'error: {exc}', file=sys.stderr)
        code = 2
    except WireError as exc:  # hardware.bus: wire could not come up
        print(f'error: {exc}', file=sys.stderr)
        code = 1
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        for name in sorted(created, key=lambda n: n == 'recorder'):
            node = created[name]
            if name == 'recorder' and not drained and executor is not None and context.ok():
                # Stopped early (Ctrl-C): the other nodes are gone, so nothing new is published;
                # what they published last is delivered to the recorder before its bag closes.
                drain(executor, DRAIN_TIME)
            close = getattr(node, 'close', None)
            if close is not None:
                close()
            if executor is not None:
                executor.remove_node(node)  # its callbacks get nothing more, not even a drain's
            node.destroy_node()
        if 'recorder' in created and created['recorder'].write_error is not None:
            code = max(code, 1)  # the bag is cut short: not a run that finished
        if executor is not None:
            executor.shutdown()
        stop.restore()
        if context.ok():
            rclpy.shutdown(context=context)
    return code


def drain(executor: Any, seconds: float) -> None:
    """Spin for ``seconds``: the messages in flight reach their readers."""
    until = time.monotonic() + seconds
    while time.monotonic() < until:
        try:
            executor.spin_once(0.01)
        except (KeyboardInterrupt, ExternalShutdownException):
            return


if __name__ == '__main__':
    sys.exit(main())
