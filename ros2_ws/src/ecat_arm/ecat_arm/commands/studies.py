"""What ``sweep``, ``robustness`` and ``tune`` share: their common options, the study's shared
run and output directory, the objective, the checks made before anything runs, the results
file and the progress lines (the engine itself is :mod:`ecat_arm.distributed`)."""
from __future__ import annotations

import argparse
import hashlib
import json
import math
import os
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from ecat_arm.cli import UsageError

#: Lower is better: e_ss for torque steps, RMS error for harmonic tracking, mean |F_z error|
#: for polishing.
DEFAULT_OBJECTIVE = {'torque_step': 'step.ess_nm', 'harmonic': 'tracking.rms_nm',
                     'polishing': 'polishing.fz_mean_n'}


def add_study_arguments(p: argparse.ArgumentParser, default_out: Path | None) -> None:
    """The run every point shares, the output, and where the points run."""
    p.add_argument('--set', action='append', default=[], metavar='NODE.PARAM=VALUE',
                   help='a fixed override for every run')
    p.add_argument('--controller', help='controller of every servo')
    p.add_argument('--duration', type=float, help='simulated seconds per run')
    p.add_argument('--out', type=Path, default=default_out,
                   help='output directory' + (f' (default {default_out})' if default_out
                                              else ''))
    p.add_argument('--address', help='Ray cluster to run on (default: $RAY_ADDRESS, else a '
                                     'local instance on 127.0.0.1)')
    p.add_argument('--jobs', type=int, default=os.cpu_count() or 1,
                   help='CPUs of the local instance (default: all)')
    p.add_argument('--keep-bags', action='store_true', help='keep every run\'s bag in OUT/bags')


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
    if getattr(args, 'seed', 0) < 0:
        raise UsageError(f'--seed must be at least 0, got {args.seed}')
    out = args.out if args.out is not None else default_out
    assert out is not None
    if out.exists() and not out.is_dir():
        raise UsageError(f'--out {out}: not a directory')
    # What config/*.yaml and the experiment resolve to: a changed file makes new points.
    shared = {n: {k: v for k, v in p.items() if n != 'recorder'}
              for n, p in probe.params.items()}
    context = hashlib.sha256(json.dumps(shared, sort_keys=True, default=str).encode()
                             ).hexdigest()[:16]
    spec = RunSpec(experiment, args.controller, args.duration, tuple(args.set), context)
    return spec, probe, out.resolve()


def objective_and_metrics(args: argparse.Namespace, kind: str) -> tuple[str, list[str]]:
    """``--objective`` (default by kind) and the metrics of a run of that kind."""
    from ecat_arm.distributed import METRIC_COLUMNS
    metrics = list(METRIC_COLUMNS[kind])
    objective = args.objective or DEFAULT_OBJECTIVE.get(kind)
    if objective is None or objective not in metrics:
        raise UsageError(f'--objective: one of {", ".join(metrics) or "no metric"} '
                         f'(experiment kind {kind})')
    return objective, metrics


def draw_samples(variations: Sequence[Any], seed: int, count: int,
                 params: dict[str, dict[str, Any]]) -> list[list[str]]:
    """The overrides of samples 0 … count-1 (:func:`ecat_arm.analysis.robustness.sample`),
    a factor taken of each target's value in the run's resolved ``params``."""
    from ecat_arm.analysis.robustness import sample
    base = {}
    for v in variations:
        for target in v.targets:
            node, _, name = target.partition('.')
            value = params.get(node, {}).get(name)
            if v.factor and (isinstance(value, bool) or not isinstance(value, (int, float))):
                raise UsageError(f'--vary {target}: factor needs a number parameter '
                                 f'(it is {value!r})')
            base[target] = value
    return [sample(variations, seed, i, base) for i in range(count)]


def check_points(points: Sequence[Any], spec: Any) -> None:
    """Every point's overrides are valid before anything runs (exit 2 otherwise)."""
    from ecat_arm.runtime.launcher import plan_run
    from ecat_arm_core.config import ConfigError
    for p in points:
        try:
            plan_run(spec.experiment, controller=spec.controller, duration=spec.duration,
                     seed=p.seed, sets=[*spec.fixed, *p.sets], bag=None)
        except ConfigError as exc:
            raise UsageError(f'sample {p.index}: {exc}') from None


def open_results(out: Path, columns: list[str]) -> Any:
    """``OUT/results.csv`` with these columns, with the rows it holds (UsageError when it holds
    another study's)."""
    from ecat_arm.distributed import ResultsFile
    try:
        return ResultsFile(out / 'results.csv', columns)
    except ValueError as exc:
        raise UsageError(str(exc)) from None


def run_study(args: argparse.Namespace, spec: Any, points: list[Any], out: Path,
              columns: list[str], metrics: list[str], objective: str) -> tuple[Any, int, int]:
    """Run the points not in ``OUT/results.csv`` yet, in one Ray session; returns the results
    file (closed, its rows kept), and how many points ran and failed."""
    from ecat_arm.distributed import EngineError, run_points
    results = open_results(out, columns)
    try:
        ran, failed = run_points(spec, points, results, metric_columns=metrics,
                                 address=args.address, jobs=args.jobs,
                                 bags_dir=out / 'bags' if args.keep_bags else None,
                                 progress=progress_printer(objective))
    except EngineError as exc:
        raise UsageError(str(exc)) from None
    finally:
        results.close()
    return results, ran, failed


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
