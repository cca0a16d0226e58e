"""``ecat-arm sweep EXPERIMENT --grid NODE.PARAM=V1,V2,... [--grid ...]``: a gain sweep.

Every point of the grid (the Cartesian product of the ``--grid`` options) is an in-process run
— the same plant and controller code as the graph, bit-identical data, no DDS — on Ray
(:mod:`ecat_arm.distributed`): a local instance by default (``--jobs`` CPUs, 127.0.0.1 only),
a cluster with ``--address`` or ``RAY_ADDRESS``. Every point runs on the experiment's own seed,
so points differ in their gains only.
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
from pathlib import Path

from ecat_arm.cli import UsageError


def add_arguments(p: argparse.ArgumentParser) -> None:
    from ecat_arm.commands.studies import add_study_arguments
    p.add_argument('experiment', help='a name under config/experiments/ or a YAML file')
    p.add_argument('--grid', action='append', required=True, metavar='NODE.PARAM=V1,V2,...',
                   help='values of one parameter (repeatable: the grid is their product)')
    p.add_argument('--objective', help='metric to minimise, e.g. step.ess_nm (default: by kind)')
    add_study_arguments(p, Path('reports/sweep'))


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


def run(args: argparse.Namespace) -> int:
    from ecat_arm.commands.studies import check_points, objective_and_metrics, prepare, run_study
    from ecat_arm.distributed import Point
    grid = parse_grid(args.grid)
    spec, probe, out = prepare(args)
    objective, metrics = objective_and_metrics(args, probe.experiment.kind)
    combos = itertools.product(*[[f'{n}={v}' for v in vals] for n, vals in grid])
    # Every point on the experiment's own seed (its noise and losses): points differ in their
    # gains only, and `ecat-arm run EXPERIMENT --set <the point>` makes a point again.
    seed = int(probe.params['hardware']['seed'])
    points = [Point(i, tuple(sets), seed) for i, sets in enumerate(combos)]
    check_points(points, spec)  # the whole grid is valid before anything runs
    names = [n for n, _ in grid]
    columns = ['key', 'point', 'seed', *names, *metrics, 'wall_s', 'error']
    results, _ran, failed = run_study(args, spec, points, out, columns, metrics, objective)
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
