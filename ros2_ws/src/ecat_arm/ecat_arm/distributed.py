"""Many in-process runs on Ray: the engine of ``ecat-arm sweep`` and ``ecat-arm robustness``.

- **Where.** With no address, :func:`run_points` starts a Ray instance on this machine for the
  call: it listens on 127.0.0.1 only, with no dashboard, and ``jobs`` CPUs. An address (or
  ``RAY_ADDRESS``) joins an existing cluster instead; its workers must have the same
  installation of the project (docs/design.md §9).
- **A point** is an experiment run with its own parameter overrides and its own seed, in a Ray
  worker process: :func:`run_point`, the in-process runner (:mod:`ecat_arm.runtime.inprocess`)
  and the bag analysis of ``ecat-arm report``. Its key is a hash of what defines the run
  (experiment, controller, duration, the shared overrides in order, a digest of the resolved
  parameters of config and experiment, the point's overrides, its seed), so running a point
  again is the same run: Ray retries the points of a worker that died (``max_retries``), and a
  re-run into the same output directory skips the keys the results file holds without an error
  (a failed point runs again; a line a killed writer left half-written is dropped).
- **Results** stream into one CSV file as points finish, one row per point (its key, index,
  seed, parameters, metrics, wall time, or its error), flushed and synced at once: a stopped or
  killed sweep loses no finished point.
- **Bags.** Each point's bag is analysed and then removed, unless the caller keeps them
  (``bags_dir``: one directory per key).
"""
from __future__ import annotations

import csv
import hashlib
import json
import math
import os
import shutil
import tempfile
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

#: The metrics a run of each experiment kind reports (ecat_arm.analysis.report), as columns.
METRIC_COLUMNS: dict[str, tuple[str, ...]] = {
    'torque_step': ('step.rise_time_ms', 'step.overshoot_pct', 'step.settling_time_ms',
                    'step.ess_nm', 'step.friction_reduction_pct', 'step.n_steps'),
    'harmonic': ('tracking.rms_nm', 'tracking.lag_ms'),
    'polishing': ('polishing.fz_max_n', 'polishing.fz_mean_n', 'polishing.x_max_mm',
                  'polishing.x_mean_mm', 'polishing.vx_max_mms', 'polishing.vx_mean_mms'),
    'free': (),
}
MAX_RETRIES = 3


@dataclass(frozen=True)
class RunSpec:
    """What every point of a study shares."""

    experiment: str              # a name under config/experiments/ or an absolute YAML path
    controller: str | None
    duration: float | None
    fixed: tuple[str, ...] = ()  # NODE.PARAM=VALUE for every point, in order
    context: str = ''            # digest of the resolved parameters (config and experiment)


@dataclass(frozen=True)
class Point:
    """One run: its index in the study, its overrides (NODE.PARAM=VALUE) and seed."""

    index: int
    sets: tuple[str, ...]
    seed: int

    def key(self, spec: RunSpec) -> str:
        return _digest([spec.experiment, spec.controller, spec.duration, list(spec.fixed),
                        spec.context, sorted(self.sets), self.seed])[:16]

    def values(self) -> dict[str, str]:
        return dict(s.split('=', 1) for s in self.sets)


def _digest(value: object) -> str:
    return hashlib.sha256(json.dumps(value, sort_keys=True).encode()).hexdigest()


def point_seed(spec: RunSpec, sets: Iterable[str], salt: object = None) -> int:
    """The seed of a point, from the point itself (its overrides, and ``salt``: a study's seed
    and sample number), so that running it again gives the same run."""
    return int(_digest([spec.experiment, spec.controller, spec.duration, list(spec.fixed),
                        sorted(sets), salt])[:8], 16) & 0x7FFFFFFF


def run_point(spec: RunSpec, point: Point, bag_dir: str | None) -> dict[str, Any]:
    """One point, in this process: plan, simulate in-process, analyse its bag (kept in
    ``bag_dir`` if given, else removed). Returns its metrics, wall time and real-time factor."""
    from ecat_arm.analysis.report import analyse_bag
    from ecat_arm.runtime.inprocess import simulate
    from ecat_arm.runtime.launcher import plan_run
    scratch = None
    if bag_dir is None:
        scratch = tempfile.mkdtemp(prefix='ecat_arm_point_')
        bag = str(Path(scratch) / 'bag')
    else:
        bag = bag_dir
        shutil.rmtree(bag, ignore_errors=True)  # a retried point starts its bag again
    try:
        plan = plan_run(spec.experiment, controller=spec.controller, duration=spec.duration,
                        seed=point.seed, sets=[*spec.fixed, *point.sets], bag=bag)
        result = simulate(plan)
        report = analyse_bag(bag)
    finally:
        if scratch is not None:
            shutil.rmtree(scratch, ignore_errors=True)
    return {'metrics': report.metrics, 'wall_s': result.wall_time,
            'real_time_factor': result.real_time_factor}


def metric(metrics: dict[str, dict[str, Any]], column: str) -> float:
    """``section.name`` of a run's metrics as a float (NaN when absent or not finite)."""
    section, _, name = column.partition('.')
    value = metrics.get(section, {}).get(name)
    if not isinstance(value, (int, float)) or isinstance(value, bool):
        return math.nan
    return float(value) if math.isfinite(value) else math.nan


class ResultsFile:
    """The study's rows in CSV, appended as points finish (see module docstring)."""

    def __init__(self, path: Path, columns: Sequence[str]) -> None:
        self.path = path
        self.columns = list(columns)
        self.rows: dict[str, dict[str, str]] = {}
        if path.exists() and path.stat().st_size:
            _cut_torn_line(path)
            with path.open(newline='') as f:
                reader = csv.DictReader(f)
                if reader.fieldnames != self.columns:
                    raise ValueError(f'{path} holds another study (columns '
                                     f'{reader.fieldnames}); use another output directory')
                # A later row of a key (a failed point run again) replaces the earlier one.
                self.rows = {r['key']: r for r in reader
                             if r.get('key') and None not in r.values()}
        else:
            path.parent.mkdir(parents=True, exist_ok=True)
            with path.open('w', newline='') as f:
                csv.writer(f).writerow(self.columns)
        self._file = path.open('a', newline='')
        self._writer = csv.DictWriter(self._file, fieldnames=self.columns)

    def done(self, key: str) -> bool:
        """The point ran without an error (a failed one runs again on a re-run)."""
        row = self.rows.get(key)
        return row is not None and not row.get('error')

    def append(self, row: dict[str, Any]) -> None:
        text = {c: _cell(row.get(c)) for c in self.columns}
        self._writer.writerow(text)
        self._file.flush()
        os.fsync(self._file.fileno())
        self.rows[text['key']] = text

    def close(self) -> None:
        self._file.close()


def _cut_torn_line(path: Path) -> None:
    """Drop a last row that a killed writer left without its newline: a row counts only once
    its line is whole."""
    data = path.read_bytes()
    if data and not data.endswith(b'\n'):
        with path.open('r+b') as f:
            f.truncate(data.rfind(b'\n') + 1)


def _cell(value: Any) -> str:
    if value is None:
        return ''
    if isinstance(value, float):
        return repr(value)
    return str(value)


Progress = Callable[[int, int, Point, dict[str, Any], float], None]


class Engine:
    """A Ray session for one or more batches of points (``with Engine(address, jobs) as e``):
    joined to the cluster at ``address`` (or RAY_ADDRESS), else a local instance of ``jobs``
    CPUs on 127.0.0.1 (:func:`_start_ray`)."""

    def __init__(self, address: str | None = None, jobs: int = 1) -> None:
        self._address, self._jobs = address, jobs
        self._ray: Any = None
        self._remote: Any = None

    def __enter__(self) -> Engine:
        return self

    def __exit__(self, *exc: object) -> None:
        if self._ray is not None:
            # A local instance ends with its workers; a cluster drops the points still
            # running when this driver leaves (a forced ray.cancel of them can crash Ray's
            # task manager).
            self._ray.shutdown()

    def run(self, spec: RunSpec, points: Sequence[Point], results: ResultsFile, *,
            metric_columns: Sequence[str], bags_dir: Path | None = None,
            progress: Progress | None = None) -> tuple[int, int]:
        """Run the points whose key ``results`` does not hold yet; returns (ran, failed).
        Ray starts with the first point to run."""
        todo = [p for p in points if not results.done(p.key(spec))]
        if not todo:
            return 0, 0
        if self._ray is None:
            self._ray = _start_ray(self._address, self._jobs)
            self._remote = self._ray.remote(max_retries=MAX_RETRIES,
                                            retry_exceptions=False)(run_point)
        ray = self._ray
        pending: dict[Any, Point] = {}
        ran = failed = 0
        start = time.monotonic()
        for p in todo:
            bag = None if bags_dir is None else str(bags_dir / p.key(spec))
            pending[self._remote.remote(spec, p, bag)] = p
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1)
            point = pending.pop(ready[0])
            row: dict[str, Any] = {'key': point.key(spec), 'point': point.index,
                                   'seed': point.seed, **point.values()}
            try:
                out = ray.get(ready[0])
            except Exception as exc:  # the point's own error (or its worker lost too often)
                failed += 1
                row['error'] = _one_line(exc)
            else:
                row.update({c: metric(out['metrics'], c) for c in metric_columns})
                row['wall_s'] = out['wall_s']
            ran += 1
            results.append(row)
            if progress is not None:
                progress(ran, len(todo), point, row, time.monotonic() - start)
        return ran, failed


def run_points(spec: RunSpec, points: Sequence[Point], results: ResultsFile, *,
               metric_columns: Sequence[str], address: str | None = None, jobs: int = 1,
               bags_dir: Path | None = None,
               progress: Progress | None = None) -> tuple[int, int]:
    """One batch of points in a session of its own (see :class:`Engine`)."""
    with Engine(address, jobs) as engine:
        return engine.run(spec, points, results, metric_columns=metric_columns,
                          bags_dir=bags_dir, progress=progress)


def _one_line(exc: BaseException) -> str:
    text = str(getattr(exc, 'cause', None) or exc).strip().splitlines()
    return (text[-1] if text else type(exc).__name__)[:300]


class EngineError(ValueError):
    """Ray could not be started or joined (one line: the address and Ray's reason)."""


def _start_ray(address: str | None, jobs: int) -> Any:
    """Ray, joined to the cluster at ``address`` (or RAY_ADDRESS), else with a local instance
    of ``jobs`` CPUs on 127.0.0.1 only. Ray resolves a node address of 127.0.0.1 to the
    machine's own and binds all interfaces, except where clusters are off (its switch for
    macOS and Windows, ``RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0``): then every process of the
    instance listens on 127.0.0.1. The switch must be set before Ray is imported; the local
    processes inherit it with the rest of the environment (ECAT_ARM_*)."""
    import logging
    address = address or os.environ.get('RAY_ADDRESS') or None
    if address is None:
        os.environ['RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER'] = '0'
    import ray
    if address is not None:
        _reachable(address)
        try:
            ray.init(address=address, log_to_driver=False, logging_level=logging.ERROR)
        except (ConnectionError, ValueError, RuntimeError) as exc:
            raise EngineError(f'Ray cluster {address}: {_one_line(exc)}') from None
    else:
        ray.init(num_cpus=jobs, include_dashboard=False, log_to_driver=False,
                 logging_level=logging.ERROR)
    return ray


def _reachable(address: str) -> None:
    """A HOST:PORT address must accept a connection within 5 s (Ray itself would retry it for
    minutes); other forms (``auto``, ``ray://…``) are Ray's to resolve."""
    import socket
    host, sep, port = address.rpartition(':')
    if not sep or not port.isdigit() or '/' in host:
        return
    try:
        with socket.create_connection((host.strip('[]'), int(port)), timeout=5.0):
            pass
    except OSError as exc:
        raise EngineError(f'Ray cluster {address}: {exc.strerror or exc}') from None


def eta_line(done: int, total: int, elapsed: float) -> str:
    """``[done/total] … ETA m:ss`` from the rate so far."""
    remaining = elapsed / done * (total - done) if done else math.nan
    eta = '?' if not math.isfinite(remaining) else \
        f'{int(remaining) // 60}:{int(remaining) % 60:02d}'
    return f'[{done}/{total}] {elapsed:.0f} s, ETA {eta}'
