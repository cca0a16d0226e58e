"""``ecat-arm tune EXPERIMENT --search NODE.PARAM=DIST … --trials N``: gains searched by Optuna.

Each trial is a set of gains drawn by Optuna's TPE sampler (seeded by ``--seed``) from the
``--search`` distributions (``uniform:a:b``, ``loguniform:a:b``, ``choice:a,b,…``: the forms of
``robustness``). It is judged on a set of plants: ``--plants`` samples of the ``--vary``
distributions (:mod:`ecat_arm.analysis.robustness`; none: the experiment's own plant), the same
plants for every trial, each with the seed of its plant, so trials differ only in their gains.
A trial's value is the ``--aggregate`` (``mean`` or ``worst``) of ``--objective`` over its
plants (lower is better; a run whose metric could not be computed counts as infinitely bad).
Trials run ``--jobs`` at a time (asked together, told together), every point on Ray
(:mod:`ecat_arm.distributed`), each a row of ``OUT/results.csv`` as it finishes. The sampler
sees the same values in the same order on a re-run, so a re-run into the same ``OUT`` with the
same ``--jobs`` (the size of a batch) asks the same gains and runs only the points it lacks.
Writes ``OUT/tune.json`` (every trial, the best) and prints the best gains with the
``ecat-arm run`` command for the experiment's own plant.
"""
from __future__ import annotations

import argparse
import json
import math
import statistics
from pathlib import Path
from typing import Any

from ecat_arm.cli import UsageError


def add_arguments(p: argparse.ArgumentParser) -> None:
    from ecat_arm.commands.studies import add_study_arguments
    p.add_argument('experiment', help='a name under config/experiments/ or a YAML file')
    p.add_argument('--search', action='append', required=True, metavar='NODE.PARAM=DIST',
                   help='a gain and its range: uniform:a:b, loguniform:a:b, choice:a,b,... '
                        '(repeatable)')
    p.add_argument('--trials', type=int, required=True, help='number of trials')
    p.add_argument('--plants', type=int, default=0,
                   help='plants per trial, drawn from --vary (default 0: the experiment\'s)')
    p.add_argument('--vary', action='append', default=[], metavar='NODE.PARAM=DIST',
                   help='a plant parameter and its distribution, as for robustness')
    p.add_argument('--seed', type=int, default=0, help='seed of the sampler and the plants')
    p.add_argument('--objective', help='metric to minimise (default: by kind, as sweep)')
    p.add_argument('--aggregate', choices=('mean', 'worst'), default='mean',
                   help='of the objective over the plants (default mean)')
    add_study_arguments(p, Path('reports/tune'))


def _distribution(v: Any) -> Any:
    import optuna
    if v.factor:
        raise UsageError(f'--search {v.targets[0]}: factor: is for --vary only')
    if v.kind in ('uniform', 'loguniform'):
        low, high = v.args
        return optuna.distributions.FloatDistribution(low, high, log=v.kind == 'loguniform')
    if v.kind == 'choice':
        return optuna.distributions.CategoricalDistribution(list(v.choices))
    raise UsageError(f'--search {v.targets[0]}: {v.kind} is not a search range '
                     '(uniform, loguniform or choice)')


def run(args: argparse.Namespace) -> int:
    from ecat_arm.analysis import robustness as study
    from ecat_arm.commands.studies import (
        check_points,
        draw_samples,
        objective_and_metrics,
        open_results,
        prepare,
        progress_printer,
    )
    from ecat_arm.distributed import Engine, EngineError, Point, point_seed
    if args.trials < 1:
        raise UsageError('--trials must be at least 1')
    if args.plants < 0 or (args.plants > 0) != bool(args.vary):
        raise UsageError('--plants N needs --vary, and --vary needs --plants N')
    try:
        searched = [study.parse_variation(s) for s in args.search]
        varied = [study.parse_variation(v) for v in args.vary]
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    if any(len(v.targets) != 1 for v in searched):
        raise UsageError('--search: one NODE.PARAM per option')
    names = [v.targets[0] for v in searched]
    spaces = {v.targets[0]: _distribution(v) for v in searched}
    spec, probe, out = prepare(args)
    objective, metrics = objective_and_metrics(args, probe.experiment.kind)
    plants = draw_samples(varied, args.seed, args.plants, probe.params) or [[]]
    plant_seeds = [point_seed(spec, sets, salt=[args.seed, j]) for j, sets in enumerate(plants)]
    plant_names = [t for v in varied for t in v.targets]
    columns = ['key', 'point', 'seed', *names, *plant_names, *metrics, 'wall_s', 'error']

    import optuna
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    sampler = optuna.samplers.TPESampler(seed=args.seed)
    tuner = optuna.create_study(direction='minimize', sampler=sampler)
    results = open_results(out, columns)
    trials: list[dict[str, Any]] = []
    failed = 0
    try:
        with Engine(args.address, args.jobs) as engine:
            while len(trials) < args.trials:
                batch = [tuner.ask(spaces) for _ in range(min(args.jobs,
                                                                args.trials - len(trials)))]
                points: dict[int, list[Point]] = {}
                for trial in batch:
                    gains = [_override(n, trial.params[n]) for n in names]
                    points[trial.number] = [
                        Point(trial.number * len(plants) + j, (*gains, *plant), plant_seeds[j])
                        for j, plant in enumerate(plants)]
                todo = [p for ps in points.values() for p in ps]
                check_points(todo, spec)
                try:
                    _ran, bad = engine.run(spec, todo, results, metric_columns=metrics,
                                           bags_dir=out / 'bags' if args.keep_bags else None,
                                           progress=progress_printer(objective))
                except EngineError as exc:
                    raise UsageError(str(exc)) from None
                failed += bad
                for trial in batch:
                    rows = [results.rows[p.key(spec)] for p in points[trial.number]]
                    values = [_number(r.get(objective)) for r in rows]
                    values = [v if math.isfinite(v) else math.inf for v in values]
                    value = max(values) if args.aggregate == 'worst' else statistics.fmean(
                        values)
                    tuner.tell(trial, value)
                    trials.append({'trial': trial.number, **trial.params, 'value': value})
    finally:
        results.close()
    finite = [t for t in trials if math.isfinite(t['value'])]
    best = dict(min(finite, key=lambda t: t['value'])) if finite else None
    if best is not None:
        command = ['ecat-arm', 'run', args.experiment]
        if args.controller:
            command += ['--controller', args.controller]
        if args.duration is not None:
            command += ['--duration', f'{args.duration:g}']
        for s in [*args.set, *(_override(n, best[n]) for n in names)]:
            command += ['--set', s]
        best['command'] = ' '.join(command)
        print(f'best: trial {best["trial"]}, {args.aggregate} {objective} = '
              f'{best["value"]:.4g}: {best["command"]}')
    document = {'experiment': args.experiment, 'objective': objective,
                'aggregate': args.aggregate, 'plants': plants, 'search': args.search,
                'trials': trials, 'best': best}
    (out / 'tune.json').write_text(json.dumps(document, indent=2, default=str))
    print(f'tune: {out / "tune.json"}')
    return 1 if failed else 0


def _override(name: str, value: Any) -> str:
    """NODE.PARAM=VALUE as --set reads it: a float exactly, a choice as given."""
    return f'{name}={value!r}' if isinstance(value, float) else f'{name}={value}'


def _number(text: Any) -> float:
    try:
        return float(text)
    except (TypeError, ValueError):
        return math.nan
