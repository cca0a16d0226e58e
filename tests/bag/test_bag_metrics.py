"""ecat_arm_core.metrics against python-control's step_info and analytic responses."""
from __future__ import annotations

import math

import control
import numpy as np
import pytest
from scipy.optimize import brentq

from ecat_arm_core import metrics

DT = 1e-3


def second_order(t, wn, zeta):
    wd = wn * math.sqrt(1 - zeta**2)
    return 1 - np.exp(-zeta * wn * t) * (np.cos(wd * t) + zeta / math.sqrt(1 - zeta**2)
                                         * np.sin(wd * t))


@pytest.mark.parametrize('yfinal, shape', [(1.0, 'under'), (-20.0, 'under'), (20.0, 'first'),
                                           (5.0, 'slow')])
def test_step_info_equals_python_control(yfinal, shape):
    t = np.arange(0, 2, DT)
    if shape == 'under':
        y = yfinal * second_order(t, 25.0, 0.3)
    elif shape == 'first':
        y = yfinal * (1 - np.exp(-t / 0.08))
    else:
        y = yfinal * (1 - np.exp(-t / 0.4)) + 0.01 * np.sin(40 * t)
    ours = metrics.step_info(t, y, yfinal)
    ref = control.step_info(y, t, yfinal=yfinal)
    assert ours == pytest.approx((ref['RiseTime'], ref['Overshoot'], ref['SettlingTime']),
                                 abs=1e-12)


def test_step_info_is_nan_or_inf_where_python_control_cannot_answer():
    t = np.arange(0, 1, DT)
    rise, overshoot, settling = metrics.step_info(t, 0.5 * (1 - np.exp(-t / 0.1)), 1.0)
    assert math.isnan(rise) and overshoot == 0.0 and settling == math.inf


def _square_wave_response(t, low, high, period, response):
    """Reference square wave starting low, and the response to each of its steps."""
    r = np.where((t % period) < period / 2, low, high)
    y = np.full_like(t, low)
    edges = np.flatnonzero(np.diff(r)) + 1
    for a, b in zip(edges, list(edges[1:]) + [t.size]):
        y[a:b] = r[a - 1] + (r[a] - r[a - 1]) * response(t[a:b] - t[a])
    return r, y


def test_square_wave_of_first_order_steps_gives_the_analytic_times():
    tau = 0.05
    t = np.arange(0, 6, DT)
    r, y = _square_wave_response(t, 5.0, 25.0, 2.0, lambda s: 1 - np.exp(-s / tau))
    m = metrics.step_metrics(t, y, r, static_friction=22.0)
    assert len(m.steps) == 5
    assert [s.setpoint for s in m.steps] == [25.0, 5.0, 25.0, 5.0, 25.0]
    assert m.rise_time == pytest.approx(tau * math.log(9), abs=DT)     # 109.9 ms
    assert m.settling_time == pytest.approx(tau * math.log(50), abs=DT)  # 195.6 ms
    assert m.overshoot_pct == 0.0
    # mean of 20 exp(-s/tau) over the second half of each 1 s step
    ess = 20 * tau * (math.exp(-0.5 / tau) - math.exp(-1.0 / tau)) / 0.5
    assert m.ess == pytest.approx(ess, rel=0.02)
    assert m.friction_reduction_pct == pytest.approx(100 * (1 - m.ess / 22.0), rel=1e-12)


def test_square_wave_of_underdamped_steps_gives_the_analytic_overshoot_and_times():
    wn, zeta = 30.0, 0.4
    t = np.arange(0, 4, DT)
    r, y = _square_wave_response(t, 5.0, 25.0, 2.0, lambda s: second_order(s, wn, zeta))
    m = metrics.step_metrics(t, y, r)
    overshoot = 100 * math.exp(-zeta * math.pi / math.sqrt(1 - zeta**2))  # 25.4 %
    t10 = brentq(lambda s: second_order(np.array(s), wn, zeta) - 0.1, 0, 0.1)
    t90 = brentq(lambda s: second_order(np.array(s), wn, zeta) - 0.9, 0, 0.1)
    fine = np.arange(0, 1, 1e-6)
    settle = fine[np.flatnonzero(np.abs(second_order(fine, wn, zeta) - 1) >= 0.02)[-1] + 1]
    assert m.overshoot_pct == pytest.approx(overshoot, abs=0.2)
    assert m.rise_time == pytest.approx(t90 - t10, abs=DT)
    assert m.settling_time == pytest.approx(settle, abs=DT)
    assert m.friction_reduction_pct is None


def test_steady_state_error_and_friction_reduction_from_an_offset_tail():
    t = np.arange(0, 4, DT)
    r, y = _square_wave_response(t, 5.0, 25.0, 2.0, lambda s: 1 - np.exp(-s / 0.02))
    # 0.22 Nm short of the reference after each step, as friction leaves it
    y = y - 0.22 * (r == 25.0) + 0.22 * ((r == 5.0) & (t >= 1.0))
    m = metrics.step_metrics(t, y, r, static_friction=22.0, tail_fraction=0.5)
    assert m.ess == pytest.approx(0.22, abs=1e-6)
    assert m.friction_reduction_pct == pytest.approx(99.0, abs=1e-4)


def test_step_metrics_refuses_data_without_a_step():
    t = np.arange(0, 1, DT)
    with pytest.raises(ValueError, match='never changes'):
        metrics.step_metrics(t, t, np.full_like(t, 5.0))
    with pytest.raises(ValueError, match='strictly increasing'):
        metrics.step_metrics(t[::-1], t, t)
    with pytest.raises(ValueError, match='NaN'):
        metrics.step_metrics(t, np.full_like(t, np.nan), t)


@pytest.mark.parametrize('frequency, delay', [(1.0, 0.037), (0.1, 0.25), (1.0, -0.012)])
def test_tracking_lag_and_rms_of_a_delayed_attenuated_sine(frequency, delay):
    t = np.arange(0, 3 / frequency if frequency > 0.5 else 20.0, DT)
    r = 25 + 20 * np.sin(2 * np.pi * frequency * t)
    y = 25 + 18 * np.sin(2 * np.pi * frequency * (t - delay))
    m = metrics.tracking_metrics(t, y, r, max_lag=0.5 / frequency if frequency > 0.5 else 1.0)
    assert m.lag == pytest.approx(delay, abs=DT / 10)
    assert m.rms == pytest.approx(float(np.sqrt(np.mean((r - y) ** 2))), rel=1e-12)
    # analytic RMS of the difference of two sines over whole periods
    w = 2 * np.pi * frequency
    amplitude = abs(20 - 18 * np.exp(-1j * w * delay))
    if frequency > 0.5:
        assert m.rms == pytest.approx(amplitude / math.sqrt(2), rel=1e-3)


def test_polishing_metrics_of_known_errors():
    t = np.arange(0, 24, DT)
    fz = -20.0 + 0.5 * np.sin(2 * np.pi * 0.5 * t)
    x_ref = 0.05 * (1 - np.cos(2 * np.pi * t / 24))
    x = x_ref + 1e-3 * np.sin(2 * np.pi * 0.25 * t)
    m = metrics.polishing_metrics(t, fz, -20.0, t, x, x_ref, velocity_window=0.02)
    assert m.fz_max == pytest.approx(0.5, abs=1e-6)
    assert m.fz_mean == pytest.approx(0.5 * 2 / math.pi, rel=1e-3)
    assert m.x_max == pytest.approx(1e-3, rel=1e-6)
    assert m.x_mean == pytest.approx(1e-3 * 2 / math.pi, rel=1e-3)
    vmax = 1e-3 * 2 * np.pi * 0.25
    assert m.vx_max == pytest.approx(vmax, rel=1e-3)
    assert m.vx_mean == pytest.approx(vmax * 2 / math.pi, rel=2e-3)


def test_hold_at_keeps_each_reference_until_the_next_stamp():
    held = metrics.hold_at(np.array([0.0, 1.0, 2.0]), np.array([5.0, 25.0, 5.0]),
                           np.array([-0.5, 0.0, 0.999, 1.0, 2.5]))
    np.testing.assert_array_equal(held, [5.0, 5.0, 5.0, 25.0, 5.0])
