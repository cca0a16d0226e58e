"""ZOH extended state observers: discrete poles, disturbance tracking, gain changes."""
from __future__ import annotations

import math

import numpy as np
import pytest

from ecat_arm_core.control.observers import ExtendedStateObserver

H = 1e-3


@pytest.mark.parametrize('order', [1, 2])
@pytest.mark.parametrize('w0', [10.0, 300.0, 1000.0, 5000.0, 1e5])
def test_error_transition_has_every_pole_at_exp_minus_w0_h(order, w0):
    eso = ExtendedStateObserver(order, w0, 2.5, H)
    beta = math.exp(-w0 * H)
    a = eso.error_transition()
    # A repeated eigenvalue is ill-conditioned numerically; its characteristic polynomial
    # is not: it must be (lambda - beta)^(order+1) exactly.
    assert np.poly(a) == pytest.approx(np.poly([beta] * (order + 1)), abs=1e-9)
    assert np.max(np.abs(np.linalg.eigvals(a) - beta)) < 1e-4
    assert np.max(np.abs(np.linalg.eigvals(a))) < 1.0


def test_gains_tend_to_the_continuous_observer_for_small_w0_h():
    w0 = 0.01 / H  # the relative deviations are O(w0*h)
    l1 = ExtendedStateObserver(1, w0, 1.0, H).gains
    assert l1[0] / H == pytest.approx(2 * w0, rel=0.02)
    assert l1[1] / H == pytest.approx(w0 ** 2, rel=0.02)
    l2 = ExtendedStateObserver(2, w0, 1.0, H).gains
    assert l2[0] / H == pytest.approx(3 * w0, rel=0.02)
    assert l2[1] / H == pytest.approx(3 * w0 ** 2, rel=0.02)
    assert l2[2] / H == pytest.approx(w0 ** 3, rel=0.04)


def _run_order1(eso, f_of_k, steps, b=2.0, slope=0.0):
    """Plant v' = f + b*u with u piecewise constant and f = f0 + slope*t: exact discretisation."""
    v = 0.0
    u_prev = 0.0
    out = []
    for k in range(steps):
        z = eso.update(v, u_prev)
        out.append((z[0] - v, z[1] - f_of_k(k)))
        u = math.sin(0.01 * k)
        v += H * (f_of_k(k) + b * u) + 0.5 * slope * H * H
        u_prev = u
    return out


def test_order1_tracks_constant_disturbance_with_zero_error():
    eso = ExtendedStateObserver(1, 200.0, 2.0, H)
    out = _run_order1(eso, lambda k: 3.7, 400)
    assert abs(out[-1][0]) < 1e-9 and abs(out[-1][1]) < 1e-9


@pytest.mark.parametrize('w0', [50.0, 400.0, 3000.0])
def test_order1_ramp_disturbance_gives_the_analytic_steady_error(w0):
    rho = 120.0  # df/dt
    eso = ExtendedStateObserver(1, w0, 2.0, H)
    out = _run_order1(eso, lambda k: 1.0 + rho * k * H, 3000, slope=rho)
    beta = math.exp(-w0 * H)
    # Fixed point of e = (I - L C)(Phi e - w), w = (rho h^2/2, rho h) the ramp's increment.
    e_v = -beta ** 2 * rho * H * H / (1 - beta) ** 2
    e_f = rho * H / 2 - (1 + beta) * rho * H / (1 - beta)
    assert out[-1][0] == pytest.approx(e_v, rel=1e-6, abs=1e-12)
    assert out[-1][1] == pytest.approx(e_f, rel=1e-6)
    if w0 * H < 0.1:  # the continuous observer's lag -2*rho/w0
        assert out[-1][1] == pytest.approx(-2 * rho / w0, rel=0.02)


def test_order2_tracks_constant_and_ramp_disturbances():
    w0, b = 100.0, 5.0
    for slope, expected in ((0.0, 0.0), (40.0, -3 * 40.0 / w0)):
        eso = ExtendedStateObserver(2, w0, b, H)
        x, dx = 0.0, 0.0
        u_prev = 0.0
        for k in range(4000):
            f = 2.0 + slope * k * H
            z = eso.update(x, u_prev)
            u = math.cos(0.02 * k)
            acc = f + b * u
            # Exact over one sample with f ramping: jerk = slope.
            x += H * dx + 0.5 * H * H * acc + slope * H ** 3 / 6
            dx += H * acc + 0.5 * slope * H * H
            u_prev = u
        error = z[2] - f
        if slope == 0.0:
            assert abs(error) < 1e-8
        else:
            assert error == pytest.approx(expected, rel=0.1)


def test_dead_beat_observer_stays_bounded_on_noise():
    eso = ExtendedStateObserver(1, 1e5, 1.0, H)  # w0*h = 100
    rng = np.random.default_rng(1)
    for _ in range(2000):
        z = eso.update(rng.standard_normal(), 0.0)
    assert all(abs(v) < 1e4 for v in z)


def test_b0_change_keeps_the_modelled_acceleration():
    eso = ExtendedStateObserver(1, 300.0, 2.0, H)
    eso.reset(0.5, -4.0)
    u = 3.0
    before = eso.z[1] + eso.b0 * u
    eso.set_gains(300.0, 1.0, u)
    assert eso.z[1] + eso.b0 * u == pytest.approx(before, rel=1e-12)


def test_bad_observer_settings_are_refused():
    with pytest.raises(ValueError, match='w0'):
        ExtendedStateObserver(1, 0.0, 1.0, H)
    with pytest.raises(ValueError, match='order'):
        ExtendedStateObserver(3, 10.0, 1.0, H)
    with pytest.raises(ValueError, match='b0'):
        ExtendedStateObserver(2, 10.0, float('inf'), H)
