"""``ecat-arm perf``: how fast the emulation runs, measured on this machine.

Runs the full graph of an experiment (default ``free_space``: hardware with physics, seven
PD-ADRC servos, the impedance node, the recorder) for a fixed number of cycles and reports

- ``rtf_lockstep_composed`` / ``rtf_lockstep_processes``: simulated time per wall time of the
  lock-step graph, composed and one process per node (measured by the hardware from its first
  to its last cycle, start-up excluded);
- ``rt_miss_per_10k``, ``rt_latency_p50_us``, ``rt_latency_p99_us``: the composed graph in
  real-time mode at 1/h — missed bus deadlines per 10,000 cycles and the delay from publishing a
  state to receiving each servo's command;
- ``rtf_inprocess``: the same experiment in the in-process runner (no DDS), with its bag.

Every number comes from a run made by this command; nothing is copied.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
from pathlib import Path

from ecat_arm.cli import UsageError
from ecat_arm.commands.run import add_executor_argument, choose_executor


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument('--cycles', type=int, default=5000, help='bus cycles per measurement')
    p.add_argument('--experiment', default='free_space', help='experiment whose graph to run')
    p.add_argument('--json', type=Path, help='write the results here')
    p.add_argument('--only', help='comma-separated subset: composed,processes,realtime,inprocess')
    add_executor_argument(p)


MODES = ('composed', 'processes', 'realtime', 'inprocess')


def _graph(plan, processes: bool) -> dict:
    from ecat_arm.runtime.launcher import Supervisor
    stats = Path(tempfile.mkdtemp(prefix='ecat_arm_perf_')) / 'stats.json'
    plan.params['hardware']['stats_file'] = str(stats)
    supervisor = Supervisor(plan, processes=processes, log=lambda line: print(line,
                                                                             file=sys.stderr))
    supervisor.start()
    code = supervisor.wait()
    if code != 0 or not stats.exists():
        raise RuntimeError(f'the graph run failed (exit code {code})')
    return json.loads(stats.read_text())


def _machine() -> dict[str, object]:
    model = ''
    try:
        for line in Path('/proc/cpuinfo').read_text().splitlines():
            if line.startswith('model name'):
                model = line.split(':', 1)[1].strip()
                break
    except OSError:
        pass
    return {'cpus': os.cpu_count(), 'cpu_model': model, 'python': platform.python_version(),
            'platform': platform.platform(), 'load_average_1min': os.getloadavg()[0]}


def run(args: argparse.Namespace) -> int:
    from ecat_arm.runtime.inprocess import simulate
    from ecat_arm.runtime.launcher import plan_run
    from ecat_arm_core.config import ConfigError
    if args.cycles < 100:
        raise UsageError('--cycles must be at least 100')
    executor = choose_executor(args)
    modes = MODES if not args.only else tuple(m.strip() for m in args.only.split(','))
    unknown = set(modes) - set(MODES)
    if unknown:
        raise UsageError(f'--only: unknown mode {sorted(unknown)[0]!r} ({", ".join(MODES)})')
    work = Path(tempfile.mkdtemp(prefix='ecat_arm_perf_'))

    def plan(name: str, realtime: bool = False):
        try:
            probe = plan_run(args.experiment, bag=str(work / f'{name}_probe'), realtime=realtime)
            h = float(probe.params['hardware']['cycle_time'])
            return plan_run(args.experiment, duration=args.cycles * h, bag=str(work / name),
                            realtime=realtime), h
        except ConfigError as exc:
            raise UsageError(str(exc)) from None

    results: dict[str, object] = {'experiment': args.experiment, 'cycles': args.cycles,
                                  'executor': executor,
                                  'machine': _machine()}
    for mode in modes:
        print(f'perf: {mode} ...', file=sys.stderr, flush=True)
        if mode == 'inprocess':
            p, h = plan('inprocess')
            r = simulate(p)
            results['rtf_inprocess'] = r.real_time_factor
        elif mode == 'realtime':
            p, h = plan('realtime', realtime=True)
            stats = _graph(p, processes=False)
            results['rt_miss_per_10k'] = stats['deadline_misses'] / stats['cycles'] * 1e4
            results['rt_latency_p50_us'] = stats['p50_us']
            results['rt_latency_p99_us'] = stats['p99_us']
        else:
            p, h = plan(mode)
            stats = _graph(p, processes=mode == 'processes')
            results[f'rtf_lockstep_{mode}'] = stats['cycles'] * h / stats['wall_s']
            results[f'lockstep_timeouts_{mode}'] = stats['lockstep_timeouts']
            results[f'recorder_hold_s_{mode}'] = stats['recorder_hold_s']
    for key, value in results.items():
        if key != 'machine':
            print(f'{key}: {value:.3g}' if isinstance(value, float) else f'{key}: {value}')
    if args.json:
        args.json.write_text(json.dumps(results, indent=2))
    return 0
