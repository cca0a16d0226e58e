"""The bench's JSON documents: table1.json, harmonic.json and table2.json, built from the
analysed bags of the successful runs (one section of each run's metrics.json entry)."""
from __future__ import annotations

from ecat_arm.analysis.bench.results import BenchResult

#: {controller: {key: {metric: value}}}: the form of table1.json and harmonic.json.
ByKeyDocument = dict[str, dict[str, dict[str, float | None]]]
#: {controller: {metric: value}}: the form of table2.json.
Table2Document = dict[str, dict[str, float | None]]

TABLE1_KEYS = ('rise_time_ms', 'overshoot_pct', 'settling_time_ms', 'ess_nm',
               'friction_reduction_pct')
HARMONIC_KEYS = ('rms_nm', 'lag_ms')
TABLE2_KEYS = ('fz_max_n', 'fz_mean_n', 'x_max_mm', 'x_mean_mm', 'vx_max_mms', 'vx_mean_mms')


def table1_document(result: BenchResult) -> ByKeyDocument:
    """``{controller: {"rigid"|"elastic": {rise_time_ms, overshoot_pct, settling_time_ms,
    ess_nm, friction_reduction_pct}}}``; null where a level is never reached or a step never
    settles."""
    return {c: {env: {k: m.get(k) for k in TABLE1_KEYS} for env, m in by_env.items()}
            for c, by_env in result.metrics('table1', 'step').items()}


def harmonic_document(result: BenchResult) -> ByKeyDocument:
    """``{controller: {"0.1hz"|"1hz": {rms_nm, lag_ms}}}``."""
    return {c: {f: {k: m.get(k) for k in HARMONIC_KEYS} for f, m in by_f.items()}
            for c, by_f in result.metrics('harmonic', 'tracking').items()}


def table2_document(result: BenchResult) -> Table2Document:
    """``{controller: {fz_max_n, fz_mean_n, x_max_mm, x_mean_mm, vx_max_mms, vx_mean_mms}}``."""
    return {c: {k: by_key['polishing'].get(k) for k in TABLE2_KEYS}
            for c, by_key in result.metrics('table2', 'polishing').items()}


#: bench → (file name, document builder).
DOCUMENTS = {'table1': ('table1.json', table1_document),
             'harmonic': ('harmonic.json', harmonic_document),
             'table2': ('table2.json', table2_document)}
