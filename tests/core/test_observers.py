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


@pytest.mark.parametrize('order', [1, 2])
def test_update_is_the_predict_correct_of_the_transition_and_the_gains(order):
    """z+ = zp + L (y - zp[0]) with zp = Phi z + Gamma u, Gamma = b0 * (h^2/2, h, 0)[..] the
    input column of the exact discretisation; the gains as the module docstring states them."""
    w0, b0, h = 250.0, 3.0, 2e-3
    eso = ExtendedStateObserver(order, w0, b0, h)
    beta = math.exp(-w0 * h)
    expected_gains = ((1.0 - beta ** 2, (1.0 - beta) ** 2 / h) if order == 1 else
                      (1.0 - beta ** 3, 1.5 * (1.0 - beta) ** 2 * (1.0 + beta) / h,
                       (1.0 - beta) ** 3 / h ** 2))
    assert eso.gains == pytest.approx(expected_gains, rel=1e-14)
    phi = np.array([[1.0, h], [0.0, 1.0]]) if order == 1 else \
        np.array([[1.0, h, h * h / 2], [0.0, 1.0, h], [0.0, 0.0, 1.0]])
    np.testing.assert_array_equal(eso.transition(), phi)
    gamma = b0 * (np.array([h, 0.0]) if order == 1 else np.array([h * h / 2, h, 0.0]))
    z = np.array([0.7, -1.2, 40.0][:order + 1])
    eso.reset(*z)
    for y, u in ((0.9, 2.0), (-0.3, -5.0), (1.1, 0.5)):
        zp = phi @ z + gamma * u
        z = zp + np.array(expected_gains) * (y - zp[0])
        assert eso.update(y, u) == pytest.approx(z.tolist(), rel=1e-12, abs=1e-12)
    assert eso.z == pytest.approx(z.tolist(), rel=1e-12, abs=1e-12)
    c = np.zeros((1, order + 1))
    c[0, 0] = 1.0
    np.testing.assert_allclose(eso.error_transition(),
                               (np.eye(order + 1) - np.array(expected_gains)[:, None] @ c) @ phi,
                               rtol=1e-14, atol=1e-14)


def test_reset_fills_missing_states_with_zero_and_refuses_extra_ones():
    eso = ExtendedStateObserver(2, 100.0, 1.0, H)
    eso.reset(1.5)
    assert eso.z == [1.5, 0.0, 0.0]
    eso.reset(1.5, -2.0)
    assert eso.z == [1.5, -2.0, 0.0]
    eso.reset()
    assert eso.z == [0.0, 0.0, 0.0]
    with pytest.raises(ValueError, match=r'^ESO of order 2 has 3 states, got 4$'):
        eso.reset(1.0, 2.0, 3.0, 4.0)
    first = ExtendedStateObserver(1, 100.0, 1.0, H)
    assert first.z == [0.0, 0.0] and first.order == 1 and first.h == H
    with pytest.raises(ValueError, match=r'^ESO of order 1 has 2 states, got 3$'):
        first.reset(1.0, 2.0, 3.0)


def test_set_gains_keeps_the_estimates_and_shifts_only_the_disturbance():
    eso = ExtendedStateObserver(2, 300.0, 2.0, H)
    eso.reset(1.0, 2.0, 3.0)
    eso.set_gains(400.0, 2.0, 10.0)   # same b0: nothing shifts
    assert eso.z == [1.0, 2.0, 3.0] and eso.w0 == 400.0
    assert eso.gains == ExtendedStateObserver(2, 400.0, 2.0, H).gains
    eso.set_gains(400.0, 0.5, 10.0)   # f += (2.0 - 0.5) * 10
    assert eso.z == [1.0, 2.0, 18.0] and eso.b0 == 0.5
    eso.set_gains(400.0, 1.0)         # no applied torque given: no shift
    assert eso.z == [1.0, 2.0, 18.0]


@pytest.mark.parametrize('args, message', [
    ((1, 0.0, 1.0, H), r'^observer bandwidth w0 must be positive and finite, got 0\.0$'),
    ((1, math.inf, 1.0, H), r'^observer bandwidth w0 must be positive and finite, got inf$'),
    ((2, 10.0, 0.0, H), r'^input gain b0 must be finite and non-zero, got 0\.0$'),
    ((2, 10.0, math.nan, H), r'^input gain b0 must be finite and non-zero, got nan$'),
    ((1, 10.0, 1.0, 0.0), r'^observer sample time h must be positive and finite, got 0\.0$'),
    ((1, 10.0, 1.0, math.inf), r'^observer sample time h must be positive and finite, got inf$'),
    ((0, 10.0, 1.0, H), r'^ESO plant order must be 1 or 2, got 0$'),
])
def test_observer_settings_are_refused_with_the_exact_reason(args, message):
    with pytest.raises(ValueError, match=message):
        ExtendedStateObserver(*args)
    eso = ExtendedStateObserver(1, 10.0, -1.0, H)  # a negative input gain is allowed
    with pytest.raises(ValueError, match=r'^observer bandwidth w0'):
        eso.set_gains(-1.0, 1.0)
    assert eso.w0 == 10.0 and eso.b0 == -1.0
