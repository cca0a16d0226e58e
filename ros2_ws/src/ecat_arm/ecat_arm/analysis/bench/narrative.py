"""report.md: the bench's tables next to the paper's, the comparison with it, the paper's
statements checked, where the targets stand and the runs.

Every number in it is computed from the runs or taken from a constant of the code (the
analysis, the paper's published values); the paragraphs that explain a disagreement come from
:mod:`ecat_arm.analysis.bench.explanations`.
"""
from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path

from ecat_arm.analysis.bench import paper
from ecat_arm.analysis.bench.documents import (
    ByKeyDocument,
    harmonic_document,
    table1_document,
    table2_document,
)
from ecat_arm.analysis.bench.explanations import (
    harmonic_explanation,
    joint_label,
    joint_number,
    minus,
    surface_label,
    table1_explanations,
    table2_explanation,
    title,
)
from ecat_arm.analysis.bench.results import DELAYED_LOOP_CYCLES, BenchResult, fmt, headline
from ecat_arm.analysis.bench.targets import law_target_status, target_status
from ecat_arm_core import metrics

T1_ROWS = (('rise_time_ms', 't_r [ms]', 1), ('overshoot_pct', 'M_p [%]', 1),
           ('settling_time_ms', 't_s [ms]', 0), ('ess_nm', 'e_ss [Nm]', 3),
           ('friction_reduction_pct', '1 − e_ss/F_s [%]', 2))
T2_ROWS = (('fz_max_n', 'max \\|F_z error\\| [N]', 2), ('x_max_mm', 'max \\|x error\\| [mm]', 2),
           ('vx_max_mms', 'max \\|v_x error\\| [mm/s]', 2),
           ('fz_mean_n', 'mean \\|F_z error\\| [N]', 2),
           ('x_mean_mm', 'mean \\|x error\\| [mm]', 2),
           ('vx_mean_mms', 'mean \\|v_x error\\| [mm/s]', 2))
T1_ENVIRONMENTS = (('rigid', 'High stiffness (rigid fixture)'),
                   ('elastic', 'Low stiffness (foam)'))
T1_NAMES = {'rise_time_ms': 't_r', 'overshoot_pct': 'M_p', 'settling_time_ms': 't_s',
            'ess_nm': 'e_ss'}


# -- report.md ----------------------------------------------------------------------------------


def markdown(result: BenchResult, figures: Sequence[str]) -> str:
    """report.md: the tables next to the paper's, the computed comparison with a physical
    explanation of each disagreement, the issue's targets, per-run wall times, the figures."""
    mode = 'in-process' if result.inprocess else 'composed lock-step graph'
    lines = ['# ecat_arm bench: the paper\'s experiments, emulated', '',
             f'Benches: {", ".join(result.benches)}; controllers: '
             f'{", ".join(result.controllers)}; {mode}; {len(result.runs)} runs in '
             f'{result.wall_s:.0f} s wall time. Every number below is computed from the bags '
             'in `bags/`; the paper\'s published values are printed next to them.']
    if result.duration is not None:
        lines += ['', f'**Shortened runs** (`--duration {result.duration:g}`): at most '
                  f'{result.duration:g} s of every experiment, so fewer steps, periods or '
                  'none of the polishing stroke; these numbers are not comparable with the '
                  'paper\'s.']
    if result.failed:
        lines += ['', '**Failed runs:** ' + '; '.join(
            f'{r.case.name}: {r.error}' for r in result.failed)]
    if 'table1' in result.benches:
        lines += _table1_section(result, figures)
    if 'harmonic' in result.benches:
        lines += _harmonic_section(result, figures)
    if 'table2' in result.benches:
        lines += _table2_section(result, figures)
    lines += _targets_section(result)
    lines += _runs_section(result)
    return '\n'.join(lines) + '\n'


def _figure_lines(figures: Sequence[str], experiments: Sequence[str], caption: str) -> list[str]:
    safe = [''.join(ch if ch.isalnum() or ch in '-_' else '_' for ch in e) for e in experiments]
    names = [f for f in figures if any(f.endswith(f'_{e}.png') for e in safe)]
    return ['', caption, ''] + [f'![{Path(f).stem}]({f})' for f in names] if names else []


def _header(controllers: Sequence[str], first: Sequence[str]) -> list[str]:
    cells = list(first)
    for c in controllers:
        cells.append(title(c))
        if c in paper.CONTROLLERS:
            cells.append('paper')
    return ['| ' + ' | '.join(cells) + ' |',
            '|' + '---|' * len(first) + '---:|' * (len(cells) - len(first))]


def _names(controllers: Sequence[str], values: Mapping[str, float | None]) -> str:
    if not controllers:
        return '–'
    return ', '.join(f'{title(c)} ({fmt(values[c], 3)})' for c in controllers)


# -- Table 1 ------------------------------------------------------------------------------------


def _table1_section(result: BenchResult, figures: Sequence[str]) -> list[str]:
    doc = table1_document(result)
    planned = result.planned('table1')
    low, high, period = (None if planned is None else planned.number('reference', k)
                         for k in ('low', 'high', 'period'))
    wave = '' if low is None or high is None or period is None else \
        f' ({low:g} ↔ {high:g} Nm square wave, period {period:g} s)'
    analysed = result.run('table1')
    tail = metrics.TAIL_FRACTION if analysed is None or analysed.result is None else \
        float(analysed.result.experiment.get('tail_fraction', metrics.TAIL_FRACTION))
    steps = {r.case.key: r.result.metrics['step'].get('n_steps') for r in result.runs
             if r.case.bench == 'table1' and not r.case.variant and r.ok
             and r.result is not None}
    joint = joint_label(planned.joint if planned else None)
    lines = ['', f'## Table 1: step response of {joint}{wave}', '',
             'Per step, python-control `step_info` conventions on the sensed joint torque '
             '(initial value subtracted, the setpoint as final value), averaged over the steps '
             f'({", ".join(f"{k}: {n}" for k, n in steps.items())}); t_s within the '
             f'{100 * metrics.SETTLING_THRESHOLD:g} % band (∞: a step never stays inside); '
             f'e_ss the mean |τ_d − τ| over the last {100 * tail:g} % of each step; '
             '1 − e_ss/F_s with the joint\'s static friction (paper: derived from its e_ss and '
             f'F_s = {paper.STATIC_FRICTION_NM:g} Nm). Same gains in both environments.', '']
    lines += _header(result.controllers, ('', 'metric'))
    for env, environment in T1_ENVIRONMENTS:
        for i, (metric, label, digits) in enumerate(T1_ROWS):
            cells = [f'**{environment}**' if i == 0 else '', label]
            for c in result.controllers:
                ours = doc.get(c, {}).get(env)
                cells.append('n/a' if ours is None else
                             fmt(paper.metric_value(ours.get(metric), metric), digits))
                if c in paper.CONTROLLERS:
                    cells.append(fmt(paper.table1_value(c, env, metric), digits))
            lines.append('| ' + ' | '.join(cells) + ' |')
    lines += _figure_lines(figures, ('torque_step_rigid', 'torque_step_elastic'),
                           'Torque responses, all controllers overlaid (paper Fig. 9 rigid, '
                           'Fig. 10 foam):')
    lines += ['', '### Emulation vs paper', '']
    lines += _table1_comparison(result, doc)
    lines += _loop_section(result, doc)
    return lines


def _loop_section(result: BenchResult, doc: ByKeyDocument) -> list[str]:
    """Table 1 of the laws run with the ideal loop, and PD-ADRC with a longer delay, beside
    the default loop."""
    variants = result.metrics('table1', 'step', variants=True)
    if not variants:
        return []
    planned = result.planned('table1')
    delay = None if planned is None else planned.number('hardware', 'io_delay_cycles')
    default = 'the default loop' if delay is None else f'io_delay_cycles = {delay:g}'
    longer = f'io_delay_cycles = {DELAYED_LOOP_CYCLES}'
    lines = ['', '### The loop\'s effect', '',
             f'The same runs with the ideal loop (io_delay_cycles = 0: the command answering '
             f'the state of t_k acts from t_k), with {default} (it acts from '
             f't_{{k+d}}, as on a DC-synchronous EtherCAT bus) and, for PD-ADRC, with {longer}, '
             'which its gains were not tuned for.', '',
             '| controller | environment | loop | '
             + ' | '.join(label for _, label, _ in T1_ROWS[:4]) + ' |',
             '|---|---|---|' + '---:|' * 4]
    sentences, delayed = [], []
    for c in result.controllers:
        for env, _environment in T1_ENVIRONMENTS:
            loops = ((f'{env}_ideal_loop', 'ideal'), (env, default),
                     (f'{env}_io_delay_{DELAYED_LOOP_CYCLES}', longer))
            values = {label: (variants if key != env else doc).get(c, {}).get(key)
                      for key, label in loops}
            if values['ideal'] is None and values[longer] is None:
                continue
            for _key, loop in loops:
                m = values[loop]
                if m is not None:
                    lines.append(f'| {title(c)} | {env} | {loop} | ' + ' | '.join(
                        fmt(paper.metric_value(m.get(metric), metric), digits)
                        for metric, _, digits in T1_ROWS[:4]) + ' |')
            ideal, now, late = values['ideal'], values[default], values[longer]
            if ideal is not None and now is not None:
                sentences.append(f'{title(c)} {env}: e_ss {fmt(ideal.get("ess_nm"), 3)} → '
                                 f'{fmt(now.get("ess_nm"), 3)} Nm, M_p '
                                 f'{fmt(ideal.get("overshoot_pct"), 1)} → '
                                 f'{fmt(now.get("overshoot_pct"), 1)} %')
            if late is not None:
                t_s = paper.metric_value(late.get('settling_time_ms'), 'settling_time_ms')
                delayed.append(f'{title(c)} {env} ' + (
                    'never settles' if t_s is None or math.isinf(t_s)
                    else f'settles in {t_s:.0f} ms'))
    if sentences:
        lines += ['', 'From the ideal loop to ' + default + ': ' + '; '.join(sentences)
                  + '.']
    if delayed:
        lines += ['', f'With {longer}: ' + '; '.join(delayed) + '.']
    return lines


def _table1_comparison(result: BenchResult, doc: ByKeyDocument) -> list[str]:
    common = [c for c in paper.CONTROLLERS if c in doc]
    if not common:
        return ['None of the paper\'s controllers ran: nothing to compare.']
    lines = ['Lowest value among the paper\'s controllers that ran, here and in the paper, '
             f'and every cell more than {paper.FACTOR:g}× off the paper\'s (ratio here/paper):',
             '', '| environment | metric | lowest here | lowest in paper | same? | '
             f'cells off by > {paper.FACTOR:g}× |', '|---|---|---|---|---|---|']
    flagged: set[str] = set()
    for env, _ in T1_ENVIRONMENTS:
        for metric, name in T1_NAMES.items():
            ours = {c: paper.metric_value(doc[c][env].get(metric), metric)
                    for c in common if env in doc[c]}
            if not ours:
                continue
            theirs = {c: paper.table1_value(c, env, metric) for c in ours}
            best_here, best_paper = paper.lowest(ours), paper.lowest(theirs)
            same = bool(set(best_here) & set(best_paper))
            off = []
            for c in ours:
                if paper.disagrees(ours[c], theirs[c]):
                    r = paper.ratio(ours[c], theirs[c])
                    off.append(f'{title(c)} {fmt(ours[c], 3)} vs {fmt(theirs[c], 3)}'
                               + (f' (×{r:.2g})' if r is not None else ''))
            lines.append(f'| {env} | {name} | {_names(best_here, ours)} | '
                         f'{_names(best_paper, theirs)} | {"yes" if same else "**no**"} | '
                         f'{"; ".join(off) or "none"} |')
            if off or not same:
                flagged.add(metric)
    paragraphs = table1_explanations(result, doc, flagged)
    if not paragraphs:
        return lines + ['', 'Every ranking and magnitude agrees with the paper.']
    return lines + ['', 'Why they differ:'] + paragraphs


# -- Fig. 11 ------------------------------------------------------------------------------------


def _harmonic_section(result: BenchResult, figures: Sequence[str]) -> list[str]:
    doc = harmonic_document(result)
    planned = result.planned('harmonic')
    offset, amplitude = (None if planned is None else planned.number('reference', k)
                         for k in ('offset', 'amplitude'))
    wave = '' if offset is None or amplitude is None else \
        f' ({offset:g} ± {amplitude:g} Nm on {surface_label(planned)})'
    frequencies = paper.FIG11_FREQUENCIES_HZ
    joint = joint_label(planned.joint if planned else None)
    lines = ['', f'## Fig. 11: harmonic tracking of {joint}{wave}', '',
             'RMS of τ_d − τ and the lag of τ behind τ_d at the peak of their '
             'cross-correlation. The paper gives no numbers for Fig. 11; its statements are '
             'checked below.', '',
             '| controller | ' + ' | '.join(f'RMS {f:g} Hz [Nm] | lag {f:g} Hz [ms]'
                                           for f in frequencies.values()) + ' |',
             '|---|' + '---:|---:|' * len(frequencies)]
    for c in result.controllers:
        row = doc.get(c, {})
        cells = []
        for key in frequencies:
            m = row.get(key)
            cells += ['n/a', 'n/a'] if m is None else [fmt(m['rms_nm'], 3),
                                                      fmt(m['lag_ms'], 1)]
        lines.append(f'| {title(c)} | ' + ' | '.join(cells) + ' |')
    left, right = frequencies.values()
    lines += _figure_lines(figures, ('torque_sine_0.1hz', 'torque_sine_1hz'),
                           'Tracking, all controllers overlaid (paper Fig. 11, left '
                           f'{left:g} Hz, right {right:g} Hz):')
    lines += ['', '### The paper\'s statements, checked', '']
    lines += [f'- *{s.quote}* — {_verdict(s.check(doc))}.' for s in paper.HARMONIC_STATEMENTS]
    lines += harmonic_explanation(result, doc)
    return lines


def _verdict(verdict: paper.Verdict) -> str:
    if verdict.holds is None:
        return f'not checked ({verdict.detail})'
    return ('holds' if verdict.holds else '**does not hold**') + f': {verdict.detail}'


# -- Table 2 ------------------------------------------------------------------------------------


def _table2_section(result: BenchResult, figures: Sequence[str]) -> list[str]:
    doc = table2_document(result)
    planned = result.planned('table2')
    fzd = None if planned is None else planned.number('impedance', 'force.fz_desired')
    analysed = result.run('table2')
    window = metrics.VELOCITY_WINDOW if analysed is None or analysed.result is None else \
        float(analysed.result.experiment.get('velocity_window', metrics.VELOCITY_WINDOW))
    lines = ['', '## Table 2: impedance control, polishing stroke on '
             f'{surface_label(planned)}' + ('' if fzd is None else f' (f_zd = {minus(fzd)} N)'),
             '', 'Max and mean absolute error over the x stroke: F_z from the wrist F/T sensor '
             'against f_zd, the tool x against x_r, v_x against dx_r/dt (central differences '
             f'over {1e3 * window:g} ms).', '']
    lines += _header(result.controllers, ('metric',))
    for metric, label, digits in T2_ROWS:
        cells = [label]
        for c in result.controllers:
            cells.append('n/a' if c not in doc else fmt(doc[c].get(metric), digits))
            if c in paper.CONTROLLERS:
                cells.append(fmt(paper.TABLE2[c][metric], digits))
        lines.append('| ' + ' | '.join(cells) + ' |')
    lines += _figure_lines(figures, ('polishing',), 'Force, position and velocity tracking '
                           '(paper Fig. 13):')
    common = [c for c in paper.CONTROLLERS if c in doc]
    if not common:
        return lines
    lines += ['', '### Emulation vs paper', '', '| metric | lowest here | lowest in paper | '
              f'same? | cells off by > {paper.FACTOR:g}× |', '|---|---|---|---|---|']
    any_off = False
    for metric, label, _ in T2_ROWS:
        ours = {c: doc[c].get(metric) for c in common}
        theirs: dict[str, float | None] = {c: paper.TABLE2[c][metric] for c in common}
        best_here, best_paper = paper.lowest(ours), paper.lowest(theirs)
        same = bool(set(best_here) & set(best_paper))
        off = [f'{title(c)} ×{r:.2g}' for c in common
               if paper.disagrees(ours[c], theirs[c])
               and (r := paper.ratio(ours[c], theirs[c])) is not None]
        any_off |= bool(off) or not same
        lines.append(f'| {label} | {_names(best_here, ours)} | {_names(best_paper, theirs)} | '
                     f'{"yes" if same else "**no**"} | {"; ".join(off) or "none"} |')
    if any_off:
        lines += ['', table2_explanation(result, doc)]
    lines += _force_correction_lines(result, doc)
    return lines


def _force_correction_lines(result: BenchResult, doc: Mapping[str, Mapping[str, float | None]]
                            ) -> list[str]:
    """The stroke with the force correction from the joint torque sensors, beside the
    paper's open-loop force law."""
    corrected = result.metrics('table2', 'polishing', variants=True)
    common = [c for c in result.controllers if c in corrected and c in doc]
    if not common:
        return []
    lines = ['', '### With the force correction', '',
             'The impedance\'s knowledge is calibrated, not perfect (docs/design.md §5), so the '
             'paper\'s open-loop force reference (eqs. 30–31) carries its errors. With '
             '`force.correction.enabled` the contact force estimated from the joint torque '
             'sensors (not the F/T sensor, which stays the monitor) slowly corrects x_r.', '',
             '| controller | max \\|F_z error\\| open loop [N] | corrected [N] | '
             'mean \\|F_z error\\| open loop [N] | corrected [N] |', '|---|---:|---:|---:|---:|']
    for c in common:
        m = corrected[c]['force_corrected']
        lines.append(f'| {title(c)} | {fmt(doc[c].get("fz_max_n"), 2)} | '
                     f'{fmt(m.get("fz_max_n"), 2)} | {fmt(doc[c].get("fz_mean_n"), 2)} | '
                     f'{fmt(m.get("fz_mean_n"), 2)} |')
    lines += ['', 'The correction works on the sensed joint torques, so it also takes out each '
              'servo\'s steady torque error: the corrected column says less about the servos '
              'alone than the open-loop one.']
    return lines


# -- targets and runs ---------------------------------------------------------------------------


def _targets_section(result: BenchResult) -> list[str]:
    rows = target_status(result)
    lines = ['', '## Where the targets stand', '']
    if all(status == 'not run' for _, _, status in rows):
        lines += ['PD-ADRC: not run (needs pd_adrc in table1 or table2).']
    else:
        lines += ['### PD-ADRC', '']
        run = result.run('table1', 'rigid', 'pd_adrc') or \
            result.run('table1', 'elastic', 'pd_adrc')
        f_s = joint_number(run, 'static_friction')
        if f_s is not None:
            lines += [f'Friction reduction with the joint\'s F_s = {f_s:g} Nm (the target '
                      f'assumes {paper.STATIC_FRICTION_NM:g} Nm).', '']
        lines += ['| target | limit | here | |', '|---|---:|---:|---|']
        for t, value, status in rows:
            limit = ('≥ ' if t.at_least else '≤ ') + f'{t.limit:g}' + (
                f' (aim {t.aim:g})' if t.aim is not None else '')
            mark = status
            if status == 'met' and t.aim is not None and value is not None and value > t.aim:
                mark = 'met, aim missed'
            elif status == 'met' and t.aim is not None:
                mark = 'met, aim met'
            lines.append(f'| {t.label} | {limit} | {fmt(value, 3)} | {mark} |')
    laws = law_target_status(result)
    if laws:
        lines += ['', '### Every law', '', '| target | here | |', '|---|---:|---|']
        lines += [f'| {label} | {here} | {status} |' for label, here, status in laws]
    return lines


def _runs_section(result: BenchResult) -> list[str]:
    lines = ['', '## Runs', '', '| # | experiment | controller | mode | simulated [s] | '
             'wall [s] | real-time factor | result | bag |', '|---:|---|---|---|---:|---:|---:|'
             '---|---|']
    for n, r in enumerate(result.runs, 1):
        rtf = r.simulated_s / r.wall_s if r.wall_s > 0 else 0.0
        lines.append(f'| {n} | {r.case.experiment} | {r.case.controller} | {r.mode} | '
                     f'{r.simulated_s:g} | {r.wall_s:.1f} | {rtf:.2f} | {headline(r)} | '
                     f'`bags/{r.case.bag_dir.name}` |')
    total = sum(r.wall_s for r in result.runs)
    lines += ['', f'Total: {total:.0f} s in the runs, {result.wall_s:.0f} s for the bench '
              '(with the analysis of the bags).']
    return lines
