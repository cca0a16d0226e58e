"""``ecat-arm robustness EXPERIMENT --samples N --vary TARGETS=DIST …``: a Monte-Carlo study.

N samples of the experiment, each with its draw of every ``--vary`` (plant, environment, loop:
:mod:`ecat_arm.analysis.robustness`), run in-process on Ray (:mod:`ecat_arm.distributed`: local
by default, ``--address`` for a cluster). Writes into ``--out``:

- ``results.csv``: one row per sample as it finishes (a re-run into the same directory runs only
  the samples it lacks);
- ``report.md``: the yield against the targets, every metric's spread and histogram
  (``hist_*.png``), and the worst sample with the ``ecat-arm run`` command that reproduces it;
- ``robustness.json``: the same numbers.

Exit 0 when every sample ran, 1 when one failed (its row holds the error), 2 for bad input.
"""
from __future__ import annotations

import argparse
import json
import math
import statistics
import time
from pathlib import Path
from typing import Any

from ecat_arm.cli import UsageError
from ecat_arm.commands.studies import add_study_arguments


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument('experiment', help='a name under config/experiments/ or a YAML file')
    p.add_argument('--samples', type=int, required=True, help='number of samples')
    p.add_argument('--vary', action='append', required=True, metavar='NODE.PARAM=DIST',
                   help='uniform:a:b, loguniform:a:b, normal:mu:sigma, choice:a,b,...; '
                        'factor:DIST scales the run\'s value; NODE.PARAM,NODE.PARAM=DIST '
                        'shares one draw (repeatable)')
    p.add_argument('--seed', type=int, default=0, help='seed of the draws (default 0)')
    p.add_argument('--target', action='append', default=[], metavar='METRIC<=VALUE',
                   help='what a sample must meet to count in the yield (repeatable; default: '
                        "PD-ADRC's targets of the bench for the experiment's kind)")
    p.add_argument('--objective', help='metric whose largest value is the worst case '
                                       '(default: by kind, as sweep)')
    add_study_arguments(p, None)  # default OUT: reports/robustness/<experiment>


def run(args: argparse.Namespace) -> int:
    from ecat_arm.analysis import robustness as study
    from ecat_arm.commands.studies import (
        check_points,
        draw_samples,
        objective_and_metrics,
        prepare,
        run_study,
    )
    from ecat_arm.distributed import Point, point_seed
    if args.samples < 1:
        raise UsageError('--samples must be at least 1')
    try:
        variations = [study.parse_variation(v) for v in args.vary]
        targets = [study.parse_target(t) for t in args.target]
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    varied = [t for v in variations for t in v.targets]
    if len(set(varied)) != len(varied):
        raise UsageError('--vary: a parameter is varied twice')
    spec, probe, out = prepare(args, default_out=Path('reports/robustness') / Path(
        args.experiment).stem)
    kind = probe.experiment.kind
    targets = targets or study.default_targets(kind)
    objective, metrics = objective_and_metrics(args, kind)
    for t in targets:
        if t.metric not in metrics:
            raise UsageError(f'--target {t}: {t.metric} is not a metric of a {kind} run '
                             f'({", ".join(metrics)})')
    samples = draw_samples(variations, args.seed, args.samples, probe.params)
    points = [Point(i, tuple(sets), point_seed(spec, sets, salt=[args.seed, i]))
              for i, sets in enumerate(samples)]
    check_points(points, spec)
    columns = ['key', 'point', 'seed', *varied, *metrics, 'wall_s', 'error']
    start = time.monotonic()
    results, ran, failed = run_study(args, spec, points, out, columns, metrics, objective)
    wall = time.monotonic() - start
    keys = {p.key(spec) for p in points}
    rows = [r for r in results.rows.values() if r['key'] in keys and not r.get('error')]
    errors = sum(1 for r in results.rows.values() if r['key'] in keys and r.get('error'))
    # A sample that failed (a plant that broke the run) misses the targets.
    summary = _summary(rows, metrics, targets, objective, study, errors)
    worst_row = study.worst(rows, objective)
    command = None if worst_row is None else study.reproduce_command(
        args.experiment, args.controller, args.duration, worst_row, args.set, varied)
    figures = study.histograms(rows, metrics, targets, out)
    document = {'experiment': args.experiment, 'controller': args.controller,
                'samples': args.samples, 'seed': args.seed, 'vary': args.vary,
                'fixed': args.set, 'targets': [str(t) for t in targets],
                'wall_s': wall, 'ran_now': ran, 'failed': errors,
                'yield': summary['yield'], 'metrics': summary['metrics'],
                'worst': None if worst_row is None else {
                    'objective': objective, 'row': dict(worst_row), 'command': command}}
    (out / 'robustness.json').write_text(json.dumps(document, indent=2, default=str))
    (out / 'report.md').write_text(_markdown(document, figures, rows))
    y = summary['yield']
    print(f'robustness: {len(rows)} of {args.samples} samples, yield '
          + ('—' if not math.isfinite(y) else f'{100 * y:.1f} %')
          + f' ({"; ".join(str(t) for t in targets) or "no targets"}), {wall:.0f} s')
    if worst_row is not None:
        print(f'worst ({objective} = {worst_row[objective] or "not computed"}): {command}')
    print(f'report: {out / "report.md"}')
    return 1 if failed or errors else 0


def _summary(rows: list[dict[str, str]], metrics: list[str], targets: list[Any],
             objective: str, study: Any, failed: int) -> dict[str, Any]:
    met = study.study_yield(rows, targets) * len(rows) if rows else 0.0
    share = met / (len(rows) + failed) if rows or failed else math.nan
    out: dict[str, Any] = {'yield': share if targets else math.nan, 'metrics': {}}
    for m in metrics:
        values = sorted(float(r[m]) for r in rows if r.get(m) and math.isfinite(float(r[m])))
        out['metrics'][m] = {
            'computed': len(values), 'min': values[0] if values else None,
            'median': statistics.median(values) if values else None,
            'p95': values[min(len(values) - 1, int(0.95 * len(values)))] if values else None,
            'max': values[-1] if values else None}
    return out


def _markdown(doc: dict[str, Any], figures: list[str], rows: list[dict[str, str]]) -> str:
    y = doc['yield']
    who = doc['controller'] or "the experiment's controller"
    lines = [f'# Robustness of {who} on `{doc["experiment"]}`', '',
             f'{len(rows)} of {doc["samples"]} samples (seed {doc["seed"]}); '
             f'{doc["wall_s"]:.0f} s of wall time for the {doc["ran_now"]} that this call ran '
             f'(the others were in the results already); {doc["failed"]} failed.', '',
             'Varied: ' + ', '.join(f'`{v}`' for v in doc['vary']) + '.',
             *([f'Fixed: {", ".join(f"`{s}`" for s in doc["fixed"])}.'] if doc['fixed']
               else []), '',
             '**Yield**: ' + ('—' if not math.isfinite(y) else f'{100 * y:.1f} %')
             + ' of the samples meet ' + (' and '.join(f'`{t}`' for t in doc['targets'])
                                           or 'no target') + '.', '',
             '| metric | computed | min | median | p95 | max |', '|---|---:|---:|---:|---:|---:|']
    for m, s in doc['metrics'].items():
        cells = ['—' if s[k] is None else f'{s[k]:.4g}' for k in ('min', 'median', 'p95', 'max')]
        lines.append(f'| `{m}` | {s["computed"]} | ' + ' | '.join(cells) + ' |')
    worst = doc['worst']
    if worst is not None:
        lines += ['', f'**Worst sample** (largest `{worst["objective"]}` = '
                      f'{worst["row"][worst["objective"]] or "not computed"}): sample '
                      f'{worst["row"]["point"]}, reproduced by', '', '```sh', worst['command'],
                  '```']
    lines += [''] + [f'![{f}]({f})' for f in figures]
    return '\n'.join(lines) + '\n'
