"""A segment of test slaves served on a veth pair in a network namespace of its own, for a
master (pysoem) on the other end.

The server runs in a child process: pysoem holds the GIL in most of its calls (config_map,
read_state, write_state, state_check, config_dc), so a server thread of the same interpreter
would never answer them. The test talks to the child over a pipe: ``stats()`` for its
counters, ``lose_next()`` to lose the next cycle frame. A server that died (an error of the
slaves' cycle propagates out of ``Segment.process``) fails the call instead of hanging it.
"""
from __future__ import annotations

import multiprocessing
import time
from collections.abc import Iterator
from contextlib import contextmanager
from multiprocessing.connection import Connection
from typing import Any

from wire_app import make_segment

from ecat_arm.ethernet import SegmentServer, entered_namespace, open_raw_socket, veth_namespace


def _serve(namespace: str, interface: str, control: Connection, watchdog_time: float) -> None:
    losses = [0]

    def lose_frame() -> bool:
        if losses[0]:
            losses[0] -= 1
            return True
        return False

    segment, apps = make_segment(watchdog_time=watchdog_time, lose_frame=lose_frame)
    with entered_namespace(namespace):
        sock = open_raw_socket(interface)
    server = SegmentServer(segment, sock, time.monotonic)
    control.send('ready')
    while True:
        server.serve_once(0.002)
        if not control.poll():
            continue
        command = control.recv()
        if command == 'stop':
            return
        if command == 'lose_next':
            losses[0] += 1
            control.send(None)
        elif command == 'stats':
            coe: dict[str, int] = {}
            for esc in segment.escs:
                for kind, count in esc.coe.counts.items():
                    coe[kind] = coe.get(kind, 0) + count
            control.send({
                'frames': server.frames, 'cycle_frames': server.cycle_frames,
                'lost_frames': server.lost_frames, 'malformed_frames': server.malformed_frames,
                'process_seconds': server.process_seconds,
                'max_process_seconds': server.max_process_seconds, 'coe': coe,
                'watchdog_trips': [esc.watchdog_trips for esc in segment.escs],
                'watchdog_intervals': [esc.last_watchdog_interval for esc in segment.escs],
                'states': [(int(esc.state), esc.error, esc.status_code) for esc in segment.escs],
                'cycles': [app.cycles for app in apps],
            })


class WireSegment:
    """The child process serving the segment, and its control pipe."""

    def __init__(self, namespace: str, master: str, segment: str,
                 watchdog_time: float) -> None:
        self.namespace, self.master = namespace, master
        self._control, child = multiprocessing.Pipe()
        self._process = multiprocessing.get_context('fork').Process(
            target=_serve, args=(namespace, segment, child, watchdog_time), daemon=True)
        self._process.start()
        child.close()  # the child's end lives in the child only: its exit ends the pipe
        if not self._control.poll(10) or self._control.recv() != 'ready':
            raise RuntimeError('the segment server did not start')

    def _ask(self, command: str) -> Any:
        self._control.send(command)
        if not self._control.poll(10):
            raise RuntimeError(f'the segment server did not answer {command!r}')
        return self._control.recv()  # EOFError if it died

    def stats(self) -> dict[str, Any]:
        result: dict[str, Any] = self._ask('stats')
        return result

    def lose_next(self) -> None:
        self._ask('lose_next')

    def stop(self) -> None:
        if self._process.is_alive():
            self._control.send('stop')
            self._process.join(5)
        if self._process.is_alive():
            self._process.kill()
            self._process.join()


@contextmanager
def wire_segment(watchdog_time: float = 0.1) -> Iterator[WireSegment]:
    """A served segment of 7 test slaves in a fresh namespace, removed afterwards."""
    with veth_namespace('ecwt') as (namespace, master, segment):
        wire = WireSegment(namespace, master, segment, watchdog_time)
        try:
            yield wire
        finally:
            wire.stop()
