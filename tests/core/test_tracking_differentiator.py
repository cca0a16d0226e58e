"""fhan against both published forms; the tracking differentiator's step timing and derivative."""
from __future__ import annotations

import math

import numpy as np
import pytest

from ecat_arm_core.control.tracking_differentiator import TrackingDifferentiator, fhan


def _sign(x: float) -> float:
    return float(np.sign(x))


def fhan_1990(x1: float, x2: float, r: float, h: float) -> float:
    """Han's original piecewise form (paper eq. 15)."""
    d = r * h
    d0 = h * d
    y = x1 + h * x2
    a0 = math.sqrt(d * d + 8.0 * r * abs(y))
    a = x2 + (a0 - d) / 2.0 * _sign(y) if abs(y) > d0 else x2 + y / h
    return -r * _sign(a) if abs(a) > d else -r * a / d


def fhan_2009(x1: float, x2: float, r: float, h: float) -> float:
    """Han's 2009 branch-free form."""
    d = r * h * h
    a0 = h * x2
    y = x1 + a0
    a1 = math.sqrt(d * (d + 8.0 * abs(y)))
    a2 = a0 + _sign(y) * (a1 - d) / 2.0
    sy = (_sign(y + d) - _sign(y - d)) / 2.0
    a = (a0 + y - a2) * sy + a2
    sa = (_sign(a + d) - _sign(a - d)) / 2.0
    return -r * (a / d - _sign(a)) * sa - r * _sign(a)


def test_fhan_matches_both_published_forms_on_random_inputs():
    rng = np.random.default_rng(7)
    linear = saturated = 0
    for _ in range(5000):
        r = 10.0 ** rng.uniform(0, 7)
        h = 10.0 ** rng.uniform(-4, -1.5)
        # Scales around the linear zone |y| ~ r*h^2 so both branches are exercised.
        scale = r * h * h * 10.0 ** rng.uniform(-2, 3)
        x1 = scale * rng.standard_normal()
        x2 = scale / h * rng.standard_normal()
        value = fhan(x1, x2, r, h)
        assert value == pytest.approx(fhan_1990(x1, x2, r, h), rel=1e-9, abs=1e-9 * r)
        assert value == pytest.approx(fhan_2009(x1, x2, r, h), rel=1e-9, abs=1e-9 * r)
        if abs(value) < r * (1 - 1e-12):
            linear += 1
        else:
            saturated += 1
    assert linear > 500 and saturated > 500


def test_fhan_hand_values_linear_zone_and_saturation():
    # Linear zone: a = x2 + y/h, fhan = -r*a/(r*h) = -(2*x2/h + x1/h^2).
    assert fhan(1e-6, 0.0, 1.0, 0.01) == pytest.approx(-1e-6 / 0.01 ** 2, rel=1e-12)
    assert fhan(0.0, 1e-5, 1.0, 0.01) == pytest.approx(-2e-5 / 0.01, rel=1e-12)
    # Far away: full acceleration towards the origin.
    assert fhan(10.0, 0.0, 3.0, 0.01) == -3.0
    assert fhan(-10.0, 0.0, 3.0, 0.01) == 3.0


@pytest.mark.parametrize('step, r0', [(20.0, 1e4), (5.0, 2e5), (150.0, 2.4e6)])
def test_td_reaches_step_in_time_optimal_time(step, r0):
    h = 1e-3
    td = TrackingDifferentiator(h, r0, h)
    predicted = 2.0 * math.sqrt(step / r0)  # bang-bang double integrator, |accel| <= r0
    values = []
    for _ in range(int(predicted / h) + 40):
        values.append(td.update(step))
    values = np.array(values)
    arrived = np.nonzero(np.abs(values - step) > 1e-6 * step)[0][-1] + 1  # last sample away
    t_arrive = (arrived + 1) * h
    assert predicted - h <= t_arrive <= predicted + 4 * h
    assert np.max(values) <= step + r0 * h * h  # overshoot below one sample's acceleration
    assert abs(td.rate) < 1e-6 * step / h


def test_td_derivative_of_a_ramp_and_small_signal_pole():
    h, h0 = 1e-3, 3e-3
    td = TrackingDifferentiator(h, 1e6, h0, value=0.0)
    for k in range(400):
        td.update(50.0 * k * h)
    assert td.rate == pytest.approx(50.0, rel=1e-9)
    # Small steps stay in the linear zone: a double pole at -1/h0, i.e. at z = 1 - h/h0 in
    # discrete time, so the error obeys e[k+1] = 2 z e[k] - z^2 e[k-1].
    td.reset(0.0)
    errors = []
    for _ in range(60):
        td.update(1e-3)
        errors.append(1e-3 - td.value)
    z = 1.0 - h / h0
    for k in range(2, 59):
        assert errors[k + 1] == pytest.approx(2 * z * errors[k] - z * z * errors[k - 1],
                                              rel=1e-9, abs=1e-15)


def test_td_refuses_filter_factor_below_sample_time():
    with pytest.raises(ValueError, match='h0'):
        TrackingDifferentiator(1e-3, 1e4, 5e-4)
    with pytest.raises(ValueError, match='r0'):
        TrackingDifferentiator(1e-3, float('nan'), 1e-3)


def test_td_update_moves_the_value_with_the_old_rate_then_the_rate_with_fhan():
    td = TrackingDifferentiator(0.01, 50.0, 0.02, value=1.0, rate=2.0)
    assert (td.h, td.r0, td.h0, td.value, td.rate, td.accel) == (0.01, 50.0, 0.02, 1.0, 2.0, 0.0)
    fh = fhan(1.0 - 3.0, 2.0, 50.0, 0.02)
    assert td.update(3.0) == 1.0 + 0.01 * 2.0
    assert (td.rate, td.accel) == (2.0 + 0.01 * fh, fh)
    td.set_gains(80.0, 0.03)
    assert (td.r0, td.h0, td.value) == (80.0, 0.03, 1.02)
    fh2 = fhan(1.02 - 3.0, td.rate, 80.0, 0.03)
    rate = td.rate
    td.update(3.0)
    assert (td.value, td.rate, td.accel) == (1.02 + 0.01 * rate, rate + 0.01 * fh2, fh2)
    td.reset(5.0)
    assert (td.value, td.rate, td.accel) == (5.0, 0.0, 0.0)
    td.reset(5.0, -1.0)
    assert (td.value, td.rate) == (5.0, -1.0)


def test_fhan_is_zero_at_the_origin_and_odd():
    assert fhan(0.0, 0.0, 10.0, 0.01) == 0.0
    for x1, x2 in ((1e-4, 0.0), (0.0, -0.3), (5.0, 2.0), (-3e-4, 1e-2)):
        assert fhan(-x1, -x2, 10.0, 0.01) == -fhan(x1, x2, 10.0, 0.01)
    # On the edge of the linear zone |y| = r h^2 (sy = 1/2 there).
    d = 10.0 * 0.01 ** 2
    assert fhan(d, 0.0, 10.0, 0.01) == pytest.approx(fhan_2009(d, 0.0, 10.0, 0.01), rel=1e-12)
    assert fhan(-d, 0.0, 10.0, 0.01) == pytest.approx(fhan_2009(-d, 0.0, 10.0, 0.01), rel=1e-12)


@pytest.mark.parametrize('args, message', [
    ((1e-3, 0.0, 1e-3), r'^TD speed factor r0 must be positive and finite, got 0\.0$'),
    ((1e-3, math.inf, 1e-3), r'^TD speed factor r0 must be positive and finite, got inf$'),
    ((0.0, 1e4, 1e-3), r'^sample time h must be positive and finite, got 0\.0$'),
    ((math.nan, 1e4, 1e-3), r'^sample time h must be positive and finite, got nan$'),
    ((1e-3, 1e4, 9.9e-4), r'^TD filter factor h0=0\.00099 must be at least the sample time '
                          r'h=0\.001$'),
    ((1e-3, 1e4, math.inf), r'^TD filter factor h0=inf must be at least the sample time'),
])
def test_td_settings_are_refused_with_the_exact_reason(args, message):
    with pytest.raises(ValueError, match=message):
        TrackingDifferentiator(*args)
    # h0 equal to h, up to rounding, is allowed.
    TrackingDifferentiator(1e-3, 1e4, 1e-3 * (1 - 1e-10))
    td = TrackingDifferentiator(1e-3, 1e4, 1e-3)
    with pytest.raises(ValueError, match=r'^TD filter factor'):
        td.set_gains(1e4, 5e-4)
    assert (td.r0, td.h0) == (1e4, 1e-3)


def test_td_starts_at_rest_at_zero_and_accepts_h0_at_its_edge():
    td = TrackingDifferentiator(1e-3, 1e4, 1e-3 * (1.0 - 1e-9))
    assert (td.value, td.rate, td.accel) == (0.0, 0.0, 0.0)
    with pytest.raises(ValueError, match='h0'):
        TrackingDifferentiator(1e-3, 1e4, 1e-3 * (1.0 - 2e-9))
