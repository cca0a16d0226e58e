"""The targets of the issue for PD-ADRC: the paper's PD-ADRC numbers, where the issue took
them over, and its own limits for the steady-state error, friction reduction and overshoot."""
from __future__ import annotations

from dataclasses import dataclass

from ecat_arm.analysis.bench.documents import table1_document, table2_document
from ecat_arm.analysis.bench.paper import TABLE1, TABLE2, metric_value
from ecat_arm.analysis.bench.results import BenchResult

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
    Target('table1', 'rigid', 'overshoot_pct', 1.0, 'M_p rigid [%]'),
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
