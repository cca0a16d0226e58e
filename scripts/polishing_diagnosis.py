"""Why ADRC and TDC lose the contact in polishing: the reported case re-run with one cause
removed at a time (docs/controllers.md, "Polishing: the diagnosis").

Each variant is the bench's polishing run (seed 1, the 5e3 N/m foam, the shipped gains) with one
change: no I/O delay, no torque sensor noise on the task joints, the wrist's friction cut to a
sixth, the wrist (joint 6) braked, a tool five times heavier (the impedance knowing it, with its
stated +10 %), or the law's slowest knobs (the point of its tuning grid that came closest to
keeping the contact on the tuning case). If a law keeps the contact once a cause is gone, that
cause is the one. The script also prints each task joint's spring mode with the link free,
``w_free = sqrt(Km (1/Dm + 1/Jl))`` (Jl: the link-side inertia about the joint, the diagonal of
the arm's mass matrix, tool included, at the start pose), against the mode with the link held,
``sqrt(Km/Dm)``, which is the model ``tau'' = (Km/Dm) u + f`` of both laws.

    PYTHONPATH=ros2_ws/src/ecat_arm_core:ros2_ws/src/ecat_arm \\
        python scripts/polishing_diagnosis.py --out docs/polishing_diagnosis.csv
"""
from __future__ import annotations

import argparse
import csv
import dataclasses
import sys
import tempfile
from multiprocessing import Pool
from pathlib import Path

from tune_gains import GRIDS, plant  # the tuning's own rule per law and plant knowledge

from ecat_arm.analysis.report import analyse_bag
from ecat_arm.runtime.inprocess import simulate
from ecat_arm.runtime.launcher import plan_run
from ecat_arm_core.actuator import ACTUATORS, spring_mode
from ecat_arm_core.calibration import STATED_ERRORS, hardware_tool, link_inertias, tool_body

TASK_JOINTS = ('joint2', 'joint4', 'joint6')
BRAKED = 'hardware.braked_joints=[joint1,joint3,joint5,joint7]'
WRIST = 'joint6'
#: variant -> the --set values that remove one cause
VARIANTS: dict[str, list[str]] = {
    'as reported': [],
    'no I/O delay': ['hardware.io_delay_cycles=0'],
    'no sensor noise': [f'hardware.{j}.sensor_noise=0.0' for j in TASK_JOINTS],
    'wrist friction / 6': [
        f'hardware.{WRIST}.static_friction={ACTUATORS[WRIST].static_friction / 6}',
        f'hardware.{WRIST}.coulomb_friction={ACTUATORS[WRIST].coulomb_friction / 6}'],
    'wrist braked': ['hardware.braked_joints=[joint1,joint3,joint5,joint6,joint7]'],
}
HEAVY_TOOL_KG = 1.5
#: Per law, its knobs (bandwidth, second knob) of docs/tuning_grid.csv that came closest to
#: keeping the contact on the polishing tuning case: ADRC's only point that kept it (8.4 N),
#: TDC's best (10.3 N).
SLOW_KNOBS = {'adrc': (0.01, 16.0), 'tdc': (0.01, 0.05)}
LAWS = {'adrc': (*VARIANTS, 'heavy tool', 'slowest knobs'),
        'tdc': (*VARIANTS, 'heavy tool', 'slowest knobs'),
        'pd_adrc': ('as reported', 'wrist braked'), 'dlr': ('as reported', 'wrist braked')}


def variant_sets(law: str, variant: str) -> list[str]:
    """The ``--set`` values of one variant for one law."""
    if variant == 'heavy tool':
        tool = dataclasses.replace(hardware_tool(), mass=HEAVY_TOOL_KG)
        mass, _, inertia = tool_body(tool)
        scale = 1.0 + STATED_ERRORS.tool_mass
        return [f'hardware.tool.mass={HEAVY_TOOL_KG}', f'impedance.tool_mass={mass * scale}',
                'impedance.tool_inertia=[' + ','.join(f'{i * scale}' for i in inertia) + ']']
    if variant == 'slowest knobs':
        rule, names = GRIDS[law][0], list(GRIDS[law][1])
        knobs = dict(zip(names, SLOW_KNOBS[law], strict=True))
        return [f'{joint}_torque_servo.{name}={value}' for joint in TASK_JOINTS
                for name, value in rule(plant(joint), **knobs).items()]
    return VARIANTS[variant]


def run(job: tuple[str, str]) -> dict[str, object]:
    law, variant = job
    with tempfile.TemporaryDirectory() as tmp:
        bag = Path(tmp) / 'run'
        plan = plan_run('polishing', controller=law, sets=variant_sets(law, variant), bag=str(bag))
        simulate(plan)
        pol = analyse_bag(bag).metrics['polishing']
    return {'law': law, 'variant': variant, 'fz_mean_n': pol['fz_mean_n'],
            'fz_max_n': pol['fz_max_n'], 'x_max_mm': pol['x_max_mm']}


def spring_modes() -> list[dict[str, object]]:
    """Per task joint: Dm, Jl at the start pose, and the spring mode held and free (rad/s)."""
    plan = plan_run('polishing')
    inertia = link_inertias(plan.params['hardware']['initial_positions'])
    out = []
    for joint in TASK_JOINTS:
        a = ACTUATORS[joint]
        jl = float(inertia[int(joint[-1]) - 1])
        out.append({'joint': joint, 'dm': a.rotor_inertia, 'jl': jl,
                    'held': spring_mode(a.stiffness, a.rotor_inertia),
                    'free': spring_mode(a.stiffness, a.rotor_inertia, jl)})
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--out', type=Path, default=Path('docs/polishing_diagnosis.csv'))
    ap.add_argument('--jobs', type=int, default=2)
    args = ap.parse_args(argv)
    if args.jobs < 1:
        print('polishing_diagnosis: --jobs must be at least 1', file=sys.stderr)
        return 2
    jobs = [(law, v) for law, variants in LAWS.items() for v in variants]
    with Pool(args.jobs) as pool:
        rows = pool.map(run, jobs)
    with args.out.open('w', newline='') as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    print('| law | variant | F_z mean error [N] | F_z max error [N] | x max error [mm] |')
    print('|---|---|---:|---:|---:|')
    for r in rows:
        print(f"| {r['law']} | {r['variant']} | {r['fz_mean_n']:.2f} | {r['fz_max_n']:.2f} | "
              f"{r['x_max_mm']:.1f} |")
    print()
    print('| joint | D_m kg·m² | J_l kg·m² | √(K_m/D_m) rad/s | √(K_m (1/D_m + 1/J_l)) rad/s |')
    print('|---|---:|---:|---:|---:|')
    for m in spring_modes():
        print(f"| {m['joint']} | {m['dm']:.2f} | {m['jl']:.4f} | {m['held']:.0f} | "
              f"{m['free']:.0f} |")
    return 0


if __name__ == '__main__':
    sys.exit(main())
