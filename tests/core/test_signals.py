"""Reference signals: values at known times, derivatives consistent, parameters refused."""
from __future__ import annotations

import math

import numpy as np
import pytest

from ecat_arm_core.signals import (
    chirp,
    polishing_trajectory,
    sine_wave,
    smooth_trapezoid,
    square_wave,
    step,
    torque_reference,
)


def test_square_wave_levels_and_phase():
    t = np.array([-0.1, 0.0, 0.5, 0.999, 1.0, 1.5, 2.0, 3.2])
    got = square_wave(t, 5.0, 25.0, 2.0)
    assert got.tolist() == [5.0, 25.0, 25.0, 25.0, 5.0, 5.0, 25.0, 5.0]
    assert square_wave(1.2, 5.0, 25.0, 2.0, start_time=1.0) == 25.0
    assert square_wave(0.9, 5.0, 25.0, 2.0, start_time=1.0) == 5.0


def test_sine_wave_25_plus_minus_20():
    assert sine_wave(2.5, 25.0, 20.0, 0.1) == pytest.approx(45.0)
    assert sine_wave(7.5, 25.0, 20.0, 0.1) == pytest.approx(5.0)
    assert sine_wave(0.25, 25.0, 20.0, 1.0) == pytest.approx(45.0)
    assert sine_wave(1.0, 25.0, 20.0, 1.0, start_time=2.0) == 25.0


def test_step_switches_at_start_time():
    assert step(np.array([0.0, 0.99, 1.0, 5.0]), 5.0, 25.0, 1.0).tolist() == [5, 5, 25, 25]


def test_chirp_instantaneous_frequency_sweeps_linearly():
    t = np.linspace(0.0, 12.0, 240001)
    y = chirp(t, 0.0, 1.0, 0.5, 2.0, 10.0)
    rising = t[1:][(y[:-1] < 0) & (y[1:] >= 0)]
    periods = np.diff(rising)
    mid = 0.5 * (rising[1:] + rising[:-1])
    expected = 1.0 / np.where(mid < 10.0, 0.5 + 1.5 * mid / 10.0, 2.0)
    assert np.max(np.abs(periods - expected) / expected) < 0.03
    assert chirp(-1.0, 3.0, 1.0, 0.5, 2.0, 10.0) == 3.0


def test_smooth_trapezoid_reaches_distance_with_consistent_derivatives():
    t = np.linspace(0.0, 12.0, 12001)
    s, v, a = smooth_trapezoid(t, 0.1, 12.0, 2.0)
    assert s[0] == 0.0 and s[-1] == pytest.approx(0.1, abs=1e-12)
    assert np.max(v) == pytest.approx(0.1 / 10.0)  # v_max = d / (T - T_r)
    assert np.allclose(np.gradient(s, t), v, atol=1e-6)
    assert np.allclose(np.gradient(v, t), a, atol=2e-5)
    assert abs(a[0]) < 1e-12 and abs(a[-1]) < 1e-12
    with pytest.raises(ValueError, match='ramp_time'):
        smooth_trapezoid(1.0, 0.1, 3.0, 2.0)


def test_polishing_stroke_goes_100mm_forth_and_back_in_24s():
    t = np.linspace(-1.0, 26.0, 27001)
    s, v, a = polishing_trajectory(t, 0.1, 24.0, 2.0)
    assert np.max(s) == pytest.approx(0.1, abs=1e-9)
    assert s[np.argmin(np.abs(t - 12.0))] == pytest.approx(0.1, abs=1e-9)
    assert abs(s[np.argmin(np.abs(t - 24.0))]) < 1e-9 and abs(s[-1]) < 1e-12
    assert np.min(v) == pytest.approx(-0.01) and np.max(v) == pytest.approx(0.01)
    assert np.allclose(np.gradient(s, t), v, atol=1e-6)
    assert np.allclose(np.gradient(v, t), a, atol=2e-5)


def test_torque_reference_from_parameters():
    square = torque_reference({'waveform': 'square'})
    assert square(0.5) == 25.0 and square(1.5) == 5.0
    sine = torque_reference({'waveform': 'sine', 'frequency': 1.0})
    assert sine(0.25) == pytest.approx(45.0)
    assert torque_reference({'waveform': 'constant', 'offset': 12.0})(3.0) == 12.0
    with pytest.raises(ValueError, match='waveform'):
        torque_reference({'waveform': 'triangle'})


def test_scalar_and_array_polishing_trajectory_agree():
    t = np.linspace(-1.0, 26.0, 541)
    s, v, a = polishing_trajectory(t, 0.1, 24.0, 2.0, start_time=0.5)
    scalar = np.array([polishing_trajectory(float(x), 0.1, 24.0, 2.0, start_time=0.5) for x in t])
    assert np.allclose(scalar, np.stack((s, v, a), axis=1), atol=1e-15)
    with pytest.raises(ValueError, match='ramp_time'):
        polishing_trajectory(1.0, 0.1, 24.0, 7.0)


def test_the_reference_rate_is_the_exact_derivative_of_the_sine_and_the_chirp():
    from ecat_arm_core.signals import torque_reference, torque_reference_rate
    for values in ({'waveform': 'sine', 'frequency': 1.0, 'start_time': 0.5},
                   {'waveform': 'chirp', 'frequency': 0.2, 'frequency_end': 2.0,
                    'sweep_time': 3.0, 'start_time': 0.5}):
        signal, rate = torque_reference(values), torque_reference_rate(values)
        for t in (0.2, 0.9, 1.7, 3.2, 4.1):
            numeric = (signal(t + 1e-6) - signal(t - 1e-6)) / 2e-6
            assert rate(t) == pytest.approx(numeric, rel=1e-6, abs=1e-6)
    # 25 +- 20 Nm at 1 Hz: 40*pi Nm/s at the zero crossing.
    assert torque_reference_rate({'waveform': 'sine', 'frequency': 1.0})(0.0) == \
        pytest.approx(40.0 * math.pi, rel=1e-12)
    assert torque_reference_rate({'waveform': 'square'})(1.3) == 0.0
