"""Benchmarks of the Ray engine (ecat_arm.distributed), written as JSON::

    python scripts/sweep_bench.py --json docs/perf/sweep.json

- ``point_overhead_s``: the time each point takes beyond its in-process run itself (plan, bag
  writer, analysis, Ray's scheduling), from one worker running the points one after another:
  the median interval between two finished points less the median run;
- ``speedup_2_workers``: the same 20 points on two workers against one (time from the first
  submission to the last result, Ray's start-up excluded).

Points are ``torque_step_rigid`` runs of PD-ADRC over a grid of joint 4's ω_c.
"""
from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

GRID = [f'joint4_torque_servo.pd_adrc.wc={w}' for w in range(14, 34)]  # 20 points


def _measure(jobs: int, points: int) -> dict[str, object]:
    from ecat_arm.distributed import (
        METRIC_COLUMNS,
        Point,
        ResultsFile,
        RunSpec,
        point_seed,
        run_points,
    )
    spec = RunSpec('torque_step_rigid', 'pd_adrc', None)
    chosen = GRID[:points]
    todo = [Point(i, (s,), point_seed(spec, [s])) for i, s in enumerate(chosen)]
    finished: list[float] = []
    walls: list[float] = []

    def progress(_done, _total, _point, row, elapsed: float) -> None:
        finished.append(elapsed)
        walls.append(float(row['wall_s']))

    with tempfile.TemporaryDirectory() as work:
        metrics = list(METRIC_COLUMNS['torque_step'])
        results = ResultsFile(Path(work) / 'results.csv',
                              ['key', 'point', 'seed', 'joint4_torque_servo.pd_adrc.wc',
                               *metrics, 'wall_s', 'error'])
        start = time.monotonic()
        run_points(spec, todo, results, metric_columns=metrics, jobs=jobs, progress=progress)
        results.close()
    intervals = [b - a for a, b in zip(finished, finished[1:])]
    return {'jobs': jobs, 'points': points, 'total_s': time.monotonic() - start,
            'to_last_result_s': finished[-1], 'median_interval_s': statistics.median(intervals),
            'median_run_s': statistics.median(walls)}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--json', type=Path, help='write the results here')
    args = parser.parse_args(argv)
    one = _measure(1, 20)
    two = _measure(2, 20)
    out = {'one_worker': one, 'two_workers': two,
           'point_overhead_s': one['median_interval_s'] - one['median_run_s'],
           'speedup_2_workers': one['to_last_result_s'] / two['to_last_result_s']}
    text = json.dumps(out, indent=2)
    print(text)
    if args.json:
        args.json.write_text(text + '\n')
    return 0


if __name__ == '__main__':
    sys.exit(main())
