"""Reports from recorded bags: metrics per run, comparison tables, figures like the paper's.

What a run is comes from the bag itself: the experiment definition the recorder stored (YAML
mapping, :meth:`ecat_arm.bag.BagReader.run_info`) and, as fallback, the resolved parameters
stored with it (``node: ros__parameters: {...}``). Fields read from the experiment:

==================  ==========================================================================
``name``            experiment name (required); runs of the same name are overlaid in figures
``kind``            ``torque_step`` | ``harmonic`` | ``polishing`` (required; others: listed,
                    no metrics)
``controller``      controller label (``pd_adrc``, ``dlr`` ...), default ``unknown``
``environment``     label (``rigid``, ``elastic`` ...), optional
``joint``           torque_step / harmonic: the joint name in the JointState messages (required)
``static_friction`` torque_step: F_s [Nm] for the friction reduction ``1 - e_ss/F_s``; else
                    ``hardware: <joint>.static_friction`` of the stored parameters; else none
``tail_fraction``   torque_step: part of each step averaged for e_ss (default 0.5)
``frequency``       harmonic: reference frequency [Hz]; lag searched within ±0.5/frequency
                    (default ±1 s)
``fz_desired``      polishing: f_zd [N]; else ``impedance: force.fz_desired`` of the parameters
``analysis_start``  s after the first sample from which metrics are taken (default: torque
                    kinds 0; polishing the start of the x stroke)
``analysis_end``    s after the first sample up to which metrics are taken (default: torque kinds
                    the end; polishing the end of the x stroke)
``velocity_window`` polishing: width of the velocity differentiator [s] (default 0.02)
==================  ==========================================================================

Signals: torque kinds compare ``/desired_joint_torques`` effort (tau_d, held from stamp to stamp)
with ``/joint_states`` effort (sensed tau) of ``joint``; polishing compares ``/ft_sensor/wrench``
force.z with f_zd, ``/impedance/pose`` x with ``/impedance/reference_pose`` x and their
velocities. Metrics: :mod:`ecat_arm_core.metrics`. Times are header stamps.
"""
from __future__ import annotations

import json
import math
import shutil
import tempfile
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

import ecat_arm_core.metrics as metrics
from ecat_arm.bag import BagReader
from ecat_arm.topics import DESIRED_TORQUES, JOINT_STATES, POSE, REFERENCE_POSE, WRENCH

TORQUE_KINDS = ('torque_step', 'harmonic')

Progress = Callable[[str, int, int], None]


@dataclass
class RunReport:
    """One analysed bag: identity, metrics (metrics.json sections) and signals for figures."""

    bag: str
    run: str
    experiment: dict[str, Any]
    complete: bool
    metrics: dict[str, dict[str, Any]] = field(default_factory=dict)
    signals: dict[str, np.ndarray] = field(default_factory=dict)

    @property
    def name(self) -> str:
        return str(self.experiment['name'])

    @property
    def kind(self) -> str:
        return str(self.experiment['kind'])

    @property
    def controller(self) -> str:
        return str(self.experiment.get('controller') or 'unknown')

    @property
    def label(self) -> str:
        env = self.experiment.get('environment')
        return f'{self.controller} ({env})' if env else self.controller


def _parameter(params: dict[str, Any], node: str, name: str) -> Any:
    section = params.get(node)
    if isinstance(section, dict):
        section = section.get('ros__parameters', section)
        if isinstance(section, dict):
            return section.get(name)
    return None


def _number(value: Any, what: str, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ValueError(f'{where}: experiment {what} must be a finite number, got {value!r}')
    return float(value)


def _joint_index(series: dict[str, Any], joint: str, topic: str, where: str) -> int:
    names = series['names']
    if joint not in names:
        raise ValueError(f'{where}: {topic} has no joint {joint!r} (joints: {names})')
    return names.index(joint)


def _window(t: np.ndarray, start: float | None, end: float | None, t0: float) -> np.ndarray:
    keep = np.ones(t.size, dtype=bool)
    if start is not None:
        keep &= t >= t0 + start
    if end is not None:
        keep &= t <= t0 + end
    return keep


def analyse_bag(path: Path | str, progress: Progress | None = None) -> RunReport:
    """Read one bag and compute the metrics its experiment kind calls for (ValueError on any
    problem, naming the bag)."""
    path = Path(path)
    reader = BagReader(path, progress=None if progress is None else
                       (lambda done, total: progress(path.name, done, total)))
    where = str(path)
    info = reader.run_info()
    exp = dict(info.experiment)
    if not exp:
        raise ValueError(f'{where}: no experiment definition stored in the bag (record with the '
                         "recorder's experiment parameter)")
    for key in ('name', 'kind'):
        if not exp.get(key):
            raise ValueError(f'{where}: stored experiment has no {key!r}')
    run = RunReport(bag=where, run=info.run, experiment=exp, complete=reader.complete)
    kind = str(exp['kind'])
    start = exp.get('analysis_start')
    end = exp.get('analysis_end')
    start = None if start is None else _number(start, 'analysis_start', where)
    end = None if end is None else _number(end, 'analysis_end', where)
    if kind in TORQUE_KINDS:
        _analyse_torque(reader, run, info.run_parameters, start, end, where)
    elif kind == 'polishing':
        _analyse_polishing(reader, run, info.run_parameters, start, end, where)
    return run


def _analyse_torque(reader: BagReader, run: RunReport, params: dict[str, Any],
                    start: float | None, end: float | None, where: str) -> None:
    exp = run.experiment
    joint = exp.get('joint')
    if not isinstance(joint, str) or not joint:
        raise ValueError(f'{where}: {run.kind} experiment needs the joint name (field joint)')
    ref = reader.series(DESIRED_TORQUES)
    sensed = reader.series(JOINT_STATES)
    j_ref = _joint_index(ref, joint, DESIRED_TORQUES, where)
    j_sensed = _joint_index(sensed, joint, JOINT_STATES, where)
    t = sensed['t']
    y = sensed['effort'][:, j_sensed]
    keep = _window(t, start, end, float(t[0])) & (t >= ref['t'][0])
    t, y = t[keep], y[keep]
    if t.size < 3:
        raise ValueError(f'{where}: fewer than 3 torque samples inside the analysis window')
    r_col = ref['effort'][:, j_ref]
    valid = np.isfinite(r_col)
    r = metrics.hold_at(ref['t'][valid], r_col[valid], t)
    if not np.all(np.isfinite(y)):
        raise ValueError(f'{where}: {JOINT_STATES} effort of {joint} has empty samples')
    run.signals = {'t': t - t[0], 'reference': r, 'sensed': y}
    try:
        if run.kind == 'torque_step':
            friction = exp.get('static_friction')
            if friction is None:
                friction = _parameter(params, 'hardware', f'{joint}.static_friction')
            friction = None if friction is None else _number(friction, 'static_friction', where)
            tail = _number(exp.get('tail_fraction', metrics.TAIL_FRACTION), 'tail_fraction', where)
            m = metrics.step_metrics(t, y, r, static_friction=friction, tail_fraction=tail)
            run.metrics['step'] = {
                'rise_time_ms': _ms(m.rise_time), 'overshoot_pct': _finite(m.overshoot_pct),
                'settling_time_ms': _ms(m.settling_time), 'ess_nm': _finite(m.ess),
                'friction_reduction_pct': _finite(m.friction_reduction_pct),
                'n_steps': len(m.steps)}
            # Noise-robust forms beside the per-step means (the targets stay on those).
            e = metrics.ensemble_step_metrics(t, y, r, static_friction=friction,
                                              tail_fraction=tail)
            w = metrics.worst_step(m)
            for key, v in (('step_ensemble', e), ('step_worst', w)):
                run.metrics[key] = {
                    'rise_time_ms': _ms(v.rise_time), 'overshoot_pct': _finite(v.overshoot_pct),
                    'settling_time_ms': _ms(v.settling_time), 'ess_nm': _finite(v.ess)}
            run.metrics['step_ensemble']['n_kinds'] = len(e.steps)
        else:
            frequency = exp.get('frequency')
            max_lag = 1.0 if frequency is None else 0.5 / _number(frequency, 'frequency', where)
            m2 = metrics.tracking_metrics(t, y, r, max_lag=max_lag)
            run.metrics['tracking'] = {'rms_nm': _finite(m2.rms), 'lag_ms': _ms(m2.lag)}
    except ValueError as exc:
        raise ValueError(f'{where}: {exc}') from None


def _analyse_polishing(reader: BagReader, run: RunReport, params: dict[str, Any],
                       start: float | None, end: float | None, where: str) -> None:
    exp = run.experiment
    desired = exp.get('fz_desired')
    if desired is None:
        desired = _parameter(params, 'impedance', 'force.fz_desired')
    if desired is None:
        raise ValueError(f'{where}: polishing experiment needs fz_desired (f_zd, N)')
    fzd = _number(desired, 'fz_desired', where)
    wrench = reader.series(WRENCH)
    pose = reader.series(POSE)
    ref = reader.series(REFERENCE_POSE)
    t_pose = pose['t']
    x = pose['position'][:, 0]
    x_ref = metrics.hold_at(ref['t'], ref['position'][:, 0], t_pose)
    t0 = float(t_pose[0])
    if start is None or end is None:
        moving = np.flatnonzero(np.abs(np.diff(x_ref)) > 1e-9)
        if moving.size:
            start = float(t_pose[moving[0]]) - t0 if start is None else start
            end = float(t_pose[moving[-1] + 1]) - t0 if end is None else end
    keep = _window(t_pose, start, end, t0) & (t_pose >= ref['t'][0])
    t_force = wrench['t']
    keep_f = _window(t_force, start, end, t0)
    if keep.sum() < 3 or keep_f.sum() < 3:
        raise ValueError(f'{where}: fewer than 3 pose or force samples inside the analysis '
                         'window')
    window = _number(exp.get('velocity_window', metrics.VELOCITY_WINDOW), 'velocity_window', where)
    fz = wrench['force'][keep_f, 2]
    try:
        m = metrics.polishing_metrics(t_force[keep_f], fz, fzd, t_pose[keep], x[keep],
                                      x_ref[keep], velocity_window=window)
    except ValueError as exc:
        raise ValueError(f'{where}: {exc}') from None
    run.metrics['polishing'] = {
        'fz_max_n': m.fz_max, 'fz_mean_n': m.fz_mean, 'x_max_mm': 1e3 * m.x_max,
        'x_mean_mm': 1e3 * m.x_mean, 'vx_max_mms': 1e3 * m.vx_max, 'vx_mean_mms': 1e3 * m.vx_mean}
    tp = t_pose[keep]
    run.signals = {
        't_force': t_force[keep_f] - t0, 'fz': fz, 'fz_desired': np.full(fz.size, fzd),
        't_pose': tp - t0, 'x': x[keep], 'x_ref': x_ref[keep],
        'vx': metrics.central_velocity(tp, x[keep], window),
        'vx_ref': metrics.central_velocity(tp, x_ref[keep], window)}


def _finite(value: float | None) -> float | None:
    return None if value is None or not math.isfinite(value) else float(value)


def _ms(seconds: float) -> float | None:
    return None if not math.isfinite(seconds) else 1e3 * seconds


# -- outputs ----------------------------------------------------------------------------------

def metrics_document(runs: Sequence[RunReport]) -> dict[str, Any]:
    """The metrics.json document (docs/design.md §9)."""
    return {'runs': [{'bag': r.bag, 'experiment': r.name, 'controller': r.controller,
                      **r.metrics} for r in runs]}


def _cell(value: Any, digits: int, missing: str) -> str:
    if value is None:
        return missing
    if isinstance(value, float):
        return f'{value:.{digits}f}'
    return str(value)


# section: (title, [(key, column, digits, shown when missing)]); a step that never settles has
# no settling time (∞, as in the paper's Table 1), a level never reached no rise time (–)
_TABLES = {
    'step': ('Step response (Table 1)', [
        ('rise_time_ms', 't_r [ms]', 1, '–'), ('overshoot_pct', 'M_p [%]', 1, '–'),
        ('settling_time_ms', 't_s [ms]', 1, '∞'), ('ess_nm', 'e_ss [Nm]', 3, '–'),
        ('friction_reduction_pct', '1 - e_ss/F_s [%]', 2, '–'), ('n_steps', 'steps', 0, '–')]),
    'step_ensemble': ('Step response, ensemble mean of like steps', [
        ('rise_time_ms', 't_r [ms]', 1, '–'), ('overshoot_pct', 'M_p [%]', 1, '–'),
        ('settling_time_ms', 't_s [ms]', 1, '∞'), ('ess_nm', 'e_ss [Nm]', 3, '–'),
        ('n_kinds', 'kinds of step', 0, '–')]),
    'step_worst': ('Step response, worst step', [
        ('rise_time_ms', 't_r [ms]', 1, '–'), ('overshoot_pct', 'M_p [%]', 1, '–'),
        ('settling_time_ms', 't_s [ms]', 1, '∞'), ('ess_nm', 'e_ss [Nm]', 3, '–')]),
    'tracking': ('Harmonic tracking (Fig. 11)', [
        ('rms_nm', 'RMS error [Nm]', 3, '–'), ('lag_ms', 'lag [ms]', 1, '–')]),
    'polishing': ('Impedance control / polishing (Table 2)', [
        ('fz_max_n', 'F_z max [N]', 2, '–'), ('fz_mean_n', 'F_z mean [N]', 2, '–'),
        ('x_max_mm', 'x max [mm]', 2, '–'), ('x_mean_mm', 'x mean [mm]', 2, '–'),
        ('vx_max_mms', 'v_x max [mm/s]', 2, '–'), ('vx_mean_mms', 'v_x mean [mm/s]', 2, '–')]),
}


def markdown(runs: Sequence[RunReport], figures: Sequence[str]) -> str:
    """report.md: the runs, one comparison table per metric section, the figures."""
    lines = ['# ecat_arm report', '', '| run | experiment | controller | bag |',
             '|---|---|---|---|']
    for r in runs:
        note = '' if r.complete else ' (cut short: read to its last complete chunk)'
        lines.append(f'| {r.run} | {r.name} | {r.label} | `{r.bag}`{note} |')
    for section, (title, columns) in _TABLES.items():
        rows = [r for r in runs if section in r.metrics]
        if not rows:
            continue
        lines += ['', f'## {title}', '',
                  '| experiment | controller | ' + ' | '.join(c[1] for c in columns) + ' |',
                  '|---|---|' + '---:|' * len(columns)]
        for r in rows:
            cells = [_cell(r.metrics[section].get(key), digits, missing)
                     for key, _, digits, missing in columns]
            lines.append(f'| {r.name} | {r.label} | ' + ' | '.join(cells) + ' |')
    if figures:
        lines += ['', '## Figures', '']
        lines += [f'![{Path(f).stem}]({Path(f).name})' for f in figures]
    return '\n'.join(lines) + '\n'


def figures(runs: Sequence[RunReport], out_dir: Path) -> list[str]:
    """PNG figures, one per experiment name, the runs of that experiment overlaid: torque
    reference / sensed / error (paper Fig. 9–11), F_z, x, v_x tracking (Fig. 13)."""
    import matplotlib
    matplotlib.use('Agg')
    from matplotlib import pyplot as plt

    written = []
    by_name: dict[str, list[RunReport]] = {}
    for r in runs:
        if r.signals:
            by_name.setdefault(r.name, []).append(r)
    for name, group in by_name.items():
        safe = ''.join(c if c.isalnum() or c in '-_' else '_' for c in name)
        if group[0].kind in TORQUE_KINDS:
            fig, (ax, ax_err) = plt.subplots(2, 1, sharex=True, figsize=(9, 6))
            first = group[0].signals
            ax.plot(first['t'], first['reference'], 'k--', lw=1.0, label='reference tau_d')
            for r in group:
                s = r.signals
                ax.plot(s['t'], s['sensed'], lw=0.8, label=f'{r.label}')
                ax_err.plot(s['t'], s['reference'] - s['sensed'], lw=0.8, label=r.label)
            ax.set_ylabel('joint torque [Nm]')
            ax_err.set_ylabel('error tau_d - tau [Nm]')
            ax_err.set_xlabel('time [s]')
            ax.set_title(f'{name}: torque tracking ({group[0].experiment.get("joint", "")})')
            ax.legend(loc='best', fontsize=8)
            ax.grid(True, alpha=0.3)
            ax_err.grid(True, alpha=0.3)
            file = out_dir / f'torque_{safe}.png'
        else:
            fig, axes = plt.subplots(3, 1, sharex=True, figsize=(9, 8))
            first = group[0].signals
            axes[0].plot(first['t_force'], first['fz_desired'], 'k--', lw=1.0, label='f_zd')
            axes[1].plot(first['t_pose'], 1e3 * first['x_ref'], 'k--', lw=1.0, label='x_r')
            axes[2].plot(first['t_pose'], 1e3 * first['vx_ref'], 'k--', lw=1.0, label='v_xr')
            for r in group:
                s = r.signals
                axes[0].plot(s['t_force'], s['fz'], lw=0.8, label=r.label)
                axes[1].plot(s['t_pose'], 1e3 * s['x'], lw=0.8, label=r.label)
                axes[2].plot(s['t_pose'], 1e3 * s['vx'], lw=0.8, label=r.label)
            for a, unit in zip(axes, ('F_z [N]', 'x [mm]', 'v_x [mm/s]')):
                a.set_ylabel(unit)
                a.grid(True, alpha=0.3)
                a.legend(loc='best', fontsize=8)
            axes[0].set_title(f'{name}: force, position and velocity tracking')
            axes[2].set_xlabel('time [s]')
            file = out_dir / f'polishing_{safe}.png'
        fig.tight_layout()
        fig.savefig(file, dpi=110)
        plt.close(fig)
        written.append(str(file))
    return written


def write_report(bags: Sequence[Path | str], out: Path | str,
                 progress: Progress | None = None) -> list[RunReport]:
    """Analyse every bag, then write ``out``/report.md, metrics.json and the figures.

    Everything is computed and rendered in a temporary directory next to ``out`` first; only
    when all of it succeeded are the files moved into ``out``, so an error leaves nothing
    half-written."""
    if not bags:
        raise ValueError('no bag given')
    runs = [analyse_bag(b, progress) for b in bags]
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    if out.exists() and not out.is_dir():
        raise ValueError(f'--out {out}: exists and is not a directory')
    with tempfile.TemporaryDirectory(prefix=f'.{out.name}.', dir=out.parent) as tmp:
        staging = Path(tmp)
        files = figures(runs, staging)
        (staging / 'metrics.json').write_text(
            json.dumps(metrics_document(runs), indent=2, allow_nan=False) + '\n')
        (staging / 'report.md').write_text(markdown(runs, files))
        out.mkdir(exist_ok=True)
        for f in staging.iterdir():
            shutil.move(str(f), str(out / f.name))
    return runs
