"""``ecat-arm bench table1|harmonic|table2|all``: the paper's experiments, one report.

Runs every experiment of the bench with every controller (same gains everywhere, only the
``controller`` parameter changes), one bag each under ``OUT/bags/<experiment>_<controller>/``,
and writes ``OUT/report.md`` (our numbers next to the paper's Table 1 / Table 2, the harmonic
results of Fig. 11, the issue's targets, the figures), ``OUT/table1.json``,
``OUT/harmonic.json``, ``OUT/table2.json`` and ``OUT/metrics.json``; see
:mod:`ecat_arm.analysis.bench`.
Exit codes: 0 the bench ran (a missed target is not a failure), 1 a run failed (named), 2 bad
input.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ecat_arm.cli import UsageError


def add_arguments(p: argparse.ArgumentParser) -> None:
    from ecat_arm.analysis.bench import BENCH_CHOICES, DEFAULT_CONTROLLERS
    p.add_argument('bench', metavar='BENCH', help=f'one of {", ".join(BENCH_CHOICES)}: '
                   'table1 = torque steps rigid + elastic (Table 1), harmonic = 0.1 and 1 Hz '
                   'sines (Fig. 11), table2 = polishing (Table 2)')
    p.add_argument('--controllers', metavar='A,B,...',
                   help=f'controllers to compare (default {",".join(DEFAULT_CONTROLLERS)})')
    p.add_argument('--out', type=Path, default=Path('reports') / 'bench',
                   help='output directory (default reports/bench)')
    p.add_argument('--inprocess', action='store_true',
                   help='run without ROS: the same plant and controllers, the same numbers, '
                        'faster')
    p.add_argument('--duration', type=float, metavar='S',
                   help='shorten every experiment to S simulated seconds (quick looks, tests)')
    p.add_argument('--verbose', action='store_true',
                   help='show every line the nodes of a graph run log (they always go to the '
                        'log.txt of its bag)')


def run(args: argparse.Namespace) -> int:
    from ecat_arm.analysis.bench import run_bench
    from ecat_arm.analysis.bench.planning import UncleanStop
    from ecat_arm_core.config import ConfigError
    try:
        result = run_bench(args.bench, args.controllers, args.out, inprocess=args.inprocess,
                           duration=args.duration, log=lambda line: print(line, flush=True),
                           verbose=args.verbose)
    except (ConfigError, ValueError) as exc:
        raise UsageError(str(exc)) from None
    except UncleanStop as exc:
        print(f'ecat-arm bench: {exc}', file=sys.stderr)
        return 1
    print(f'{Path(args.out) / "report.md"} ({result.wall_s:.0f} s)')
    if result.failed:
        for r in result.failed:
            print(f'ecat-arm bench: run {r.case.name} failed: {r.error}', file=sys.stderr)
        return 1
    return 0
