"""The bench loop: check the input, plan every experiment × controller case, run each one
(composed lock-step graph or in-process), print a progress line per run, write the outputs."""
from __future__ import annotations

import dataclasses
import math
import shutil
import signal
import tempfile
import threading
import time
from collections.abc import Sequence
from pathlib import Path

from ecat_arm.analysis import report as bag_report
from ecat_arm.analysis.bench.outputs import write_outputs
from ecat_arm.analysis.bench.results import (
    BENCH_CHOICES,
    BENCHES,
    DEFAULT_CONTROLLERS,
    VARIANTS,
    BenchCase,
    BenchResult,
    BenchRun,
    Log,
    headline,
)
from ecat_arm.runtime.launcher import LOG_NAME, RunPlan, Supervisor, plan_run
from ecat_arm_core.control.servo import CONTROLLERS

#: Files a previous bench leaves in a bag directory (what may be replaced): the bag and the
#: nodes' log of a composed run.
_BAG_FILES = ('metadata.yaml', '.mcap', LOG_NAME)
#: link_stiffness skips the first contact transient (the tool travelling onto the surface).
CONTACT_TRANSIENT_S = 0.5


# -- input --------------------------------------------------------------------------------------

def parse_benches(name: str) -> tuple[str, ...]:
    """``table1|harmonic|table2|all`` → the benches to run, in order."""
    if name == 'all':
        return tuple(BENCHES)
    if name not in BENCHES:
        raise ValueError(f'unknown bench {name!r} (choose from {", ".join(BENCH_CHOICES)})')
    return (name,)


def parse_controllers(text: str | None) -> tuple[str, ...]:
    """Comma-separated controller names (the servo's ``controller`` parameter values), in the
    table order of :data:`DEFAULT_CONTROLLERS` (other registered laws after them); None → the
    five of :data:`DEFAULT_CONTROLLERS`."""
    if text is None:
        return DEFAULT_CONTROLLERS
    names = [n.strip() for n in text.split(',')]
    if not text.strip() or any(not n for n in names):
        raise ValueError(f'--controllers {text!r}: expected names separated by commas')
    unknown = [n for n in names if n not in CONTROLLERS]
    if unknown:
        raise ValueError(f'unknown controller {unknown[0]!r} (known: {", ".join(CONTROLLERS)})')
    if len(set(names)) != len(names):
        raise ValueError(f'--controllers {text!r}: a controller is named twice')
    return tuple(sorted(names, key=_column))


def _column(controller: str) -> int:
    """Table position: the paper's order, then PID, then any other registered law."""
    if controller in DEFAULT_CONTROLLERS:
        return DEFAULT_CONTROLLERS.index(controller)
    return len(DEFAULT_CONTROLLERS) + list(CONTROLLERS).index(controller)


def plan_cases(benches: Sequence[str], controllers: Sequence[str], out: Path) -> list[BenchCase]:
    """Every bench's own cases, then its variants (for the controllers they run for)."""
    cases = [BenchCase(bench, experiment, key, controller,
                       out / 'bags' / f'{experiment}_{controller}')
             for bench in benches for experiment, key in BENCHES[bench]
             for controller in controllers]
    for bench in benches:
        for v in VARIANTS.get(bench, ()):
            for controller in controllers:
                if v.controllers is None or controller in v.controllers:
                    case = BenchCase(bench, v.experiment, v.key, controller, Path(), v.sets,
                                     variant=True)
                    cases.append(dataclasses.replace(case, bag_dir=out / 'bags' / case.name))
    return cases


def prepare_output(out: Path, cases: Sequence[BenchCase]) -> None:
    """Make ``out`` and check it is writable; a previous bench's bags of these runs are
    replaced, anything else in their place is refused (ValueError)."""
    if out.exists() and not out.is_dir():
        raise ValueError(f'--out {out}: exists and is not a directory')
    try:
        (out / 'bags').mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=out, prefix='.write-check'):
            pass
    except OSError as exc:
        raise ValueError(f'--out {out}: not writable ({exc.strerror or exc})') from None
    for case in cases:
        d = case.bag_dir
        if not d.exists():
            continue
        if not d.is_dir() or any(not f.name.endswith(_BAG_FILES) or not f.is_file()
                                 for f in d.iterdir()):
            raise ValueError(f'{d}: exists and is not a bag directory; not replacing it')
    for case in cases:
        if case.bag_dir.exists():
            shutil.rmtree(case.bag_dir)


# -- running ------------------------------------------------------------------------------------

def plan_case(case: BenchCase, duration: float | None) -> RunPlan:
    """The run's plan: the experiment's own configuration, the case's controller, and
    ``duration`` (s) when it shortens the experiment (ConfigError on bad config)."""
    from ecat_arm_core.config import load_experiment
    full = load_experiment(case.experiment).duration
    shortened = None if duration is None or duration >= full else duration
    return plan_run(case.experiment, controller=case.controller, duration=shortened,
                    sets=case.sets, bag=str(case.bag_dir))


class UncleanStop(Exception):
    """A Ctrl-C stopped the bench, and the graph it stopped did not end cleanly (a node died or
    did not end 0): the bench fails (exit 1), where a clean stop is exit 0."""


def run_case(case: BenchCase, plan: RunPlan, *, inprocess: bool, log: Log,
             verbose: bool = False) -> BenchRun:
    """Run one planned case and analyse its bag; a failure is recorded, not raised
    (KeyboardInterrupt is)."""
    joint = plan.experiment.joint or None
    run = BenchRun(case, 'in-process' if inprocess else 'composed',
                   float(plan.params['hardware']['duration']), 0.0,
                   params={node: dict(p) for node, p in plan.params.items()}, joint=joint)
    start = time.perf_counter()
    try:
        if inprocess:
            from ecat_arm.runtime.inprocess import simulate
            simulate(plan)
        elif _run_composed(plan, log, verbose) != 0:
            run.error = 'the composed graph failed (see its log above)'
    except (KeyboardInterrupt, SystemExit, UncleanStop):
        raise
    except Exception as exc:  # a crash of one run must not lose the others' results
        run.error = f'{type(exc).__name__}: {exc}'
    run.wall_s = time.perf_counter() - start
    if run.error is None:
        try:
            run.result = bag_report.analyse_bag(case.bag_dir)
            if joint and run.result.kind in bag_report.TORQUE_KINDS:
                run.link_stiffness = link_stiffness(case.bag_dir, joint)
        except ValueError as exc:
            run.error = f'cannot analyse the bag: {exc}'
    return run


def link_stiffness(bag: Path, joint: str) -> float | None:
    """Least-squares slope ``|dtau/dq|`` of the sensed torque over the link angle of
    ``joint`` (Nm/rad) after the first :data:`CONTACT_TRANSIENT_S` (all samples of a shorter
    record): the environment's stiffness as the joint sees it through the tool, the contact
    and the braked joints; None when the link does not move."""
    import numpy as np

    from ecat_arm.bag import BagReader
    states = BagReader(bag).series(bag_report.JOINT_STATES)
    j = states['names'].index(joint)
    t = states['t']
    keep = t >= t[0] + CONTACT_TRANSIENT_S
    if keep.sum() < 3:
        keep[:] = True
    q = states['position'][keep, j]
    tau = states['effort'][keep, j]
    if q.size < 3 or float(np.ptp(q)) <= 0.0:
        return None
    return abs(float(np.polyfit(q, tau, 1)[0]))


def _run_composed(plan: RunPlan, log: Log, verbose: bool) -> int:
    """Supervisor run; Ctrl-C stops the graph cleanly and then the whole bench."""
    supervisor = Supervisor(plan, processes=False, log=log, verbose=verbose)
    interrupted = []
    main_thread = threading.current_thread() is threading.main_thread()

    def on_sigint(signum: int, frame: object) -> None:
        interrupted.append(signum)
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGINT, on_sigint) if main_thread else None
    try:
        supervisor.start()
        code = supervisor.wait()
    finally:
        if main_thread:
            signal.signal(signal.SIGINT, previous)
    if interrupted:
        if code != 0:
            raise UncleanStop('stopped (Ctrl-C), but the graph did not stop cleanly (see its '
                              'log above)')
        raise KeyboardInterrupt
    return code


def run_bench(bench: str, controllers: str | None, out: Path | str, *, inprocess: bool = False,
              duration: float | None = None, log: Log = print,
              verbose: bool = False) -> BenchResult:
    """Check the input, run every case with progress lines, write the outputs
    (:func:`~ecat_arm.analysis.bench.outputs.write_outputs`). Bad input → ValueError before anything
    runs."""
    benches = parse_benches(bench)
    names = parse_controllers(controllers)
    if duration is not None and not (math.isfinite(duration) and duration > 0):
        raise ValueError(f'--duration must be a positive number of seconds, got {duration}')
    out = Path(out).absolute()
    cases = plan_cases(benches, names, out)
    prepare_output(out, cases)
    plans = [plan_case(c, duration) for c in cases]
    result = BenchResult(benches, names, inprocess, duration)
    mode = 'in-process' if inprocess else 'composed lock-step graph'
    log(f'ecat-arm bench: {len(cases)} runs ({", ".join(benches)} × {", ".join(names)}), '
        f'{mode}, output {out}')
    start = time.perf_counter()
    for n, (case, plan) in enumerate(zip(cases, plans), 1):
        log(f'[{n}/{len(cases)} | {_clock(time.perf_counter() - start)}] {_label(case)}: '
            f'{plan.params["hardware"]["duration"]} s simulated ...')
        run = run_case(case, plan, inprocess=inprocess, log=log, verbose=verbose)
        result.runs.append(run)
        log(f'[{n}/{len(cases)} | {_clock(time.perf_counter() - start)}] {_label(case)}: '
            f'{run.wall_s:.1f} s wall, {headline(run)}')
    result.wall_s = time.perf_counter() - start
    write_outputs(result, out)
    return result


def _label(case: BenchCase) -> str:
    return f'{case.experiment} × {case.controller}' + ''.join(f' --set {s}' for s in case.sets)


def _clock(seconds: float) -> str:
    return f'{int(seconds // 60):02d}:{int(seconds % 60):02d}'
