"""Regenerate the knob grids of ecat_arm_core.control.tuning from runs (docs/controllers.md).

Every law's two knobs are scanned on a tuning set disjoint from what the bench reports: joint 4's
5 <-> 25 Nm steps with seed 7 (the bench: 1) against a 2e6 N/m rigid and a 2e4 N/m elastic
environment (the bench: 1e6 and 5e3), under the hardware's default loop (one cycle of I/O
delay). Each point is scored by the one objective of the tuning module docstring. The contact
constraint is checked on a polishing tuning case (seed 7, a 2e4 N/m surface, the bench's is 5e3,
with the impedance's k_e estimate 10 % off as in the calibration defaults, joints 2, 4, 6 with
their own gains by the same formulas): per law, the points in order of J until one keeps the
contact (mean |F_z - f_zd| <= 10 N over the stroke, torques bounded); that point is chosen. The
CSV holds every run's metrics and the score (J = inf where the polishing check failed), and the
chosen point per law is printed with a note when it sits on an edge of its grid.

    PYTHONPATH=ros2_ws/src/ecat_arm_core:ros2_ws/src/ecat_arm \\
        python scripts/tune_gains.py --out docs/tuning_grid.csv [--laws pd_adrc,dlr] [--jobs 2]
    python scripts/tune_gains.py --tables docs/tuning_grid.csv   # the J tables of the docs
"""
from __future__ import annotations

import argparse
import csv
import itertools
import math
import sys
import tempfile
from collections.abc import Callable
from multiprocessing import Pool
from pathlib import Path

import numpy as np

from ecat_arm.analysis.report import analyse_bag
from ecat_arm.bag.reader import BagReader
from ecat_arm.runtime.inprocess import simulate
from ecat_arm.runtime.launcher import plan_run
from ecat_arm.topics import DESIRED_TORQUES, JOINT_STATES, motor_torque_command
from ecat_arm_core.actuator import ACTUATORS
from ecat_arm_core.control import tuning
from ecat_arm_core.parameters import Value

JOINT = 'joint4'
SEED = 7
DURATION = 4.5  # s: four steps
ENVIRONMENTS = {'rigid_2e6': ('torque_step_rigid', 2e6),
                'elastic_2e4': ('torque_step_elastic', 2e4)}
STEP = 20.0          # Nm, the steps' height
SEGMENT_MS = 1000.0  # a step that never settles counts its whole segment
RIPPLE_LIMIT = 0.05  # of tau_max
BOUND = 3 * 25.0     # Nm: a run whose torque leaves it is unstable
#: The polishing tuning case: the contact constraint of every law (tuning module docstring).
POLISHING = 'polishing_2e4'
POLISH_STIFFNESS = 2e4       # N/m, the surface (the bench's polishing: 5e3)
POLISH_KE_ERROR = 0.10       # the impedance's k_e estimate, as the calibration defaults
POLISH_DURATION = 12.0       # s: approach, settling and 7 s of the stroke
POLISH_JOINTS = ('joint2', 'joint4', 'joint6')
CONTACT_LIMIT = 10.0         # N: mean |F_z - f_zd| over the stroke (f_zd = -20 N)

Rule = Callable[..., dict[str, Value]]
#: law -> (rule, {knob: grid values})
GRIDS: dict[str, tuple[Rule, dict[str, tuple[float, ...]]]] = {
    'pd_adrc': (tuning.pd_adrc_gains, {'bandwidth': (0.02, 0.035, 0.05, 0.07, 0.09),
                                       'zeta': (0.7, 1.0, 1.4, 2.0)}),
    'adrc': (tuning.adrc_gains, {'bandwidth': (0.01, 0.02, 0.03, 0.05, 0.08),
                                 'observer_ratio': (4.0, 8.0, 16.0, 32.0, 64.0)}),
    'dlr': (tuning.dlr_gains, {'bandwidth': (0.1, 0.2, 0.3, 0.45, 0.6),
                               'damping': (0.5, 0.8, 1.2)}),
    'tdc': (tuning.tdc_gains, {'bandwidth': (0.01, 0.02, 0.03, 0.05, 0.08),
                               'inertia_fraction': (0.05, 0.15, 0.4, 0.8)}),
    'pid': (tuning.pid_gains, {'bandwidth': (0.05, 0.1, 0.2, 0.3, 0.45),
                               'integral_ratio': (0.01, 0.03, 0.1)}),
}


def plant(joint: str = JOINT) -> tuning.PlantKnowledge:
    a = ACTUATORS[joint]
    return tuning.PlantKnowledge(a.rotor_inertia, a.stiffness, a.tau_max, 1e-3)


def ripple(bag: Path, tau_max: float) -> float:
    """Largest over the steps of the motor command's std over the step's second half (a line
    removed), / tau_max."""
    reader = BagReader(bag)
    ref = reader.series(DESIRED_TORQUES)
    cmd = reader.series(motor_torque_command(JOINT))
    r = ref['effort'][:, ref['names'].index(JOINT)]
    edges = list(ref['t'][np.flatnonzero(np.diff(r)) + 1]) + [float(ref['t'][-1])]
    t, u = cmd['t'], cmd['effort'][:, 0]
    out = []
    for a, b in zip(edges[:-1], edges[1:]):
        keep = (t >= 0.5 * (a + b)) & (t < b)
        if keep.sum() > 10:
            fit = np.polyval(np.polyfit(t[keep], u[keep], 1), t[keep])
            out.append(float(np.std(u[keep] - fit)))
    return max(out) / tau_max if out else math.nan


def run_one(job: tuple[str, dict[str, float], str]) -> dict[str, object]:
    """One tuning run: law, its knobs, environment -> its metrics."""
    law, knobs, env = job
    gains = GRIDS[law][0](plant(), **knobs)
    experiment, stiffness = ENVIRONMENTS[env]
    sets = [f'hardware.environment.stiffness={stiffness}']
    sets += [f'{JOINT}_torque_servo.{k}={v}' for k, v in gains.items()]
    with tempfile.TemporaryDirectory() as tmp:
        bag = Path(tmp) / 'run'
        plan = plan_run(experiment, controller=law, duration=DURATION, seed=SEED, sets=sets,
                        bag=str(bag))
        simulate(plan)
        report = analyse_bag(bag)
        rip = ripple(bag, plant().tau_max)
    step = report.metrics['step']
    return {'law': law, **{f'knob.{k}': v for k, v in knobs.items()}, 'env': env,
            't_r_ms': step['rise_time_ms'], 'M_p_pct': step['overshoot_pct'],
            't_s_ms': step['settling_time_ms'], 'e_ss_nm': step['ess_nm'], 'ripple': rip,
            'bounded': bool(np.max(np.abs(report.signals['sensed'])) < BOUND)}


def run_polishing(job: tuple[str, dict[str, float]]) -> dict[str, object]:
    """The polishing check of one point: every task joint's gains by the law's formula from its
    own actuator data -> F_z errors (N) over the stroke and boundedness."""
    law, knobs = job
    sets = [f'hardware.environment.stiffness={POLISH_STIFFNESS}',
            f'impedance.surface.stiffness={POLISH_STIFFNESS * (1.0 + POLISH_KE_ERROR)}']
    for joint in POLISH_JOINTS:
        gains = GRIDS[law][0](plant(joint), **knobs)
        sets += [f'{joint}_torque_servo.{k}={v}' for k, v in gains.items()]
    with tempfile.TemporaryDirectory() as tmp:
        bag = Path(tmp) / 'run'
        plan = plan_run('polishing', controller=law, duration=POLISH_DURATION, seed=SEED,
                        sets=sets, bag=str(bag))
        simulate(plan)
        report = analyse_bag(bag)
        states = BagReader(bag).series(JOINT_STATES)
    pol = report.metrics['polishing']
    sensed = states['effort'][:, [states['names'].index(j) for j in POLISH_JOINTS]]
    limits = np.array([ACTUATORS[j].tau_max for j in POLISH_JOINTS])
    return {'law': law, **{f'knob.{k}': v for k, v in knobs.items()}, 'env': POLISHING,
            'fz_mean_n': pol['fz_mean_n'], 'fz_max_n': pol['fz_max_n'],
            'bounded': bool(np.all(np.abs(sensed) < limits))}


def contact_kept(row: dict[str, object]) -> bool:
    """The polishing constraint: bounded, and mean |F_z - f_zd| <= CONTACT_LIMIT."""
    fz = row.get('fz_mean_n')
    return bool(row['bounded']) and isinstance(fz, float) and fz <= CONTACT_LIMIT


def _parsed(row: dict[str, str]) -> dict[str, object]:
    """A CSV row back as run_one returned it."""
    out: dict[str, object] = {k: v for k, v in row.items() if v != '' and k != 'J'}
    for k in ('t_r_ms', 'M_p_pct', 't_s_ms', 'e_ss_nm', 'ripple', 'fz_mean_n', 'fz_max_n'):
        out[k] = float(row[k]) if row.get(k, '') != '' else None
    for k in out:
        if k.startswith('knob.'):
            out[k] = float(row[k])
    out['bounded'] = row['bounded'] == 'True'
    return out


def score(rows: list[dict[str, object]]) -> float:
    """J of the tuning module docstring over one point's environments (inf: infeasible)."""
    total = 0.0
    for row in rows:
        if row['env'] == POLISHING:
            if not contact_kept(row):
                return math.inf
            continue
        t_s, e_ss, m_p = row['t_s_ms'], row['e_ss_nm'], row['M_p_pct']
        if not row['bounded'] or e_ss is None or not float(row['ripple']) <= RIPPLE_LIMIT:
            return math.inf
        total += (SEGMENT_MS if t_s is None else float(t_s)) + 1000.0 * float(e_ss)
        total += 200.0 * max(0.0, (0.0 if m_p is None else float(m_p)) - 2.0)
    return total


def _cell(j: float, polishing: dict[str, str] | None) -> str:
    """One J table cell: J or ∞, and the polishing check's outcome where there was one."""
    text = '∞' if math.isinf(j) else f'{j:.0f}'
    if polishing is None:
        return text
    if math.isinf(j):
        return f'{text} ({float(polishing["fz_mean_n"]):.0f} N)'
    return f'{text} ✓ ({float(polishing["fz_mean_n"]):.1f} N)'


def tables(path: Path) -> str:
    """Markdown: per law, J over its two knobs (one row per first-knob value), from the CSV."""
    with path.open() as f:
        rows = list(csv.DictReader(f))
    out = []
    for law, (_rule, grid) in GRIDS.items():
        first, second = list(grid)
        cells = {(float(r[f'knob.{first}']), float(r[f'knob.{second}'])): float(r['J'])
                 for r in rows if r['law'] == law}
        checked = {(float(r[f'knob.{first}']), float(r[f'knob.{second}'])): r
                   for r in rows if r['law'] == law and r['env'] == POLISHING}
        if not cells:
            continue
        out.append(f'{law}: J (ms) by {first} (rows) and {second} (columns); ∞: unbounded, '
                   'over the ripple bound or contact lost in the polishing check (F_z mean '
                   'in brackets); ✓: kept the contact\n')
        out.append(f'| {first} \\ {second} | ' + ' | '.join(f'{v:g}' for v in grid[second])
                   + ' |')
        out.append('|---' * (len(grid[second]) + 1) + '|')
        for a in grid[first]:
            out.append(f'| {a:g} | ' + ' | '.join(
                _cell(cells.get((a, b), math.nan), checked.get((a, b))) for b in grid[second])
                + ' |')
        out.append('')
    return '\n'.join(out)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--out', type=Path, default=Path('docs/tuning_grid.csv'))
    ap.add_argument('--laws', default=','.join(GRIDS))
    ap.add_argument('--jobs', type=int, default=2)
    ap.add_argument('--tables', type=Path, help='print the J tables of this CSV and stop')
    ap.add_argument('--reuse', action='store_true',
                    help='keep the runs already in --out, run only the missing points')
    args = ap.parse_args(argv)
    if args.tables is not None:
        print(tables(args.tables))
        return 0
    laws = args.laws.split(',')
    points = [(law, dict(zip(GRIDS[law][1], values)))
              for law in laws for values in itertools.product(*GRIDS[law][1].values())]
    jobs = [(law, knobs, env) for law, knobs in points for env in ENVIRONMENTS]
    done: dict[tuple[object, ...], dict[str, object]] = {}
    if args.reuse and args.out.exists():
        with args.out.open() as f:
            for row in csv.DictReader(f):
                knobs = tuple(float(row[f'knob.{k}']) for k in GRIDS[row['law']][1])
                done[(row['law'], knobs, row['env'])] = _parsed(row)
    todo = [job for job in jobs if (job[0], tuple(job[1].values()), job[2]) not in done]
    with Pool(args.jobs) as pool:
        fresh = iter(pool.map(run_one, todo, chunksize=1))
    rows = [done.get((law, tuple(knobs.values()), env)) or next(fresh)
            for law, knobs, env in jobs]
    by_point: dict[tuple[str, tuple[float, ...]], list[dict[str, object]]] = {}
    for (law, knobs, _env), row in zip(jobs, rows):
        by_point.setdefault((law, tuple(knobs.values())), []).append(row)
    # The contact constraint, per law in order of J until a point keeps the contact (kept
    # rows of earlier runs count; a law's check stops at its first point that passes).
    for point, point_rows in by_point.items():
        kept = done.get((point[0], point[1], POLISHING))
        if kept is not None:
            point_rows.append(kept)
            rows.append(kept)
    def polished(point: tuple[str, tuple[float, ...]]) -> dict[str, object] | None:
        return next((r for r in by_point[point] if r['env'] == POLISHING), None)

    def next_check(law: str) -> tuple[str, tuple[float, ...]] | None:
        """The law's lowest-J point not yet checked, None once a checked point passed."""
        order = sorted((p for p in by_point if p[0] == law), key=lambda p: score(by_point[p]))
        for point in order:
            if math.isinf(score(by_point[point])):
                return None
            row = polished(point)
            if row is None:
                return point
            if contact_kept(row):
                return None
        return None

    with Pool(args.jobs) as pool:
        while batch := [p for p in map(next_check, laws) if p is not None]:
            checks = [(law, dict(zip(GRIDS[law][1], values))) for law, values in batch]
            for point, row in zip(batch, pool.map(run_polishing, checks, chunksize=1)):
                by_point[point].append(row)
                rows.append(row)
    for point_rows in by_point.values():
        j = score(point_rows)
        for row in point_rows:
            row['J'] = j
    knob_names = sorted({k for row in rows for k in row if k.startswith('knob.')})
    fields = ['law', *knob_names, 'env', 't_r_ms', 'M_p_pct', 't_s_ms', 'e_ss_nm', 'ripple',
              'fz_mean_n', 'fz_max_n', 'bounded', 'J']
    args.out.parent.mkdir(parents=True, exist_ok=True)
    with args.out.open('w', newline='') as f:
        writer = csv.DictWriter(f, fields, lineterminator='\n')
        writer.writeheader()
        for row in rows:
            writer.writerow({k: (f'{v:.6g}' if isinstance(v, float) else v)
                             for k, v in row.items()})
    for law in laws:
        grid = GRIDS[law][1]
        best = min((p for p in by_point if p[0] == law), key=lambda p: score(by_point[p]))
        edges = [name for name, value in zip(grid, best[1])
                 if value in (grid[name][0], grid[name][-1])]
        knobs = ', '.join(f'{k}={v:g}' for k, v in zip(grid, best[1]))
        note = f' (on the grid edge: {", ".join(edges)})' if edges else ''
        print(f'{law}: {knobs}: J = {score(by_point[best]):.0f}{note}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
