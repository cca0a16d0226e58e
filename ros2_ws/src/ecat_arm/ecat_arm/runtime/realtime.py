"""What a process does to run a 1 kHz cycle on wall clock: scheduling and the garbage collector.

An EtherCAT master's cyclic task runs at a real-time priority on a CPU of its own, and no
allocator or collector pause may land inside a cycle. :func:`enter` asks for the same, for the
thread that calls it (the one that spins the executor), and never requires it:

- ``SCHED_FIFO`` at ``priority`` (with ``SCHED_RESET_ON_FORK``: processes it starts get normal
  scheduling back), when the kernel permits (root, ``CAP_SYS_NICE`` or an ``rtprio`` limit);
- affinity to ``cpu``, when that CPU is one the process may use;
- Python's GIL switch interval shortened to ``switch_interval``: a thread that wakes for the
  cycle waits at most that long for another Python thread of the process (rclpy's, a user's) to
  give up the interpreter, instead of the default 5 ms;
- the garbage collector taken off allocation counts: :class:`IdleCollection` runs the same
  generational collections, but only when the executor is about to wait with nothing to do
  and no timer due within ``IdleCollection.margin``.

What was granted and what was refused is reported by :func:`scheduling` and by ``enter``'s
return value, never raised: a normal user on a normal kernel still gets a run, with the misses
it costs counted.
"""
from __future__ import annotations

import gc
import os
import sys
from collections.abc import Callable, Iterable

DEFAULT_SWITCH_INTERVAL = 0.0002  # s


def _policy_name(policy: int) -> str:
    for name in ('SCHED_FIFO', 'SCHED_RR', 'SCHED_BATCH', 'SCHED_IDLE', 'SCHED_OTHER'):
        if getattr(os, name, None) == policy:
            return name
    return f'policy {policy}'


def _cpu_list(cpus: Iterable[int]) -> str:
    return ','.join(str(c) for c in sorted(cpus))


def scheduling() -> str:
    """The calling thread's policy, priority and CPUs, e.g. ``SCHED_FIFO 80, CPUs 1``."""
    try:
        policy = os.sched_getscheduler(0) & ~getattr(os, 'SCHED_RESET_ON_FORK', 0)
        priority = os.sched_getparam(0).sched_priority
        cpus = os.sched_getaffinity(0)
    except (AttributeError, OSError):  # not Linux
        return 'unknown'
    name = _policy_name(policy)
    return (f'{name} {priority}' if priority else name) + f', CPUs {_cpu_list(cpus)}'


class IdleCollection:
    """The garbage collector's generational collections, run only when the spinning thread is
    idle (see module docstring). ``time_to_next_timer`` gives the wall time (s) until the next
    timer of the executor is due, or None."""

    margin = 0.0003     # s: no collection when a timer is due sooner
    hard_factor = 50    # collect anyway past this many times the threshold (no idle time)

    def __init__(self) -> None:
        self.thresholds = gc.get_threshold()
        self.collections = [0, 0, 0]
        self.forced = 0
        # What start-up left young (graph queries, first messages) would make the first
        # collection a long one: collected now, before cycle 0, and frozen with the rest.
        gc.collect()
        gc.freeze()
        gc.disable()

    def due(self) -> bool:
        return gc.get_count()[0] >= self.thresholds[0]

    def collect(self, time_to_next_timer: Callable[[], float | None]) -> None:
        """Collect the generations due, as the collector would, if the thread may."""
        counts = gc.get_count()
        if counts[0] < self.thresholds[0]:
            return
        if counts[0] < self.hard_factor * self.thresholds[0]:
            remaining = time_to_next_timer()
            if remaining is not None and remaining < self.margin:
                return
        else:
            self.forced += 1
        generation = 0
        if counts[1] >= self.thresholds[1]:
            generation = 2 if counts[2] >= self.thresholds[2] else 1
        gc.collect(generation)
        self.collections[generation] += 1

    def stop(self) -> None:
        gc.enable()


def enter(priority: int, cpu: int, switch_interval: float = DEFAULT_SWITCH_INTERVAL) -> str:
    """Ask for real-time scheduling of the calling thread (module docstring); returns one line
    saying what it got and what was refused."""
    notes = []
    if priority > 0:
        policy = os.SCHED_FIFO | getattr(os, 'SCHED_RESET_ON_FORK', 0)
        try:
            os.sched_setscheduler(0, policy, os.sched_param(priority))
        except (AttributeError, OSError) as exc:  # EPERM without the privilege
            notes.append(f'SCHED_FIFO {priority} refused ({getattr(exc, "strerror", exc)})')
    if cpu >= 0:
        try:
            allowed = os.sched_getaffinity(0)
            if cpu in allowed:
                os.sched_setaffinity(0, {cpu})
            else:
                notes.append(f'CPU {cpu} is not one of {_cpu_list(allowed)}')
        except (AttributeError, OSError) as exc:
            notes.append(f'affinity refused ({getattr(exc, "strerror", exc)})')
    sys.setswitchinterval(switch_interval)
    granted = scheduling()
    return granted + (f' ({"; ".join(notes)})' if notes else '')
