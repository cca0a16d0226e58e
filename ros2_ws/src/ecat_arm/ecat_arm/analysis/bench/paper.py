"""The paper: its published numbers, its statements as checks, and how a bench compares to it.

Source: *Compliance Control for Robot Manipulation in Contact with a Varied Environment Based on
a New Joint Torque Controller*, §5.1 Table 1 (step response of joint 4, square wave, rigid
fixture = "high stiffness", foam = "low stiffness"), Fig. 11 (harmonic tracking) and §5.2
Table 2 (impedance control, polishing stroke on the foam). Keys and units are those of
``ecat-arm bench``'s JSON files:

- Table 1: ``rise_time_ms`` t_r [ms], ``overshoot_pct`` M_p [%], ``settling_time_ms`` t_s [ms]
  within the 2 % band (``math.inf`` where the paper prints ∞: the response never stays in the
  band), ``ess_nm`` e_ss [Nm];
- Table 2: maximum and mean absolute error of F_z [N], x [mm] and v_x [mm/s].

Where the extracted paper text is ambiguous the table is followed: PD-ADRC's elastic e_ss is
0.21 Nm in Table 1 (the text says 0.22), DLR's rigid e_ss 0.58 Nm. The paper has no PID
column. Fig. 11 has no numbers, only statements: :data:`HARMONIC_STATEMENTS` holds each quote
with the function that checks it on a bench's harmonic document. The published values are
printed next to the emulation's, never used as results.
"""
from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass

from ecat_arm.analysis.bench.documents import ByKeyDocument

#: The static friction of the paper's joint 4 actuator (§5.1: "about 22 Nm"), F_s [Nm].
STATIC_FRICTION_NM = 22.0

#: The paper's controllers, in Table 1's column order; bench keys (the ``controller`` names).
CONTROLLERS = ('tdc', 'dlr', 'adrc', 'pd_adrc')

#: Column titles as the paper prints them.
TITLES = {'tdc': 'TDC', 'dlr': 'DLR', 'adrc': 'ADRC', 'pd_adrc': 'PD-ADRC', 'pid': 'PID'}

#: Table 1: {controller: {"rigid" | "elastic": {metric: value}}}.
TABLE1: dict[str, dict[str, dict[str, float]]] = {
    'tdc': {
        'rigid': {'rise_time_ms': 346.0, 'overshoot_pct': 2.5, 'settling_time_ms': 617.0,
                  'ess_nm': 0.42},
        'elastic': {'rise_time_ms': 159.0, 'overshoot_pct': 6.0, 'settling_time_ms': math.inf,
                    'ess_nm': 2.42},
    },
    'dlr': {
        'rigid': {'rise_time_ms': 8.0, 'overshoot_pct': 5.3, 'settling_time_ms': 43.0,
                  'ess_nm': 0.58},
        'elastic': {'rise_time_ms': 42.0, 'overshoot_pct': 22.0, 'settling_time_ms': math.inf,
                    'ess_nm': 2.82},
    },
    'adrc': {
        'rigid': {'rise_time_ms': 30.0, 'overshoot_pct': 5.1, 'settling_time_ms': 78.0,
                  'ess_nm': 0.22},
        'elastic': {'rise_time_ms': 49.0, 'overshoot_pct': 26.0, 'settling_time_ms': 302.0,
                    'ess_nm': 0.69},
    },
    'pd_adrc': {
        'rigid': {'rise_time_ms': 142.0, 'overshoot_pct': 0.8, 'settling_time_ms': 203.0,
                  'ess_nm': 0.17},
        'elastic': {'rise_time_ms': 160.0, 'overshoot_pct': 6.0, 'settling_time_ms': 343.0,
                    'ess_nm': 0.21},
    },
}

#: Table 2: {controller: {metric: value}}.
TABLE2: dict[str, dict[str, float]] = {
    'tdc': {'fz_max_n': 37.10, 'x_max_mm': 4.97, 'vx_max_mms': 68.48,
            'fz_mean_n': 8.41, 'x_mean_mm': 1.48, 'vx_mean_mms': 14.47},
    'dlr': {'fz_max_n': 7.09, 'x_max_mm': 4.22, 'vx_max_mms': 6.80,
            'fz_mean_n': 1.30, 'x_mean_mm': 2.89, 'vx_mean_mms': 1.77},
    'adrc': {'fz_max_n': 8.71, 'x_max_mm': 1.04, 'vx_max_mms': 25.70,
             'fz_mean_n': 1.76, 'x_mean_mm': 0.40, 'vx_mean_mms': 5.46},
    'pd_adrc': {'fz_max_n': 2.18, 'x_max_mm': 1.39, 'vx_max_mms': 3.34,
                'fz_mean_n': 0.42, 'x_mean_mm': 0.92, 'vx_mean_mms': 0.70},
}

#: §5.2 on Fig. 13a: DLR's large contact-force deviations "around 14 s and 0 s", where axis 6
#: reverses and "remained static unexpectedly for about 2.5 s" in its static friction.
DLR_FORCE_DEVIATIONS_S = (0.0, 14.0)
DLR_STUCK_JOINT = 'joint6'
DLR_STUCK_S = 2.5

#: Fig. 11's two reference frequencies [Hz], by their key in harmonic.json.
FIG11_FREQUENCIES_HZ = {'0.1hz': 0.1, '1hz': 1.0}


# -- comparison ---------------------------------------------------------------------------------

#: Cells off by more than this factor (either way) from the paper's are called disagreements;
#: a controller "much better" (or with "obvious" errors) is off by more than it from another.
FACTOR = 2.0


def metric_value(value: float | None, metric: str) -> float | None:
    """A Table 1 metric as a number; a step that never settles counts as ∞."""
    if value is None:
        return math.inf if metric == 'settling_time_ms' else None
    return float(value)


def table1_value(controller: str, env: str, metric: str) -> float | None:
    """The paper's Table 1 value; the friction reduction derived from its e_ss and
    :data:`STATIC_FRICTION_NM` (``100·(1 − e_ss/F_s)``)."""
    published = TABLE1.get(controller, {}).get(env, {})
    if metric == 'friction_reduction_pct':
        ess = published.get('ess_nm')
        return None if ess is None else 100.0 * (1.0 - ess / STATIC_FRICTION_NM)
    return published.get(metric)


def lowest(values: Mapping[str, float | None]) -> list[str]:
    """The controllers with the lowest value (ties kept; None ignored, ∞ never best)."""
    finite = {c: v for c, v in values.items() if v is not None and math.isfinite(v)}
    if not finite:
        return []
    best = min(finite.values())
    return [c for c, v in finite.items() if v <= best + 1e-9 * max(1.0, abs(best))]


def ratio(ours: float | None, theirs: float | None) -> float | None:
    """ours/theirs; None when either is missing or infinite or theirs is 0."""
    if ours is None or theirs is None or not math.isfinite(ours) or not math.isfinite(theirs) \
            or theirs == 0:
        return None
    return ours / theirs


def disagrees(ours: float | None, theirs: float | None) -> bool:
    """Off by more than :data:`FACTOR`, or settling (finite) where the other never settles."""
    if ours is None or theirs is None:
        return False
    if math.isinf(ours) or math.isinf(theirs):
        return math.isinf(ours) != math.isinf(theirs)
    if ours == 0 or theirs == 0:
        return ours != theirs
    return not 1.0 / FACTOR <= ours / theirs <= FACTOR


# -- Fig. 11: the statements, checked -----------------------------------------------------------

#: "almost identically": RMS errors within this factor of each other.
ALMOST_IDENTICAL = 1.5
#: "approaches a quarter period": a lag between these shares of the period.
QUARTER_PERIOD_SHARE = (0.15, 0.35)
#: The harmonic.json key of the statement's "at 1 Hz".
TDC_LAG_KEY = '1hz'


@dataclass(frozen=True)
class Verdict:
    """A statement checked on the runs: ``holds`` True or False with the measured numbers in
    ``detail``, or None (not checked) with what the check needs in ``detail``."""

    holds: bool | None
    detail: str


@dataclass(frozen=True)
class Statement:
    """One thing the paper states, in its words, and the check of it on a harmonic document
    (``{controller: {key: {rms_nm, lag_ms}}}``)."""

    quote: str
    check: Callable[[ByKeyDocument], Verdict]


def _rms(doc: ByKeyDocument, controller: str, key: str) -> float | None:
    return doc.get(controller, {}).get(key, {}).get('rms_nm')


def _label(key: str) -> str:
    return f'{FIG11_FREQUENCIES_HZ[key]:g} Hz'


def _adrc_laws(doc: ByKeyDocument) -> list[str]:
    return [c for c in ('adrc', 'pd_adrc') if c in doc]


def dlr_tracks_obviously_worse(doc: ByKeyDocument) -> Verdict:
    """Holds when DLR's RMS error is more than :data:`FACTOR` times the better of ADRC and
    PD-ADRC's at every frequency where all of them ran."""
    adrc_laws = _adrc_laws(doc)
    if 'dlr' not in doc or not adrc_laws:
        return Verdict(None, 'needs DLR and ADRC or PD-ADRC')
    ratios = {}
    for key in FIG11_FREQUENCIES_HZ:
        dlr = _rms(doc, 'dlr', key)
        best = [v for c in adrc_laws if (v := _rms(doc, c, key)) is not None and v > 0]
        if dlr is not None and len(best) == len(adrc_laws):
            ratios[key] = dlr / min(best)
    if not ratios:
        return Verdict(None, 'needs their RMS errors at the same frequency')
    names = ', '.join(TITLES[c] for c in adrc_laws)
    return Verdict(all(r > FACTOR for r in ratios.values()),
                   f'DLR RMS / best of {names} = '
                   + ', '.join(f'{r:.2f} at {_label(key)}' for key, r in ratios.items()))


def tdc_lags_a_quarter_period(doc: ByKeyDocument) -> Verdict:
    """Holds when TDC's lag at :data:`TDC_LAG_KEY` is within :data:`QUARTER_PERIOD_SHARE` of
    the period ``1/f``."""
    lag = doc.get('tdc', {}).get(TDC_LAG_KEY, {}).get('lag_ms')
    if lag is None:
        return Verdict(None, f'needs TDC at {_label(TDC_LAG_KEY)}')
    share = lag / (1e3 / FIG11_FREQUENCIES_HZ[TDC_LAG_KEY])  # of the period, both in ms
    low, high = QUARTER_PERIOD_SHARE
    return Verdict(low <= share <= high, f'TDC lag at {_label(TDC_LAG_KEY)} {lag:.0f} ms = '
                   f'{share:.2f} of the period')


def adrc_laws_track_alike_and_best(doc: ByKeyDocument) -> Verdict:
    """Holds when, at every frequency, PD-ADRC's RMS error is within :data:`ALMOST_IDENTICAL`
    of ADRC's and DLR's and TDC's (those that ran) exceed the worse of the two by more than
    :data:`FACTOR`."""
    if len(_adrc_laws(doc)) < 2:
        return Verdict(None, 'needs ADRC and PD-ADRC')
    others = [c for c in ('dlr', 'tdc') if c in doc]
    parts, holds = [], True
    for key in FIG11_FREQUENCIES_HZ:
        adrc, pd_adrc = _rms(doc, 'adrc', key), _rms(doc, 'pd_adrc', key)
        if adrc is None or pd_adrc is None:
            continue
        worst = max(adrc, pd_adrc)
        worse = [c for c in others if (_rms(doc, c, key) or 0.0) > FACTOR * worst]
        holds &= (1.0 / ALMOST_IDENTICAL <= pd_adrc / adrc <= ALMOST_IDENTICAL
                  and len(worse) == len(others))
        than = 'both' if len(others) == 2 else ', '.join(TITLES[c] for c in others)
        parts.append(f'{_label(key)}: PD-ADRC/ADRC RMS = {pd_adrc / adrc:.2f}' + (
            f', worse than {than} by > {FACTOR:g}×: '
            f'{", ".join(TITLES[c] for c in worse) or "none"}' if others else ''))
    if not parts:
        return Verdict(None, 'needs ADRC and PD-ADRC at the same frequency')
    return Verdict(holds, '; '.join(parts))


#: Fig. 11 (25 ± 20 Nm on the foam at 0.1 and 1 Hz): what the paper states, without numbers.
HARMONIC_STATEMENTS = (
    Statement('DLR shows obvious tracking errors at both frequencies.',
              dlr_tracks_obviously_worse),
    Statement("TDC's lag approaches a quarter period (250 ms) at 1 Hz.",
              tdc_lags_a_quarter_period),
    Statement('ADRC and PD-ADRC track almost identically and much better than DLR and TDC.',
              adrc_laws_track_alike_and_best),
)
