"""``ecat-arm sweep EXPERIMENT --grid NODE.PARAM=V1,V2,... [--grid ...]``: a gain sweep.

Every point of the grid (the Cartesian product of the ``--grid`` options) runs in-process —
the same plant and controller code as the graph, bit-identical data, no DDS — with its own bag
under ``DIR/runs/<n>/``; the points run in parallel on ``--jobs`` processes (the standard
library's process pool). The metrics of each point come from its bag (the same analysis as
``ecat-arm report``). Writes ``DIR/sweep.csv`` and ``DIR/sweep.json`` (grid, one row per point)
and prints the best point for ``--objective`` (default: e_ss for torque steps, RMS error for
harmonic tracking, mean |F_z error| for polishing; lower is better).
"""
from __future__ import annotations

import argparse
import csv
import itertools
import json
import math
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Any

from ecat_arm.cli import UsageError

DEFAULT_OBJECTIVE = {'torque_step': 'step.ess_nm', 'harmonic': 'tracking.rms_nm',
                     'polishing': 'polishing.fz_mean_n'}


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument('experiment', help='a name under config/experiments/ or a YAML file')
    p.add_argument('--grid', action='append', required=True, metavar='NODE.PARAM=V1,V2,...',
                   help='values of one parameter (repeatable: the grid is their product)')
    p.add_argument('--set', action='append', default=[], metavar='NODE.PARAM=VALUE',
                   help='a fixed override for every point')
    p.add_argument('--controller', help='controller of every servo')
    p.add_argument('--duration', type=float, help='simulated seconds per point')
    p.add_argument('--jobs', type=int, default=os.cpu_count() or 1, help='parallel processes')
    p.add_argument('--out', type=Path, default=Path('reports/sweep'), help='output directory')
    p.add_argument('--objective', help='metric to minimise, e.g. step.ess_nm (default: by kind)')


def parse_grid(items: list[str]) -> list[tuple[str, list[str]]]:
    grid = []
    for item in items:
        target, sep, values = item.partition('=')
        if not sep or '.' not in target or not values:
            raise UsageError(f'--grid {item!r}: expected NODE.PARAM=V1,V2,...')
        grid.append((target, [v.strip() for v in values.split(',') if v.strip()]))
    names = [name for name, _ in grid]
    if len(set(names)) != len(names):
        raise UsageError('--grid: a parameter is given twice')
    return grid


def _point(args: tuple[str, list[str], str | None, float | None, str]) -> dict[str, Any]:
    """One grid point in a worker process: plan, simulate, analyse its bag."""
    experiment, sets, controller, duration, bag = args
    from ecat_arm.analysis.report import analyse_bag
    from ecat_arm.runtime.inprocess import simulate
    from ecat_arm.runtime.launcher import plan_run
    plan = plan_run(experiment, controller=controller, duration=duration, sets=sets, bag=bag)
    result = simulate(plan)
    report = analyse_bag(bag)
    return {'metrics': report.metrics, 'wall_s': result.wall_time,
            'real_time_factor': result.real_time_factor}


def _lookup(metrics: dict[str, dict[str, Any]], key: str) -> float:
    section, _, name = key.partition('.')
    value = metrics.get(section, {}).get(name)
    return float(value) if isinstance(value, (int, float)) and value is not None else math.nan


def run(args: argparse.Namespace) -> int:
    from ecat_arm.runtime.launcher import plan_run
    from ecat_arm_core.config import ConfigError
    grid = parse_grid(args.grid)
    if args.jobs < 1:
        raise UsageError('--jobs must be at least 1')
    try:  # validate the whole grid before anything runs
        probe = plan_run(args.experiment, controller=args.controller, duration=args.duration,
                         sets=args.set, bag=str(args.out / '_probe'))
        points = [list(p) for p in itertools.product(*[[f'{n}={v}' for v in vals]
                                                       for n, vals in grid])]
        for sets in points:
            plan_run(args.experiment, controller=args.controller, duration=args.duration,
                     sets=[*args.set, *sets], bag=str(args.out / '_probe'))
    except ConfigError as exc:
        raise UsageError(str(exc)) from None
    objective = args.objective or DEFAULT_OBJECTIVE.get(probe.experiment.kind)
    if objective is None:
        raise UsageError(f'experiment kind {probe.experiment.kind!r} has no default objective: '
                         'give --objective SECTION.METRIC')
    runs_dir = args.out / 'runs'
    if runs_dir.exists() and any(runs_dir.iterdir()):
        raise UsageError(f'{runs_dir} exists and is not empty')
    runs_dir.mkdir(parents=True, exist_ok=True)
    tasks = [(args.experiment, [*args.set, *sets], args.controller, args.duration,
              str(runs_dir / f'{i:04d}')) for i, sets in enumerate(points)]
    rows: list[dict[str, Any] | None] = [None] * len(tasks)
    failed = 0
    start = time.monotonic()
    with ProcessPoolExecutor(max_workers=min(args.jobs, len(tasks))) as pool:
        futures = {pool.submit(_point, task): i for i, task in enumerate(tasks)}
        for done, future in enumerate(as_completed(futures), 1):
            i = futures[future]
            values = dict(s.split('=', 1) for s in points[i])
            try:
                out = future.result()
            except Exception as exc:  # a point that fails is reported, the sweep goes on
                failed += 1
                print(f'[{done}/{len(tasks)}] {values}: failed: {exc}', file=sys.stderr)
                continue
            score = _lookup(out['metrics'], objective)
            rows[i] = {'point': i, 'bag': tasks[i][4], **values, objective: score,
                       'metrics': out['metrics'], 'wall_s': out['wall_s']}
            print(f'[{done}/{len(tasks)}] {values}: {objective} = {score:.4g} '
                  f'({time.monotonic() - start:.0f} s)', file=sys.stderr)
    finished = [r for r in rows if r is not None]
    ranked = sorted((r for r in finished if math.isfinite(r[objective])),
                    key=lambda r: r[objective])
    best = ranked[0] if ranked else None
    document = {'experiment': args.experiment, 'objective': objective,
                'grid': {n: v for n, v in grid}, 'fixed': args.set, 'runs': finished,
                'best': best}
    (args.out / 'sweep.json').write_text(json.dumps(document, indent=2, default=str))
    columns = ['point', *[n for n, _ in grid], objective, 'wall_s', 'bag']
    with (args.out / 'sweep.csv').open('w', newline='') as f:
        writer = csv.DictWriter(f, fieldnames=columns, extrasaction='ignore')
        writer.writeheader()
        writer.writerows(finished)
    if best is not None:
        chosen = ', '.join(f'{n}={best[n]}' for n, _ in grid)
        print(f'best: {chosen} ({objective} = {best[objective]:.4g})')
    print(f'sweep: {args.out / "sweep.csv"}')
    return 1 if failed else 0
