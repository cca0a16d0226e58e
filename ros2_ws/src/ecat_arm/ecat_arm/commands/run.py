"""``ecat-arm run EXPERIMENT``: run an experiment's graph and record it.

On a terminal a live line shows the simulated time of the duration, the real-time factor and the
time left (:class:`ProgressLine`); piped or redirected, the output stays the few lines that
say what ran and where its bag is. The nodes' own lines go to ``log.txt`` in the bag directory
(warnings and errors are shown as well, everything with ``--verbose``). A graph run ends with
what its pacing counted (:func:`pacing_lines`): the frames lock-step lost, or the deadlines
and commands a real-time run missed, and its state-to-command latency.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from collections import deque
from collections.abc import Callable
from pathlib import Path
from typing import TextIO

from ecat_arm.cli import UsageError
from ecat_arm_core.config import ConfigError


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument('experiment', help='a name under config/experiments/ or a YAML file')
    p.add_argument('--controller', help='controller of every servo: pd_adrc, adrc, dlr, tdc, pid')
    p.add_argument('--duration', type=float, help='simulated seconds (default: the experiment)')
    p.add_argument('--seed', type=int, help='random seed of the emulation')
    p.add_argument('--set', action='append', default=[], metavar='NODE.PARAM=VALUE',
                   help='override any parameter of any node (repeatable)')
    p.add_argument('--bag', help='bag directory (default: bags/<experiment>_<controller>_<time>)')
    how = p.add_mutually_exclusive_group()
    how.add_argument('--processes', action='store_true', help='one process per node')
    how.add_argument('--inprocess', action='store_true',
                     help='no ROS: the same plant and controllers in one loop (same bag)')
    p.add_argument('--realtime', action='store_true', help='wall-clock real time, not lock-step')
    p.add_argument('--verbose', '-v', action='store_true',
                   help='show every line the nodes log (they always go to log.txt in the bag)')
    add_foxglove_argument(p)
    add_executor_argument(p)


def add_foxglove_argument(p: argparse.ArgumentParser) -> None:
    from ecat_arm.live_server import DEFAULT_HOST, DEFAULT_PORT
    p.add_argument('--foxglove', nargs='?', const=f'{DEFAULT_HOST}:{DEFAULT_PORT}',
                   metavar='[HOST:]PORT',
                   help='serve a live view to Foxglove (default 127.0.0.1:8765)')


def foxglove_address(args: argparse.Namespace) -> tuple[str, int] | None:
    """The --foxglove address, checked free to listen on (UsageError: one line, exit 2)."""
    if args.foxglove is None:
        return None
    import socket

    from ecat_arm.live_server import parse_address
    try:
        host, port = parse_address(args.foxglove)
        with socket.create_server((host, port)):
            pass
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    except OSError as exc:
        raise UsageError(f'--foxglove {args.foxglove}: cannot listen there '
                         f'({exc.strerror or exc})') from None
    return host, port


def add_executor_argument(p: argparse.ArgumentParser) -> None:
    from ecat_arm.runtime.node_runtime import EXECUTORS
    p.add_argument('--executor', choices=EXECUTORS,
                   help='executor of the node processes (default: $ECAT_ARM_EXECUTOR or lean)')


def choose_executor(args: argparse.Namespace) -> str:
    """Export the executor choice to the node processes (returned); refuse a bad one."""
    from ecat_arm.runtime.node_runtime import executor_name
    if args.executor:
        os.environ['ECAT_ARM_EXECUTOR'] = args.executor
    try:
        return executor_name()
    except ValueError as exc:
        raise UsageError(str(exc)) from None


class ProgressLine:
    """One line, redrawn in place: ``t / duration s simulated, RTF x real time, ETA m:ss``.

    The real-time factor is measured over the last WINDOW s of wall time, so the ETA follows a
    run that slows down or speeds up. The line stays as it was when the duration was reached
    (the graph's teardown is no part of the run). :meth:`log` prints a line above it;
    :meth:`finish` ends it. A duration of 0 (run until stopped) shows no ETA."""

    WINDOW = 5.0

    def __init__(self, duration: float, stream: TextIO,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.duration = duration
        self.stream = stream
        self._clock = clock
        self._samples: deque[tuple[float, float]] = deque()  # (wall, simulated)
        self._rtf: float | None = None
        self._reached = False
        self._text = ''

    def update(self, t: float) -> None:
        if self._reached:
            return
        now = self._clock()
        if t <= 0.0:
            self._samples.clear()  # the graph is still starting: the window opens at cycle 0
        self._samples.append((now, t))
        while len(self._samples) > 2 and now - self._samples[1][0] >= self.WINDOW:
            self._samples.popleft()
        self._rtf = self.real_time_factor()
        self._reached = 0 < self.duration <= t
        self._text = self.render(t, self._rtf)
        self._draw()

    def real_time_factor(self) -> float | None:
        """Simulated per wall time over the window; None until the simulated time has moved."""
        (w0, t0), (w1, t1) = self._samples[0], self._samples[-1]
        if w1 <= w0 or t1 <= 0.0:
            return None
        return max(t1 - t0, 0.0) / (w1 - w0)

    def render(self, t: float, rtf: float | None) -> str:
        text = (f'{t:.1f} / {self.duration:.1f} s simulated' if self.duration > 0
                else f'{t:.1f} s simulated')
        if rtf is None:
            return text + (', starting' if t <= 0.0 else '')
        text += f', {rtf:.2f}x real time'
        if self.duration > 0:
            left = max(self.duration - t, 0.0)
            text += ', ETA ' + (_minutes(left / rtf) if rtf > 0 else '--:--')
        return text

    def log(self, line: str) -> None:
        self.stream.write('\r\x1b[K' + line + '\n')
        self._draw()

    def finish(self, t: float | None = None) -> None:
        """End the line; ``t``: the simulated time the run ended at, drawn if not yet shown."""
        if t is not None and self._text and not self._reached:
            self._text = self.render(t, self._rtf)
            self._draw()
        if self._text:
            self.stream.write('\n')
            self.stream.flush()
            self._text = ''

    def _draw(self) -> None:
        if self._text:
            self.stream.write('\r\x1b[K  ' + self._text)
        self.stream.flush()


def _share(count: int, total: int) -> str:
    return f'{count} of {total} ({100.0 * count / total:.1f} %)' if total else str(count)


def pacing_lines(stats: dict) -> list[str]:
    """The closing lines of a graph run from the hardware's statistics (its ``stats_file``)."""
    cycles = int(stats['cycles'])
    wall = float(stats['wall_s'])
    simulated = cycles * float(stats['cycle_time'])
    rate = f', {simulated / wall:.2f}x real time' if wall > 0 else ''
    if stats.get('mode') != 'realtime':
        lost = int(stats['lockstep_timeouts'])
        return [f'lock-step: {cycles} cycles in {wall:.1f} s{rate}; '
                + (f'{lost} frames lost (a command came later than lockstep_timeout)' if lost
                   else 'no frame lost')]
    frames = int(stats['frames'])
    misses = int(stats['deadline_misses'])
    missed = [int(m) for m in stats['missed_commands']]
    by_joint = [f'{name} {_share(m, frames)}'
                for name, m in zip(stats['joint_names'], missed, strict=True) if m]
    lines = [f'real time: {cycles} cycles in {wall:.1f} s; deadlines missed: '
             f'{_share(misses, frames + misses)}; scheduling: {stats["scheduling"]}',
             'commands missed (the drive applied an older one): '
             + ('; '.join(by_joint) if by_joint else 'none')]
    if stats.get('p50_us') is not None:
        lines.append(f'state to command: p50 {stats["p50_us"]:.0f} us, p99 '
                     f'{stats["p99_us"]:.0f} us, max {stats["max_us"]:.0f} us')
    return lines


def _minutes(seconds: float) -> str:
    m, s = divmod(int(round(seconds)), 60)
    return f'{m}:{s:02d}'


def run(args: argparse.Namespace) -> int:
    from ecat_arm.runtime.launcher import LOG_NAME, Supervisor, plan_run
    choose_executor(args)
    if args.inprocess and args.foxglove is not None:
        raise UsageError('--inprocess runs no ROS graph to watch; --foxglove needs one')
    live = foxglove_address(args)
    try:
        plan = plan_run(args.experiment, controller=args.controller, duration=args.duration,
                        seed=args.seed, sets=args.set, bag=args.bag, realtime=args.realtime,
                        foxglove=live)
    except ConfigError as exc:
        raise UsageError(str(exc)) from None
    if plan.params['hardware'].get('bus') == 'wire':
        from ecat_arm.ethernet import check_wire_permissions
        try:
            check_wire_permissions()
        except PermissionError as exc:
            raise UsageError(f'hardware.bus=wire: {exc}') from None
    exp = plan.experiment
    mode = 'in-process' if args.inprocess else ('one process per node' if args.processes
                                                 else 'composed')
    duration = float(plan.params['hardware']['duration'])
    print(f'ecat-arm run: {exp.name} ({mode}, {plan.params["hardware"]["mode"]}, '
          f'{duration} s' + (f', controller {plan.controller}' if plan.controller else '') + ')',
          flush=True)
    if args.inprocess and args.realtime:
        raise UsageError('--inprocess runs as fast as it can; it has no --realtime')
    line = ProgressLine(duration, sys.stdout) if sys.stdout.isatty() else None
    if args.inprocess:
        from ecat_arm.ethernet import WireError
        from ecat_arm.runtime.inprocess import run_inprocess
        try:
            code = run_inprocess(plan, on_progress=None if line is None else line.update)
        except WireError as exc:  # hardware.bus: wire could not come up
            print(f'ecat-arm run: {exc}', file=sys.stderr)
            code = 1
        if line is not None:
            line.finish(duration if code == 0 and duration > 0 else None)
    else:
        stats_dir = tempfile.TemporaryDirectory(prefix='ecat_arm_run_')
        hardware = plan.params['hardware']
        if not hardware.get('stats_file'):  # a user's own is kept
            hardware['stats_file'] = str(Path(stats_dir.name) / 'hardware_stats.json')
        stats_file = Path(str(hardware['stats_file']))
        supervisor = Supervisor(plan, processes=args.processes, verbose=args.verbose,
                                log=print if line is None else line.log,
                                progress=None if line is None else line.update)
        if supervisor.domain_chosen:
            print(f'ecat-arm run: graph on ROS_DOMAIN_ID={supervisor.env["ROS_DOMAIN_ID"]} '
                  '(export ROS_DOMAIN_ID to choose one)', flush=True)
        if live is not None:
            print(f'ecat-arm run: live view on ws://{live[0]}:{live[1]} (Foxglove: open '
                  'connection, Foxglove WebSocket; layout config/foxglove/ecat_arm.json)',
                  flush=True)
        supervisor.start()
        code = supervisor.wait()
        if line is not None:
            line.finish(duration if code == 0 and duration > 0 else None)
        if stats_file.exists():
            for text in pacing_lines(json.loads(stats_file.read_text())):
                print(text)
        stats_dir.cleanup()
    if plan.bag_dir is not None:
        print(f'bag: {plan.bag_dir}')
        if (plan.bag_dir / LOG_NAME).exists():
            print(f'node logs: {plan.bag_dir / LOG_NAME}')
    return code
