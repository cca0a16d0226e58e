"""The targets the bench reports on (docs/controllers.md, "Where the targets stand").

For PD-ADRC (:data:`TARGETS`): the paper's PD-ADRC numbers where the targets take them over,
and their own limits for the steady-state error, the friction reduction and the rigid
overshoot. For every law (:func:`law_target_status`): the contact kept in polishing (mean
|F_z error| within :data:`CONTACT_FACTOR` of the paper's for that law, below
:data:`PID_CONTACT_LIMIT_N` for PID), Fig. 11's ranking at 1 Hz, the baselines' e_ss against
the paper's, and PD-ADRC settling under an I/O delay it was not tuned for."""
from __future__ import annotations

import math
from dataclasses import dataclass

from ecat_arm.analysis.bench.documents import (
    harmonic_document,
    table1_document,
    table2_document,
)
from ecat_arm.analysis.bench.paper import CONTROLLERS, TABLE1, TABLE2, TITLES, metric_value
from ecat_arm.analysis.bench.results import DELAYED_LOOP_CYCLES, BenchResult

_T1 = TABLE1['pd_adrc']
_T2 = TABLE2['pd_adrc']


@dataclass(frozen=True)
class Target:
    """One target of the issue: a metric of one PD-ADRC run at most ``limit`` (at least, for
    the friction reduction), and a stricter ``aim`` where the issue gives one."""

    bench: str
    key: str
    metric: str
    limit: float
    label: str
    at_least: bool = False
    aim: float | None = None


TARGETS = (
    Target('table1', 'rigid', 'ess_nm', 0.1, 'e_ss rigid [Nm]'),
    Target('table1', 'elastic', 'ess_nm', 0.1, 'e_ss elastic [Nm]'),
    Target('table1', 'rigid', 'friction_reduction_pct', 99.5, '1 − e_ss/F_s rigid [%]',
           at_least=True),
    Target('table1', 'elastic', 'friction_reduction_pct', 99.5, '1 − e_ss/F_s elastic [%]',
           at_least=True),
    Target('table1', 'rigid', 'overshoot_pct', 1.5, 'M_p rigid [%]'),
    Target('table1', 'elastic', 'overshoot_pct', _T1['elastic']['overshoot_pct'],
           'M_p elastic [%]'),
    Target('table1', 'rigid', 'settling_time_ms', _T1['rigid']['settling_time_ms'],
           't_s rigid [ms]'),
    Target('table1', 'elastic', 'settling_time_ms', _T1['elastic']['settling_time_ms'],
           't_s elastic [ms]'),
    Target('table2', 'polishing', 'fz_mean_n', _T2['fz_mean_n'], 'mean \\|F_z error\\| [N]',
           aim=0.3),
    Target('table2', 'polishing', 'fz_max_n', _T2['fz_max_n'], 'max \\|F_z error\\| [N]',
           aim=1.5),
    Target('table2', 'polishing', 'x_max_mm', _T2['x_max_mm'], 'max \\|x error\\| [mm]'),
    Target('table2', 'polishing', 'x_mean_mm', _T2['x_mean_mm'], 'mean \\|x error\\| [mm]'),
    Target('table2', 'polishing', 'vx_max_mms', _T2['vx_max_mms'],
           'max \\|v_x error\\| [mm/s]'),
    Target('table2', 'polishing', 'vx_mean_mms', _T2['vx_mean_mms'],
           'mean \\|v_x error\\| [mm/s]'),
)


def target_status(result: BenchResult) -> list[tuple[Target, float | None, str]]:
    """(target, PD-ADRC value, "met" | "missed" | "not run") for every target of the issue;
    a step that never settles misses its t_s target."""
    table1 = table1_document(result).get('pd_adrc', {})
    polishing = table2_document(result).get('pd_adrc')
    table2 = {} if polishing is None else {'polishing': polishing}
    rows: list[tuple[Target, float | None, str]] = []
    for t in TARGETS:
        section = table1 if t.bench == 'table1' else table2
        if t.key not in section:
            rows.append((t, None, 'not run'))
            continue
        value = metric_value(section[t.key].get(t.metric), t.metric)
        if value is None:
            rows.append((t, None, 'missed'))
            continue
        met = value >= t.limit if t.at_least else value <= t.limit
        rows.append((t, value, 'met' if met else 'missed'))
    return rows


#: Contact kept: a law's mean |F_z error| at most this many times the paper's for that law.
CONTACT_FACTOR = 3.0
#: ... and for PID, which the paper did not run, below this [N].
PID_CONTACT_LIMIT_N = 10.0
#: A baseline's e_ss within this factor (either way) of the paper's.
ESS_FACTOR = 3.0
#: Fig. 11 at 1 Hz: PD-ADRC's RMS at most DLR's, ADRC's at most this many times PD-ADRC's.
ADRC_TRACKING_FACTOR = 1.5


def _status(ok: bool | None) -> str:
    return 'not run' if ok is None else ('met' if ok else 'missed')


def _num(value: float | None, digits: int) -> str:
    if value is None:
        return '–'
    return '∞' if math.isinf(value) else f'{value:.{digits}f}'


def law_target_status(result: BenchResult) -> list[tuple[str, str, str]]:
    """(target, what the runs gave, "met" | "missed" | "not run") for the targets on every
    law; a law or run missing from the bench gives "not run"."""
    rows: list[tuple[str, str, str]] = []
    polishing = table2_document(result)
    for c in result.controllers:
        if c == 'pd_adrc':  # its own, stricter, polishing targets are in TARGETS
            continue
        paper_mean = TABLE2.get(c, {}).get('fz_mean_n')
        limit = CONTACT_FACTOR * paper_mean if paper_mean is not None else \
            PID_CONTACT_LIMIT_N if c == 'pid' else None
        if limit is None:
            continue
        mean = polishing.get(c, {}).get('fz_mean_n')
        rows.append((f'{TITLES[c]} keeps the contact: mean \\|F_z error\\| ≤ {limit:.3g} N',
                     f'{_num(mean, 2)} N', _status(None if mean is None else mean <= limit)))
    tracking = harmonic_document(result)
    rms = {c: tracking.get(c, {}).get('1hz', {}).get('rms_nm') for c in ('pd_adrc', 'dlr', 'adrc')}
    pd, dlr, adrc = rms['pd_adrc'], rms['dlr'], rms['adrc']
    rows.append(('Fig. 11, 1 Hz: PD-ADRC\'s RMS ≤ DLR\'s', f'{_num(pd, 2)} vs {_num(dlr, 2)} Nm',
                 _status(None if pd is None or dlr is None else pd <= dlr)))
    rows.append((f'Fig. 11, 1 Hz: ADRC\'s RMS ≤ {ADRC_TRACKING_FACTOR:g}× PD-ADRC\'s',
                 f'{_num(adrc, 2)} vs {_num(pd, 2)} Nm',
                 _status(None if pd is None or adrc is None
                         else adrc <= ADRC_TRACKING_FACTOR * pd)))
    steps = table1_document(result)
    for env in ('rigid', 'elastic'):
        ess = {c: steps.get(c, {}).get(env, {}).get('ess_nm') for c in result.controllers}
        known = {c: v for c, v in ess.items() if v is not None}
        lowest = min(known, key=lambda c: known[c]) if known else None
        rows.append((f'PD-ADRC has the lowest e_ss, {env}',
                     'lowest: ' + (TITLES.get(lowest, lowest) if lowest else '–'),
                     _status(None if lowest is None or 'pd_adrc' not in known
                             else lowest == 'pd_adrc')))
        for c in CONTROLLERS:
            if c == 'pd_adrc' or c not in result.controllers:
                continue
            theirs = TABLE1[c][env]['ess_nm']
            ours = ess.get(c)
            rows.append((f'{TITLES[c]} e_ss within {ESS_FACTOR:g}× of the paper\'s, {env}',
                         f'{_num(ours, 3)} vs {theirs:g} Nm',
                         _status(None if ours is None
                                 else theirs / ESS_FACTOR <= ours <= theirs * ESS_FACTOR)))
    delayed = result.metrics('table1', 'step', variants=True).get('pd_adrc', {})
    for env in ('rigid', 'elastic'):
        m = delayed.get(f'{env}_io_delay_{DELAYED_LOOP_CYCLES}')
        t_s = None if m is None else metric_value(m.get('settling_time_ms'), 'settling_time_ms')
        rows.append((f'PD-ADRC settles with io_delay_cycles = {DELAYED_LOOP_CYCLES}, {env}',
                     f't_s {_num(t_s, 0)} ms', _status(None if m is None
                                                      else t_s is not None
                                                      and math.isfinite(t_s))))
    return rows
