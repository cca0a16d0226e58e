"""``ecat-arm sweep EXPERIMENT --grid NODE.PARAM=V1,V2,... [--grid ...]``: a gain sweep.

Every point of the grid (the Cartesian product of the ``--grid`` options) is an in-process run
— the same plant and controller code as the graph, bit-identical data, no DDS — on Ray
(:mod:`ecat_arm.distributed`): a local instance by default (``--jobs`` CPUs, 127.0.0.1 only),
a cluster with ``--address`` or ``RAY_ADDRESS``. A point's seed comes from the point itself.
Rows stream into ``OUT/results.csv`` as points finish (parameters, seed, the metrics of the
point's bag: the analysis of ``ecat-arm report``); a re-run into the same ``OUT`` runs only the
points it lacks. ``OUT/sweep.json`` holds the grid and the best point for ``--objective``
(default: e_ss for torque steps, RMS error for harmonic tracking, mean |F_z error| for
polishing; lower is better), which is also printed. Bags are kept only with ``--keep-bags``
(``OUT/bags/<key>/``).
"""
from __future__ import annotations

import argparse
import itertools
import json
import math
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from ecat_arm.cli import UsageError

DEFAULT_OBJECTIVE = {'torque_step': 'step.ess_nm', 'harmonic': 'tracking.rms_nm',
                     'polishing': 'polishing.fz_mean_n'}


def add_arguments(p: argparse.ArgumentParser) -> None:
    from ecat_arm.commands.robustness import add_engine_arguments
    p.add_argument('experiment', help='a name under config/experiments/ or a YAML file')
    p.add_argument('--grid', action='append', required=True, metavar='NODE.PARAM=V1,V2,...',
                   help='values of one parameter (repeatable: the grid is their product)')
    p.add_argument('--set', action='append', default=[], metavar='NODE.PARAM=VALUE',
                   help='a fixed override for every point')
    p.add_argument('--controller', help='controller of every servo')
    p.add_argument('--duration', type=float, help='simulated seconds per point')
    p.add_argument('--out', type=Path, default=Path('reports/sweep'), help='output directory')
    p.add_argument('--objective', help='metric to minimise, e.g. step.ess_nm (default: by kind)')
    add_engine_arguments(p)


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


def prepare(args: argparse.Namespace, default_out: Path | None = None) -> tuple[Any, Any, Path]:
    """The study's shared run (its experiment as a path when it is a file, for workers on other
    machines with the same checkout), the plan of it for checks, and the output directory."""
    from ecat_arm.distributed import RunSpec
    from ecat_arm.runtime.launcher import plan_run
    from ecat_arm_core.config import ConfigError
    if args.jobs < 1:
        raise UsageError('--jobs must be at least 1')
    experiment = args.experiment
    if Path(experiment).is_file():
        experiment = str(Path(experiment).resolve())
    try:
        probe = plan_run(experiment, controller=args.controller, duration=args.duration,
                         sets=args.set, bag=None)
    except ConfigError as exc:
        raise UsageError(str(exc)) from None
    out = args.out if args.out is not None else default_out
    assert out is not None
    if out.exists() and not out.is_dir():
        raise UsageError(f'--out {out}: not a directory')
    spec = RunSpec(experiment, args.controller, args.duration, tuple(args.set))
    return spec, probe, out


def progress_printer(objective: str) -> Callable[..., None]:
    """One line per finished point on stderr: its values, objective or error, and the ETA."""
    from ecat_arm.distributed import eta_line

    def show(done: int, total: int, point: Any, row: dict[str, Any], elapsed: float) -> None:
        values = ', '.join(f'{k}={v}' for k, v in point.values().items())
        result = (f'failed: {row["error"]}' if row.get('error')
                  else f'{objective} = {row.get(objective, math.nan):.4g}')
        print(f'{eta_line(done, total, elapsed)}: {values or "point"} {point.index}: {result}',
              file=sys.stderr, flush=True)
    return show


def run(args: argparse.Namespace) -> int:
    from ecat_arm.commands.robustness import _check_points, run_study
    from ecat_arm.distributed import METRIC_COLUMNS, Point, point_seed
    grid = parse_grid(args.grid)
    spec, probe, out = prepare(args)
    kind = probe.experiment.kind
    objective = args.objective or DEFAULT_OBJECTIVE.get(kind)
    metrics = list(METRIC_COLUMNS[kind])
    if objective is None or objective not in metrics:
        raise UsageError(f'--objective: one of {", ".join(metrics) or "no metric"} '
                         f'(experiment kind {kind})')
    combos = itertools.product(*[[f'{n}={v}' for v in vals] for n, vals in grid])
    points = [Point(i, tuple(sets), point_seed(spec, sets)) for i, sets in enumerate(combos)]
    _check_points(points, spec)  # the whole grid is valid before anything runs
    names = [n for n, _ in grid]
    columns = ['key', 'point', 'seed', *names, *metrics, 'wall_s', 'error']
    results, _ran, failed = run_study(args, spec, points, out, columns, metrics,
                                      progress_printer(objective))
    keys = {p.key(spec): p for p in points}
    rows = sorted((r for r in results.rows.values() if r['key'] in keys),
                  key=lambda r: int(r['point']))
    scored = [r for r in rows if not r.get('error') and math.isfinite(float(r[objective]))]
    best = min(scored, key=lambda r: float(r[objective])) if scored else None
    document = {'experiment': args.experiment, 'objective': objective,
                'grid': {n: v for n, v in grid}, 'fixed': args.set, 'runs': rows,
                'best': best}
    (out / 'sweep.json').write_text(json.dumps(document, indent=2, default=str))
    if best is not None:
        chosen = ', '.join(f'{n}={best[n]}' for n in names)
        print(f'best: {chosen} ({objective} = {float(best[objective]):.4g})')
    print(f'sweep: {out / "results.csv"}')
    errors = sum(1 for r in rows if r.get('error'))
    return 1 if failed or errors else 0
