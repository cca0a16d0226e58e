"""ecat_arm_core.metrics on hand-built series whose every metric is known exactly: the sample
that reaches each level, the band edge, the tail of each step, the truncated last step, the
window before the step, the lag of a delayed copy. Times are multiples of 0.5 s (binary-exact),
so the expected numbers are exact, not approximations."""
from __future__ import annotations

import math

import numpy as np
import pytest

from ecat_arm_core import metrics
from ecat_arm_core.metrics import (
    central_velocity,
    ensemble_step_metrics,
    hold_at,
    polishing_metrics,
    step_changes,
    step_info,
    step_metrics,
    tracking_metrics,
    worst_step,
)

DT = 0.5


def _t(n: int) -> np.ndarray:
    return np.arange(n) * DT


# -- step_info -------------------------------------------------------------------------------

def test_step_info_takes_the_first_samples_at_10_and_90_percent_the_peak_and_the_band_exit():
    # 10 % (1.0) and 90 % (9.0) reached exactly at samples 2 and 5; peak 10.5; the last sample
    # outside the 2 % band is 10.3 (sample 7), so it settles at sample 8.
    y = np.array([0.0, 0.5, 1.0, 5.0, 7.0, 9.0, 10.5, 10.3, 9.9, 10.1, 10.0, 10.0])
    rise, overshoot, settling = step_info(_t(12), y, 10.0)
    assert rise == 1.5                      # t[5] - t[2]
    assert overshoot == 5.0                 # 100 * 0.5 / 10
    assert settling == 4.0                  # t[8]


def test_step_info_of_a_negative_step_mirrors_the_positive_one():
    y = -np.array([0.0, 0.5, 1.0, 5.0, 7.0, 9.0, 10.5, 10.3, 9.9, 10.1, 10.0, 10.0])
    assert step_info(_t(12), y, -10.0) == (1.5, 5.0, 4.0)


def test_step_info_levels_just_missed_move_to_the_next_sample():
    y = np.array([0.0, 0.5, 0.999, 5.0, 7.0, 8.999, 9.5, 10.0, 10.0])
    rise, overshoot, settling = step_info(_t(9), y, 10.0)
    assert rise == 1.5                      # t[6] - t[3]
    assert overshoot == 0.0                 # never above 10
    assert settling == 3.5                  # 9.5 is 5 % off: settles at t[7]


def test_step_info_rise_limits_are_arguments():
    y = np.array([0.0, 2.0, 5.0, 8.0, 10.0, 10.0])
    assert step_info(_t(6), y, 10.0, rise_limits=(0.2, 0.8))[0] == 1.0   # t[3] - t[1]
    assert step_info(_t(6), y, 10.0, rise_limits=(0.5, 1.0))[0] == 1.0   # t[4] - t[2]


def test_settling_band_edge_counts_as_outside():
    # |y/yfinal - 1| >= threshold is outside: exactly on the edge (0.25) is not settled.
    y = np.array([0.0, 1.25, 1.0, 0.75, 1.0, 1.0])
    assert step_info(_t(6), y, 1.0, settling_threshold=0.25)[2] == 2.0  # after sample 3
    assert step_info(_t(6), y, 1.0, settling_threshold=0.2500001)[2] == 0.5  # after sample 0


def test_default_settling_band_is_2_percent():
    y = np.array([0.0, 10.19, 10.0, 10.0])    # 1.9 % off: inside the default band
    assert step_info(_t(4), y, 10.0)[2] == 0.5
    y = np.array([0.0, 10.21, 10.0, 10.0])    # 2.1 % off: outside
    assert step_info(_t(4), y, 10.0)[2] == 1.0
    assert metrics.SETTLING_THRESHOLD == 0.02 and metrics.TAIL_FRACTION == 0.5


def test_never_settled_never_risen_and_always_inside():
    t = _t(5)
    rise, overshoot, settling = step_info(t, np.array([0.0, 1.0, 2.0, 3.0, 4.0]), 10.0)
    assert math.isnan(rise) and overshoot == 0.0 and settling == math.inf
    # The last sample outside the band: settling is inf, not an index past the end.
    assert step_info(t, np.array([0.0, 10.0, 10.0, 10.0, 9.0]), 10.0)[2] == math.inf
    # Never outside the band (already there at the step instant): settled at t[0].
    t1 = t + 3.0
    assert step_info(t1, np.full(5, 10.0), 10.0) == (0.0, 0.0, 3.0)
    # Only the 90 % level missing.
    assert math.isnan(step_info(t, np.array([0.0, 5.0, 8.0, 8.5, 8.9]), 10.0)[0])


def test_overshoot_is_the_peak_excess_in_percent_of_the_final_value():
    y = np.array([0.0, 4.0, 5.0, 4.0, 4.0])
    assert step_info(_t(5), y, 4.0)[1] == 25.0
    assert step_info(_t(5), -y, -4.0)[1] == 25.0
    # Beyond the origin on the other side is no overshoot.
    assert step_info(_t(5), np.array([0.0, -9.0, 2.0, 4.0, 4.0]), 4.0)[1] == 0.0


@pytest.mark.parametrize('yfinal', [0.0, math.inf, math.nan])
def test_step_info_refuses_a_zero_or_non_finite_final_value(yfinal):
    with pytest.raises(ValueError, match='final value must be finite and non-zero'):
        step_info(_t(4), np.zeros(4), yfinal)


# -- step_changes and step_metrics -----------------------------------------------------------

def test_step_changes_are_the_indices_after_a_change_with_a_relative_tolerance():
    r = np.array([0.0, 0.0, 5.0, 5.0, 5.0, -5.0, -5.0])
    assert step_changes(r).tolist() == [2, 5]
    # The default tolerance is 1e-9 of the largest level (at least 1e-9).
    big = np.array([1e6, 1e6 + 1e-4, 1e6 + 1e-4, 1e6 + 2e-3])
    assert step_changes(big).tolist() == [3]
    small = np.array([0.0, 5e-10, 5e-10, 2e-9])
    assert step_changes(small).tolist() == [3]
    assert step_changes(small, tolerance=1e-10).tolist() == [1, 3]
    assert step_changes(np.array([0.0, 1.0, 1.5]), tolerance=0.5).tolist() == [1]


def _square(levels: list[float], lengths: list[int], y_of_step) -> tuple:
    """Reference through ``levels`` (``lengths`` samples each) and a response: y_of_step(i, n)
    gives the n samples of step i (step 0 is the initial level, no step)."""
    r = np.concatenate([np.full(n, lv) for lv, n in zip(levels, lengths)])
    y = np.concatenate([y_of_step(i, n) for i, n in enumerate(lengths)])
    return _t(r.size), y, r


def test_ess_is_the_mean_error_over_the_last_tail_fraction_of_each_step():
    # One step of 9 samples (ts = 0 .. 4 s) toward 10 with errors 8, 7, ..., 0: the last
    # quarter (ts >= 3 s) holds the errors 2, 1, 0.
    errors = np.arange(8.0, -1.0, -1.0)
    t, y, r = _square([0.0, 10.0], [3, 9], lambda i, n: np.zeros(n) if i == 0 else 10.0 - errors)
    assert step_metrics(t, y, r, tail_fraction=0.25).ess == 1.0          # mean(2, 1, 0)
    assert step_metrics(t, y, r, tail_fraction=0.75).ess == 3.0          # mean(6 .. 0)
    assert step_metrics(t, y, r, tail_fraction=1.0).ess == 4.0           # every sample
    assert step_metrics(t, y, r).ess == 2.0                              # default: mean(4 .. 0)


def test_ess_averages_absolute_errors_above_and_below():
    t, y, r = _square([0.0, 10.0], [3, 5],
                      lambda i, n: np.zeros(n) if i == 0 else np.array([0.0, 5.0, 12.0, 7.0, 11.0]))
    # Tail: ts >= 1 s: |10 - 12|, |10 - 7|, |10 - 11| -> 2.0
    assert step_metrics(t, y, r).ess == 2.0


def test_truncated_last_step_is_dropped_below_min_step_fraction_of_the_median():
    def flat(i, n):
        return np.full(n, [0.0, 10.0, 0.0, 10.0][i])
    # Closed steps of 11 samples last 5 s; a last step of 10 samples lasts 4.5 s = 0.9 * 5: kept.
    t, y, r = _square([0.0, 10.0, 0.0, 10.0], [4, 11, 11, 10], flat)
    assert [s.t_step for s in step_metrics(t, y, r).steps] == [2.0, 7.5, 13.0]
    # 9 samples (4 s) is short: dropped.
    t, y, r = _square([0.0, 10.0, 0.0, 10.0], [4, 11, 11, 9], flat)
    m = step_metrics(t, y, r)
    assert [s.t_step for s in m.steps] == [2.0, 7.5]
    assert [s.setpoint for s in m.steps] == [10.0, 0.0]
    # ... unless the fraction asks for less.
    assert len(step_metrics(t, y, r, min_step_fraction=0.8).steps) == 3
    assert len(step_metrics(t, y, r, min_step_fraction=0.81).steps) == 2


def test_only_step_counts_however_short():
    t, y, r = _square([0.0, 10.0], [20, 3], lambda i, n: np.full(n, 10.0 * i))
    m = step_metrics(t, y, r)
    assert [s.t_step for s in m.steps] == [10.0]


def test_truncation_uses_the_median_of_the_closed_steps():
    def flat(i, n):
        return np.full(n, 10.0 * (i % 2))
    # Closed steps last 2, 9 and 10 s (median 9 s); a last step of 8.5 s (>= 8.1) stays, though
    # it is shorter than their mean.
    t, y, r = _square([0.0, 10.0, 0.0, 10.0, 0.0], [2, 5, 19, 21, 18], flat)
    assert len(step_metrics(t, y, r).steps) == 4
    # 8 s < 8.1 s: dropped.
    t, y, r = _square([0.0, 10.0, 0.0, 10.0, 0.0], [2, 5, 19, 21, 17], flat)
    assert len(step_metrics(t, y, r).steps) == 3


def test_initial_level_is_the_mean_over_the_window_before_the_step():
    # Before the step: ..., 3.0, 1.0, 2.0 (samples at -1.5, -1.0, -0.5 s from the step).
    before = np.array([100.0, 3.0, 1.0, 2.0])
    t, y, r = _square([0.0, 10.0], [4, 4], lambda i, n: before if i == 0 else np.full(n, 10.0))
    # Window 1.0 s: the samples at -1.0 and -0.5 s (the edge included).
    assert step_metrics(t, y, r, initial_window=1.0).steps[0].initial == 1.5
    assert step_metrics(t, y, r, initial_window=1.5).steps[0].initial == 2.0
    # Narrower than a sample: the last sample before the step.
    assert step_metrics(t, y, r, initial_window=0.25).steps[0].initial == 2.0
    # The default, 0.01 s, is narrower than these samples too.
    assert step_metrics(t, y, r).steps[0].initial == 2.0


def test_step_metrics_measure_from_the_initial_level():
    # From y0 = 2 toward 12 (the reference level): 10 % at 3, 90 % at 11.
    y = [np.full(3, 2.0), np.array([2.0, 3.0, 7.0, 11.0, 12.0, 12.0])]
    t, y, r = _square([2.0, 12.0], [3, 6], lambda i, n: y[i])
    step = step_metrics(t, y, r).steps[0]
    assert (step.t_step, step.initial, step.setpoint) == (1.5, 2.0, 12.0)
    assert step.rise_time == 1.0                     # ts 1.5 - 0.5
    assert step.settling_time == 2.0                 # 11 is 10 % of the step off; settles at 2 s
    assert step.overshoot_pct == 0.0
    assert step.ess == 1.0 / 3.0                     # ts >= 1.25: |12 - 11|, 0, 0


def test_means_over_steps_and_the_friction_reduction():
    def response(i, n):
        return [np.zeros(n), np.array([0.0, 10.0, 9.0, 9.0]), np.array([10.0, 0.0, 1.0, 3.0])][i]
    t, y, r = _square([0.0, 10.0, 0.0], [2, 4, 4], response)
    m = step_metrics(t, y, r, static_friction=4.0)
    assert [s.ess for s in m.steps] == [1.0, 2.0]    # tails ts >= 0.75 s: (1, 1), (1, 3)
    assert m.ess == 1.5
    assert m.friction_reduction_pct == 100.0 * (1.0 - 1.5 / 4.0)
    assert m.rise_time == np.mean([s.rise_time for s in m.steps])
    assert m.settling_time == np.mean([s.settling_time for s in m.steps])
    assert m.overshoot_pct == np.mean([s.overshoot_pct for s in m.steps])
    assert [s.overshoot_pct for s in m.steps] == [0.0, 0.0]
    assert step_metrics(t, y, r).friction_reduction_pct is None


def test_a_step_to_the_level_it_started_from_is_skipped():
    # The response already sits at the new reference level: no step in its frame.
    def response(i, n):
        return [np.full(n, 10.0), np.full(n, 10.0), np.array([10.0, 5.0, 0.0, 0.0])][i]
    t, y, r = _square([0.0, 10.0, 0.0], [3, 4, 4], response)
    assert [s.t_step for s in step_metrics(t, y, r).steps] == [3.5]
    t, y, r = _square([0.0, 10.0], [3, 4], response)
    with pytest.raises(ValueError, match='no complete step'):
        step_metrics(t, y, r)


@pytest.mark.parametrize('kwargs, message', [
    (dict(tail_fraction=0.0), 'tail_fraction'), (dict(tail_fraction=1.01), 'tail_fraction'),
    (dict(static_friction=0.0), 'static friction must be positive'),
    (dict(static_friction=-22.0), 'static friction must be positive')])
def test_step_metrics_refuses_bad_arguments(kwargs, message):
    t, y, r = _square([0.0, 10.0], [3, 4], lambda i, n: np.full(n, 10.0 * i))
    with pytest.raises(ValueError, match=message):
        step_metrics(t, y, r, **kwargs)


def test_series_checks():
    t = _t(3)
    assert step_metrics(t, np.array([0.0, 1.0, 1.0]), np.array([0.0, 1.0, 1.0])).ess == 0.0
    with pytest.raises(ValueError, match='at least 3 samples'):
        step_metrics(t[:2], t[:2], np.array([0.0, 1.0]))
    with pytest.raises(ValueError, match='1-D time series'):
        step_metrics(np.zeros((3, 3)), np.zeros((3, 3)), np.zeros((3, 3)))
    with pytest.raises(ValueError, match='does not match time'):
        step_metrics(t, np.zeros(4), np.zeros(3))
    with pytest.raises(ValueError, match='does not match time'):
        step_metrics(t, np.zeros(3), np.zeros(4))
    with pytest.raises(ValueError, match='NaN or inf'):
        step_metrics(t, np.array([0.0, math.inf, 1.0]), np.array([0.0, 1.0, 1.0]))
    with pytest.raises(ValueError, match='NaN or inf'):
        step_metrics(t, np.array([0.0, 1.0, 1.0]), np.array([0.0, math.nan, 1.0]))
    with pytest.raises(ValueError, match='strictly increasing'):
        step_metrics(np.array([0.0, 0.5, 0.5]), np.zeros(3), np.array([0.0, 1.0, 1.0]))
    with pytest.raises(ValueError, match='strictly increasing'):
        step_metrics(np.array([0.0, math.inf, 2.0]), np.zeros(3), np.array([0.0, 1.0, 1.0]))


# -- ensemble and worst step -----------------------------------------------------------------

def test_ensemble_means_like_steps_over_the_shortest_and_their_initial_levels():
    # Two 0 -> 10 steps (5 and 4 samples) and one 10 -> 0 step; the ensemble of the rising
    # steps is their sample-wise mean over 4 samples, from the mean of their initial levels.
    rise1 = np.array([0.0, 6.0, 10.0, 10.0, 10.0])
    rise2 = np.array([2.0, 8.0, 12.0, 10.0])
    fall = np.array([10.0, 4.0, 0.0, 0.0, 0.0])
    parts = [np.zeros(2), rise1, fall, rise2, fall]
    t, y, r = _square([0.0, 10.0, 0.0, 10.0, 0.0], [2, 5, 5, 4, 5], lambda i, n: parts[i])
    m = ensemble_step_metrics(t, y, r, initial_window=0.25, static_friction=2.0)
    rising, falling = m.steps
    assert (rising.t_step, rising.setpoint, rising.initial) == (1.0, 10.0, 0.0)
    assert (falling.t_step, falling.setpoint, falling.initial) == (3.5, 0.0, 10.0)
    # Rising mean: 1, 7, 11, 10 from y0 = (0 + 0) / 2 = 0: 10 % at sample 0, 90 % at sample 2.
    assert rising.rise_time == 1.0
    assert rising.overshoot_pct == 10.0
    assert rising.settling_time == 1.5
    assert rising.ess == 0.5                          # tail ts >= 0.75: |10 - 11|, 0
    assert falling.ess == 0.0
    assert falling.rise_time == 0.5
    assert m.ess == 0.25 and m.friction_reduction_pct == 100.0 * (1.0 - 0.25 / 2.0)
    assert m.rise_time == 0.75
    # Per step, the second rise overshoots by 20 % (its peak 12); the mean by 10 %.
    per_step = step_metrics(t, y, r, initial_window=0.25)
    assert [s.overshoot_pct for s in per_step.steps] == [0.0, 0.0, 20.0, 0.0]


def test_ensemble_initial_level_is_the_mean_of_its_members():
    parts = [np.full(2, 1.0), np.full(4, 10.0), np.full(4, 3.0), np.full(4, 10.0),
             np.full(4, 0.0)]
    t, y, r = _square([0.0, 10.0, 0.0, 10.0, 0.0], [2, 4, 4, 4, 4], lambda i, n: parts[i])
    m = ensemble_step_metrics(t, y, r, initial_window=0.25)
    assert [s.initial for s in m.steps] == [2.0, 10.0]   # (1 + 3) / 2; both falls from 10
    assert [s.t_step for s in m.steps] == [1.0, 3.0]


def test_ensemble_of_one_step_of_each_kind_is_the_per_step_result():
    parts = [np.zeros(2), np.array([0.0, 6.0, 10.0, 9.0]), np.array([10.0, 3.0, 1.0, 0.0])]
    t, y, r = _square([0.0, 10.0, 0.0], [2, 4, 4], lambda i, n: parts[i])
    assert ensemble_step_metrics(t, y, r) == step_metrics(t, y, r)


def test_ensemble_keeps_the_steps_step_metrics_measures():
    # The truncated last step is left out of the ensemble too.
    parts = [np.zeros(2), np.full(5, 10.0), np.zeros(5), np.array([0.0, 20.0])]
    t, y, r = _square([0.0, 10.0, 0.0, 10.0], [2, 5, 5, 2], lambda i, n: parts[i])
    m = ensemble_step_metrics(t, y, r)
    assert [s.t_step for s in m.steps] == [1.0, 3.5]
    assert m.overshoot_pct == 0.0


def test_worst_step_is_each_metrics_own_maximum_and_nan_when_a_level_is_missed():
    steps = (metrics.StepResponse(0.0, 0.0, 1.0, 0.2, 5.0, 0.9, 0.1),
             metrics.StepResponse(1.0, 1.0, 0.0, 0.3, 2.0, 1.1, 0.05))
    m = metrics.StepMetrics(0.25, 3.5, 1.0, 0.075, None, steps)
    worst = worst_step(m)
    assert (worst.rise_time, worst.overshoot_pct, worst.settling_time, worst.ess) \
        == (0.3, 5.0, 1.1, 0.1)
    assert all(math.isnan(v) for v in (worst.t_step, worst.initial, worst.setpoint))
    nan_step = metrics.StepResponse(2.0, 0.0, 1.0, math.nan, 0.0, math.inf, 0.0)
    worst = worst_step(metrics.StepMetrics(0.0, 0.0, 0.0, 0.0, None, steps + (nan_step,)))
    assert math.isnan(worst.rise_time) and worst.settling_time == math.inf


# -- tracking --------------------------------------------------------------------------------

def _sine(n: int, shift: int, dt: float = 1e-3) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    t = np.arange(n) * dt

    def signal(s: np.ndarray) -> np.ndarray:
        return np.sin(2 * np.pi * 2.0 * s) + 0.3 * np.sin(2 * np.pi * 5.0 * s)
    return t, signal(t - shift * dt), signal(t)


@pytest.mark.parametrize('shift', [37, -12, 0, 1, -1])
def test_lag_of_a_delayed_copy_is_its_delay_to_the_sample(shift):
    t, y, r = _sine(2000, shift)
    m = tracking_metrics(t, y, r, max_lag=0.1)
    assert m.lag == pytest.approx(shift * 1e-3, abs=1e-6)
    assert m.rms == math.sqrt(float(np.mean((r - y) ** 2)))


def test_lag_between_samples_comes_from_the_parabola_through_the_peak():
    t = np.arange(3000) * 1e-3
    delay = 0.0204
    r = np.sin(2 * np.pi * 1.0 * t)
    y = np.sin(2 * np.pi * 1.0 * (t - delay))
    lag = tracking_metrics(t, y, r, max_lag=0.2).lag
    assert lag == pytest.approx(delay, abs=5e-5)
    assert abs(lag - 0.020) > 2e-4                     # not the nearest sample


def test_lag_is_searched_within_max_lag_only():
    t, y, r = _sine(2000, 40)
    # Within +-20 ms the best correlation is at the edge of the search.
    assert tracking_metrics(t, y, r, max_lag=0.02).lag == pytest.approx(0.02, abs=1e-9)
    assert tracking_metrics(t, y, r, max_lag=0.05).lag == pytest.approx(0.04, abs=1e-6)


def test_lag_search_is_at_most_half_the_record():
    t, y, r = _sine(41, 15)
    # 41 samples: shifts up to 20; the true 15 is found with a max_lag far beyond the record.
    assert tracking_metrics(t, y, r, max_lag=10.0).lag == pytest.approx(0.015, abs=1e-4)


def test_tracking_metrics_refuses_a_bad_max_lag_and_bad_series():
    t, y, r = _sine(100, 0)
    with pytest.raises(ValueError, match='max_lag must be positive'):
        tracking_metrics(t, y, r, max_lag=0.0)
    with pytest.raises(ValueError, match='does not match'):
        tracking_metrics(t, y[:-1], r)


def test_overlap_correlation_is_one_at_the_delay_of_a_delayed_copy():
    rng = np.random.default_rng(4)
    base = rng.standard_normal(300)
    r = base[50:250]
    y = base[40:240]  # y[k + 10] = r[k]
    shifts = np.arange(-20, 21)
    cross = np.array([np.dot(y[max(s, 0):200 + min(s, 0)], r[max(-s, 0):200 - max(s, 0)])
                      for s in shifts])
    corr = metrics._overlap_correlation(y, r, shifts, cross)
    assert int(shifts[np.argmax(corr)]) == 10
    assert corr[shifts.tolist().index(10)] == pytest.approx(1.0, abs=1e-12)
    for s, c in zip(shifts, corr):
        ys = y[max(s, 0):200 + min(s, 0)]
        rs = r[max(-s, 0):200 - max(s, 0)]
        assert c == pytest.approx(np.corrcoef(ys, rs)[0, 1], abs=1e-9)


# -- polishing -------------------------------------------------------------------------------

def test_central_velocity_is_exact_on_a_quadratic_and_one_sided_at_the_ends():
    t = np.arange(10) * 0.01
    x = 3.0 * t * t
    v = central_velocity(t, x, window=0.04)              # w = 2 samples
    np.testing.assert_allclose(v[2:-2], 6.0 * t[2:-2], rtol=1e-12, atol=1e-12)
    assert v[0] == pytest.approx((x[2] - x[0]) / 0.02, rel=1e-12)
    assert v[1] == pytest.approx((x[3] - x[0]) / 0.03, rel=1e-12)
    assert v[-1] == pytest.approx((x[9] - x[7]) / 0.02, rel=1e-12)
    assert v[-2] == pytest.approx((x[9] - x[6]) / 0.03, rel=1e-12)
    # At least one sample each side however narrow the window.
    np.testing.assert_allclose(central_velocity(t, x, window=0.0)[1:-1], 6.0 * t[1:-1],
                               rtol=1e-12, atol=1e-12)
    # 0.05 s rounds to w = 2 (2.5 -> 2, ties to even), 0.07 s to w = 4 (3.5 -> 4).
    np.testing.assert_array_equal(central_velocity(t, x, window=0.05), v)
    assert central_velocity(t, x, window=0.07)[4] == pytest.approx((x[8] - x[0]) / 0.08)


def test_polishing_metrics_are_the_max_and_mean_absolute_errors():
    t = np.arange(6) * 0.5
    fz = np.array([-20.0, -21.0, -19.5, -20.0, -22.0, -20.0])
    x_ref = np.zeros(6)
    x = np.array([0.0, 0.001, -0.003, 0.0, 0.0, 0.002])
    m = polishing_metrics(t, fz, -20.0, t, x, x_ref, velocity_window=1.0)
    assert (m.fz_max, m.fz_mean) == (2.0, 3.5 / 6)
    assert (m.x_max, m.x_mean) == (0.003, 0.006 / 6)
    v = central_velocity(t, x, 1.0)
    assert (m.vx_max, m.vx_mean) == (float(np.max(np.abs(v))), float(np.mean(np.abs(v))))
    assert m.vx_max == pytest.approx(0.004, rel=1e-12)   # (-0.003 - 0.001) / 1 s at sample 1
    # The velocity reference is the reference's own derivative.
    moving = polishing_metrics(t, fz, -20.0, t, x_ref + 2.0 * t, 2.0 * t, velocity_window=1.0)
    assert (moving.x_max, moving.vx_max) == (0.0, 0.0)


def test_polishing_metrics_take_the_force_and_pose_series_separately():
    t_force = np.arange(4) * 0.5
    t_pose = np.arange(5) * 0.25
    m = polishing_metrics(t_force, np.array([1.0, 2.0, 3.0, 2.0]), 2.0, t_pose,
                          np.zeros(5), np.zeros(5))
    assert (m.fz_max, m.fz_mean) == (1.0, 0.5)
    with pytest.raises(ValueError, match='desired force must be finite'):
        polishing_metrics(t_pose, np.zeros(5), math.nan, t_pose, np.zeros(5), np.zeros(5))
    with pytest.raises(ValueError, match='does not match'):
        polishing_metrics(t_force, np.zeros(5), 0.0, t_pose, np.zeros(5), np.zeros(5))
    with pytest.raises(ValueError, match='does not match'):
        polishing_metrics(t_pose, np.zeros(5), 0.0, t_pose, np.zeros(5), np.zeros(4))


def test_velocity_window_default_is_20_ms():
    t = np.arange(40) * 0.001
    x = np.where(t < 0.02, 0.0, 1e-3)
    x_ref = np.zeros(40)
    m = polishing_metrics(t, np.zeros(40), 0.0, t, x, x_ref)
    # w = 10 samples: a 1 mm jump seen over 20 ms, 0.05 m/s.
    assert m.vx_max == pytest.approx(0.05, rel=1e-12)
    assert metrics.VELOCITY_WINDOW == 0.02


def test_hold_at_holds_each_value_from_its_stamp():
    held = hold_at(np.array([0.0, 1.0, 2.0]), np.array([5.0, 25.0, 7.0]),
                   np.array([-0.5, 0.0, 0.999, 1.0, 1.5, 2.0, 9.0]))
    np.testing.assert_array_equal(held, [5.0, 5.0, 5.0, 25.0, 25.0, 7.0, 7.0])


# -- the arguments reach where they act, the messages are exact ------------------------------

def test_step_metrics_pass_the_settling_band_to_each_step():
    t, y, r = _square([0.0, 1.0], [3, 6], lambda i, n: np.zeros(n) if i == 0
                      else np.array([0.0, 1.25, 1.0, 0.75, 1.0, 1.0]))
    assert step_metrics(t, y, r, settling_threshold=0.25).steps[0].settling_time == 2.0
    assert step_metrics(t, y, r, settling_threshold=0.3).steps[0].settling_time == 0.5
    assert step_metrics(t, y, r).steps[0].settling_time == 2.0


def test_static_friction_below_one_newton_metre_is_allowed():
    t, y, r = _square([0.0, 10.0], [3, 4], lambda i, n: np.full(n, 10.0 * i - 0.1 * i))
    m = step_metrics(t, y, r, static_friction=0.5)
    assert m.ess == pytest.approx(0.1, abs=1e-12)
    assert m.friction_reduction_pct == pytest.approx(80.0, abs=1e-9)


def test_messages_name_the_problem_exactly():
    t = _t(4)
    with pytest.raises(ValueError, match=r'^the reference never changes: no step to measure$'):
        step_metrics(t, t, np.full(4, 5.0))
    with pytest.raises(ValueError, match=r'^no complete step in the data$'):
        step_metrics(t, np.full(4, 5.0), np.array([0.0, 0.0, 5.0, 5.0]))
    with pytest.raises(ValueError, match=r'^tail_fraction must be in \(0, 1\], got 0\.0$'):
        step_metrics(t, t, np.array([0.0, 0.0, 5.0, 5.0]), tail_fraction=0.0)
    with pytest.raises(ValueError, match=r'^static friction must be positive, got -1\.0$'):
        step_metrics(t, t, np.array([0.0, 0.0, 5.0, 5.0]), static_friction=-1.0)
    with pytest.raises(ValueError, match=r'^need a 1-D time series of at least 3 samples, '
                                         r'got shape \(2,\)$'):
        step_metrics(t[:2], t[:2], t[:2])
    with pytest.raises(ValueError, match=r'^signal of shape \(3,\) does not match time of shape '
                                         r'\(4,\)$'):
        step_metrics(t, t[:3], t)
    with pytest.raises(ValueError, match=r'^signal contains NaN or inf$'):
        step_metrics(t, np.array([0.0, math.nan, 1.0, 1.0]), t)
    with pytest.raises(ValueError, match=r'^time must be finite and strictly increasing$'):
        step_metrics(t[::-1], t, t)
    with pytest.raises(ValueError, match=r'^final value must be finite and non-zero, got 0\.0$'):
        step_info(t, t, 0.0)
    with pytest.raises(ValueError, match=r'^max_lag must be positive, got -1\.0$'):
        tracking_metrics(t, t, t, max_lag=-1.0)
    with pytest.raises(ValueError, match=r'^desired force must be finite, got inf$'):
        polishing_metrics(t, t, math.inf, t, t, t)


def test_ensemble_passes_every_argument_to_the_per_step_measurement():
    parts = [np.zeros(2), np.array([0.0, 1.25, 1.0, 0.75, 1.0, 1.0]),
             np.array([1.0, 0.0, 0.0, 0.0, 0.0, 0.0]), np.array([1.0, 1.0, 1.0])]
    t, y, r = _square([0.0, 1.0, 0.0, 1.0], [2, 6, 6, 3], lambda i, n: parts[i])
    with pytest.raises(ValueError, match='static friction must be positive'):
        ensemble_step_metrics(t, y, r, static_friction=-1.0)
    # The band, the tail and the window act on the ensemble as on each step.
    m = ensemble_step_metrics(t, y, r, settling_threshold=0.25, tail_fraction=0.25,
                              initial_window=1.0)
    rising = m.steps[0]
    assert rising.settling_time == 2.0 and rising.ess == 0.0
    assert ensemble_step_metrics(t, y, r, tail_fraction=1.0).steps[0].ess == \
        pytest.approx((1.0 + 0.25 + 0.0 + 0.25 + 0.0 + 0.0) / 6)
    # The window before the first step reaches back 2 samples: mean(0, 0) either way; before
    # the fall it averages 1.0 and 1.0.
    assert [s.initial for s in m.steps] == [0.0, 1.0]
    # min_step_fraction keeps (0.1) or drops (default) the 3-sample last step.
    kept = ensemble_step_metrics(t, y, r, min_step_fraction=0.1)
    assert [s.t_step for s in kept.steps] == [1.0, 4.0]
    # Both rises over 3 samples: mean (0.5, 1.125, 1.0), against 25 % for the first alone.
    assert (kept.steps[0].overshoot_pct, kept.steps[0].settling_time) == (12.5, 1.0)
    assert m.steps[0].overshoot_pct == 25.0
    per_step = step_metrics(t, y, r, min_step_fraction=0.1)
    assert len(per_step.steps) == 3 and len(step_metrics(t, y, r).steps) == 2


def test_like_steps_are_those_with_the_same_initial_and_final_reference_levels():
    # 0 -> 10 and 5 -> 10 are different kinds although they end at the same level.
    parts = [np.zeros(3), np.full(4, 10.0), np.full(4, 5.0), np.full(4, 10.0), np.zeros(4)]
    t, y, r = _square([0.0, 10.0, 5.0, 10.0, 0.0], [3, 4, 4, 4, 4], lambda i, n: parts[i])
    m = ensemble_step_metrics(t, y, r)
    assert [(s.t_step, s.initial, s.setpoint) for s in m.steps] == \
        [(1.5, 0.0, 10.0), (3.5, 10.0, 5.0), (5.5, 5.0, 10.0), (7.5, 10.0, 0.0)]


def test_hold_at_returns_floats_and_never_reads_past_the_last_stamp():
    held = hold_at([0.0, 1.0], [5, 25], [0.5, 1.0, 7.0])
    assert held.dtype == np.float64 and held.tolist() == [5.0, 25.0, 25.0]


def test_tracking_lag_default_search_is_one_second():
    t = np.arange(1000) * 0.01
    base = np.random.default_rng(9).standard_normal(1200)
    r, y = base[150:1150], base[0:1000]  # y[k + 150] = r[k]: y lags 1.5 s
    assert tracking_metrics(t, y, r, max_lag=2.0).lag == pytest.approx(1.5, abs=1e-4)
    assert abs(tracking_metrics(t, y, r).lag) <= 1.0


def test_tracking_lag_interpolates_next_to_the_ends_of_the_search_and_not_at_them():
    t = np.arange(4000) * 1e-3
    r = np.sin(2 * np.pi * 1.0 * t)
    for delay, max_lag in ((0.3e-3, 1e-3), (1.3e-3, 2e-3), (-1.3e-3, 2e-3)):
        y = np.sin(2 * np.pi * 1.0 * (t - delay))
        lag = tracking_metrics(t, y, r, max_lag=max_lag).lag
        assert lag == pytest.approx(delay, abs=2e-5), (delay, max_lag)
    # At the ends of the search (true lag beyond it) the end itself, not an interpolation.
    y = np.sin(2 * np.pi * 1.0 * (t + 0.040))
    assert tracking_metrics(t, y, r, max_lag=0.02).lag == pytest.approx(-0.02, abs=1e-12)
    y = np.sin(2 * np.pi * 1.0 * (t - 0.040))
    assert tracking_metrics(t, y, r, max_lag=0.02).lag == pytest.approx(0.02, abs=1e-12)


def test_every_series_is_checked():
    t = _t(4)
    bad = np.array([0.0, math.nan, 1.0, 1.0])
    with pytest.raises(ValueError, match='NaN or inf'):
        tracking_metrics(t, t, bad)
    with pytest.raises(ValueError, match='NaN or inf'):
        tracking_metrics(t, bad, t)
    with pytest.raises(ValueError, match='does not match'):
        tracking_metrics(t, t, t[:3])
    with pytest.raises(ValueError, match='NaN or inf'):
        polishing_metrics(t, t, 0.0, t, bad, t)
    with pytest.raises(ValueError, match='NaN or inf'):
        polishing_metrics(t, t, 0.0, t, t, bad)
    with pytest.raises(ValueError, match='NaN or inf'):
        polishing_metrics(t, bad, 0.0, t, t, t)
    with pytest.raises(ValueError, match='strictly increasing'):
        polishing_metrics(t[::-1], t, 0.0, t, t, t)
