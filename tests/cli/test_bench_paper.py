"""The paper's Fig. 11 statements as checks: each verdict on synthetic harmonic documents that
flip it, and the statements' frequencies against the bench's experiments."""
from __future__ import annotations

import pytest

from ecat_arm.analysis.bench import BENCHES, paper
from ecat_arm_core.config import load_experiment


def _doc(**rms_and_lag):
    """{controller: ((rms 0.1 Hz, lag 0.1 Hz), (rms 1 Hz, lag 1 Hz))} → a harmonic document."""
    return {c: {key: {'rms_nm': rms, 'lag_ms': lag} for key, (rms, lag)
                in zip(('0.1hz', '1hz'), values)} for c, values in rms_and_lag.items()}


def test_fig11_frequencies_are_the_harmonic_experiments():
    keys = dict(BENCHES['harmonic'])
    assert set(keys.values()) == set(paper.FIG11_FREQUENCIES_HZ)
    for experiment, key in keys.items():
        assert load_experiment(experiment).info['frequency'] == paper.FIG11_FREQUENCIES_HZ[key]


def test_each_statement_has_its_own_check():
    checks = [s.check for s in paper.HARMONIC_STATEMENTS]
    assert checks == [paper.dlr_tracks_obviously_worse, paper.tdc_lags_a_quarter_period,
                      paper.adrc_laws_track_alike_and_best]


ADRC = ((1.0, 300.0), (2.0, 300.0))
PD_ADRC = ((1.2, 100.0), (2.4, 80.0))


def test_dlr_obvious_errors_holds_beyond_the_factor_at_both_frequencies():
    verdict = paper.dlr_tracks_obviously_worse(
        _doc(dlr=((3.0, 70.0), (5.0, 15.0)), adrc=ADRC, pd_adrc=PD_ADRC))
    assert verdict.holds is True
    assert verdict.detail == ('DLR RMS / best of ADRC, PD-ADRC = 3.00 at 0.1 Hz, '
                              '2.50 at 1 Hz')


def test_dlr_obvious_errors_fails_when_one_frequency_is_within_the_factor():
    verdict = paper.dlr_tracks_obviously_worse(
        _doc(dlr=((3.0, 70.0), (3.9, 15.0)), adrc=ADRC, pd_adrc=PD_ADRC))
    assert verdict.holds is False
    assert verdict.detail.endswith('1.95 at 1 Hz')


def test_dlr_obvious_errors_compares_with_the_adrc_law_that_ran():
    verdict = paper.dlr_tracks_obviously_worse(_doc(dlr=((3.0, 70.0), (5.0, 15.0)),
                                                    pd_adrc=PD_ADRC))
    assert verdict.holds is True
    assert verdict.detail == 'DLR RMS / best of PD-ADRC = 2.50 at 0.1 Hz, 2.08 at 1 Hz'


def test_dlr_obvious_errors_not_checked_without_dlr_or_an_adrc_law():
    assert paper.dlr_tracks_obviously_worse(_doc(adrc=ADRC)).holds is None
    assert paper.dlr_tracks_obviously_worse(_doc(dlr=ADRC, pid=ADRC)).holds is None


@pytest.mark.parametrize('lag, holds', [(250.0, True), (150.0, True), (350.0, True),
                                        (149.0, False), (100.0, False), (400.0, False)])
def test_tdc_lag_holds_near_a_quarter_period(lag, holds):
    verdict = paper.tdc_lags_a_quarter_period(_doc(tdc=((4.0, 180.0), (16.0, lag))))
    assert verdict.holds is holds
    assert verdict.detail == f'TDC lag at 1 Hz {lag:.0f} ms = {lag / 1000.0:.2f} of the period'


def test_tdc_lag_is_a_share_of_the_statements_period(monkeypatch):
    monkeypatch.setitem(paper.FIG11_FREQUENCIES_HZ, '1hz', 2.0)
    verdict = paper.tdc_lags_a_quarter_period(_doc(tdc=((4.0, 180.0), (16.0, 125.0))))
    assert verdict.holds is True and verdict.detail.endswith('125 ms = 0.25 of the period')
    verdict = paper.tdc_lags_a_quarter_period(_doc(tdc=((4.0, 180.0), (16.0, 250.0))))
    assert verdict.holds is False and verdict.detail.endswith('= 0.50 of the period')


def test_tdc_lag_not_checked_without_tdc():
    verdict = paper.tdc_lags_a_quarter_period(_doc(dlr=ADRC))
    assert verdict.holds is None and verdict.detail == 'needs TDC at 1 Hz'


DLR = ((3.0, 70.0), (5.0, 15.0))
TDC = ((3.0, 180.0), (6.0, 175.0))


def test_adrc_laws_alike_and_best_holds():
    verdict = paper.adrc_laws_track_alike_and_best(
        _doc(tdc=TDC, dlr=DLR, adrc=ADRC, pd_adrc=PD_ADRC))
    assert verdict.holds is True
    assert verdict.detail == ('0.1 Hz: PD-ADRC/ADRC RMS = 1.20, worse than both by > 2×: '
                              'DLR, TDC; 1 Hz: PD-ADRC/ADRC RMS = 1.20, worse than both by '
                              '> 2×: DLR, TDC')


def test_adrc_laws_alike_fails_when_pd_adrc_differs_by_more_than_almost():
    verdict = paper.adrc_laws_track_alike_and_best(
        _doc(tdc=TDC, dlr=DLR, adrc=ADRC, pd_adrc=((1.2, 100.0), (3.1, 80.0))))
    assert verdict.holds is False
    assert '1 Hz: PD-ADRC/ADRC RMS = 1.55' in verdict.detail


def test_adrc_laws_best_fails_when_dlr_is_not_much_worse():
    verdict = paper.adrc_laws_track_alike_and_best(
        _doc(tdc=TDC, dlr=((3.0, 70.0), (4.7, 15.0)), adrc=ADRC, pd_adrc=PD_ADRC))
    assert verdict.holds is False
    assert verdict.detail.endswith('1 Hz: PD-ADRC/ADRC RMS = 1.20, worse than both by > 2×: '
                                   'TDC')


def test_adrc_laws_compared_with_the_one_other_law_that_ran():
    verdict = paper.adrc_laws_track_alike_and_best(_doc(tdc=TDC, adrc=ADRC, pd_adrc=PD_ADRC))
    assert verdict.holds is True
    assert verdict.detail.startswith('0.1 Hz: PD-ADRC/ADRC RMS = 1.20, worse than TDC by > 2×')


def test_adrc_laws_not_checked_without_both():
    verdict = paper.adrc_laws_track_alike_and_best(_doc(dlr=DLR, pd_adrc=PD_ADRC))
    assert verdict.holds is None and verdict.detail == 'needs ADRC and PD-ADRC'


def test_table1_friction_reduction_is_derived_from_the_papers_ess():
    assert paper.table1_value('pd_adrc', 'rigid', 'friction_reduction_pct') == pytest.approx(
        100.0 * (1.0 - 0.17 / 22.0))
    assert paper.table1_value('pid', 'rigid', 'ess_nm') is None
