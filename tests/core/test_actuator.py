"""Flexible-joint actuator (Spong model): resonance, exact linear response, momentum balance of
the averaged spring torque, brakes and input checks."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import expm

from ecat_arm_core.actuator import FlexibleJointActuator
from ecat_arm_core.hardware import actuator_from_parameters, resolve_parameters

# Design table groups: joint 1 (Km 2e4, Dm 3.3), joint 4 (1.2e4, 1.8), joint 5 (8e3, 1.34),
# joint 6 (3e3, 0.17).
GROUPS = [0, 3, 4, 5]


def _design(friction: bool = True, **overrides: float) -> FlexibleJointActuator:
    values = resolve_parameters(overrides)
    actuator = actuator_from_parameters(values)
    if friction:
        return actuator
    n = actuator.n
    return FlexibleJointActuator(actuator.rotor_inertia, actuator.motor_damping,
                                 actuator.stiffness, np.zeros(n), np.zeros(n), np.full(n, 0.01),
                                 np.zeros(n), actuator.joint_damping)


def _zero_crossing_frequency(signal: np.ndarray, dt: float) -> float:
    """Mean frequency (Hz) from the linearly interpolated zero crossings of ``signal``."""
    sign_change = np.flatnonzero(np.signbit(signal[:-1]) != np.signbit(signal[1:]))
    crossings = sign_change + signal[sign_change] / (signal[sign_change] - signal[sign_change + 1])
    half_periods = np.diff(crossings) * dt
    return 1.0 / (2.0 * half_periods.mean())


def test_braked_link_resonance_is_sqrt_km_over_dm():
    actuator = _design(friction=False)
    actuator.reset(np.zeros(7))
    q = np.zeros(7)
    step = np.full(7, 10.0)
    dt = 2e-4
    samples = []
    for _ in range(2500):  # 0.5 s
        actuator.advance(step, q, q, dt)
        samples.append(actuator.tau_spring.copy())
    torque = np.array(samples)
    for j in GROUPS:
        measured = 2.0 * np.pi * _zero_crossing_frequency(torque[:, j] - step[j], dt)
        nominal = np.sqrt(actuator.stiffness[j] / actuator.rotor_inertia[j])
        assert measured == pytest.approx(nominal, rel=0.05), f'joint {j + 1}'


def test_motor_response_matches_the_exact_linear_solution():
    """Friction off, link held: x = (qm, vm), x' = A x + B tau_m solved with expm."""
    actuator = _design(friction=False)
    actuator.reset(np.zeros(7))
    q = np.zeros(7)
    tau_m = np.full(7, 10.0)
    for _ in range(200):  # 0.2 s in 1 ms calls of 10 sub-steps
        actuator.advance(tau_m, q, q, 1e-3)
    for j in GROUPS:
        dm, bm = actuator.rotor_inertia[j], actuator.motor_damping[j]
        km, dj = actuator.stiffness[j], actuator.joint_damping[j]
        system = np.array([[0.0, 1.0, 0.0], [-km / dm, -(bm + dj) / dm, tau_m[j] / dm],
                           [0.0, 0.0, 0.0]])
        qm_exact, vm_exact, _ = expm(system * 0.2) @ np.array([0.0, 0.0, 1.0])
        amplitude = tau_m[j] / km
        # The sub-steps are exact zero-order holds: only rounding remains.
        assert abs(actuator.qm[j] - qm_exact) < 1e-9 * amplitude, f'joint {j + 1}'
        assert abs(actuator.vm[j] - vm_exact) < 1e-9 * amplitude * np.sqrt(km / dm)


def test_averaged_spring_torque_carries_the_rotor_momentum_change():
    """Without motor damping and friction, Dm (vm(T) - vm(0)) = T (tau_m - tau_avg) exactly:
    the averaged torque handed to the link is the impulse the sub-stepped spring transmitted."""
    n = 7
    actuator = FlexibleJointActuator(np.full(n, 1.8), np.zeros(n), np.full(n, 1.2e4), np.zeros(n),
                                     np.zeros(n), np.full(n, 0.01), np.zeros(n), np.zeros(n))
    actuator.reset(np.linspace(-0.01, 0.01, n), np.linspace(0.2, -0.3, n))
    tau_m = np.linspace(-20.0, 30.0, n)
    q, dq = np.full(n, 0.002), np.linspace(-0.5, 0.5, n)
    before = actuator.vm.copy()
    average = actuator.advance(tau_m, q, dq, 1e-3)
    np.testing.assert_allclose(1.8 * (actuator.vm - before), 1e-3 * (tau_m - average),
                               rtol=1e-9, atol=1e-12)


def test_locked_joint_keeps_the_motor_fixed_and_reads_the_brake_reaction():
    actuator = _design()
    qm0 = np.linspace(0.01, 0.07, 7)
    actuator.reset(qm0, np.full(7, 0.3))
    locked = np.array([True, False, True, False, True, False, True])
    q = np.zeros(7)
    dq = np.full(7, 0.1)
    average = actuator.advance(np.full(7, 100.0), q, dq, 1e-3, locked)
    np.testing.assert_array_equal(actuator.qm[locked], qm0[locked])
    np.testing.assert_array_equal(actuator.vm[locked], 0.0)
    km, dj = actuator.stiffness[locked], actuator.joint_damping[locked]
    # The link position averages q + dq * 0.5 ms over the interval.
    np.testing.assert_allclose(average[locked], km * (qm0[locked] - 0.1 * 0.5e-3) - dj * 0.1,
                               rtol=1e-12)
    np.testing.assert_allclose(actuator.tau_spring[locked],
                               km * (qm0[locked] - 0.1e-3) - dj * 0.1, rtol=1e-12)
    assert np.all(actuator.qm[~locked] != qm0[~locked])


def test_rotor_sticks_exactly_after_reversal_inside_the_stick_band():
    """A rotor coasting against friction with a small net torque stops and stays at vm == 0."""
    actuator = _design()
    actuator.reset(np.zeros(7), np.full(7, 0.05))
    q = np.zeros(7)
    for _ in range(200):
        actuator.advance(np.full(7, 1.0), q, q, 1e-3)
    np.testing.assert_array_equal(actuator.vm, 0.0)
    # Stuck: friction balances motor torque minus spring torque exactly.
    np.testing.assert_allclose(actuator.tau_friction, 1.0 - actuator.tau_spring, atol=1e-9)


def test_bad_parameters_and_inputs_raise_value_errors():
    n = 7
    with pytest.raises(ValueError, match='stiffness must be > 0'):
        FlexibleJointActuator(np.ones(n), np.ones(n), np.zeros(n), np.zeros(n), np.zeros(n),
                              np.full(n, 0.01), np.zeros(n), np.zeros(n))
    with pytest.raises(ValueError, match='expected 7'):
        FlexibleJointActuator(np.ones(n), np.ones(3), np.ones(n), np.zeros(n), np.zeros(n),
                              np.full(n, 0.01), np.zeros(n), np.zeros(n))
    actuator = _design()
    with pytest.raises(ValueError, match='finite'):
        actuator.advance(np.full(n, np.nan), np.zeros(n), np.zeros(n), 1e-3)
    with pytest.raises(ValueError, match='dt must be a positive time'):
        actuator.advance(np.zeros(n), np.zeros(n), np.zeros(n), 0.0)
    with pytest.raises(ValueError, match='7 values each'):
        actuator.advance(np.zeros(3), np.zeros(n), np.zeros(n), 1e-3)


def test_interval_average_is_the_mean_of_its_sub_steps_through_stick_and_slip():
    """One advance over 5 sub-steps (the impulse summed in closed form) hands the link the mean
    of the spring torques of 5 one-sub-step advances, with friction sticking and breaking away."""
    d = 1e-4
    whole, steps = _design(), _design()
    rng = np.random.default_rng(2)
    qm = rng.normal(0.0, 2e-3, 7)
    for actuator in (whole, steps):
        actuator.reset(qm, np.where(np.arange(7) % 2 == 0, 0.0, 0.02))
    dq = np.linspace(-0.05, 0.05, 7)
    stuck = moving = 0
    for k in range(400):
        tau_m = 30.0 * np.sin(0.05 * k + np.arange(7)) * whole.friction.static / 22.0
        q = 1e-4 * np.sin(0.01 * k) + np.zeros(7)
        average = whole.advance(tau_m, q, dq, 5 * d)
        parts = [steps.advance(tau_m, q + dq * (i * d), dq, d) for i in range(5)]
        np.testing.assert_allclose(average, np.mean(parts, axis=0), rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(whole.vm, steps.vm, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(whole.qm, steps.qm, rtol=0.0, atol=1e-13)
        stuck += int(np.count_nonzero(whole.vm == 0.0))
        moving += int(np.count_nonzero(whole.vm != 0.0))
        steps.reset(whole.qm, whole.vm)  # keep both on exactly the same state
    assert stuck > 50 and moving > 1000  # both regimes (and the switches between) were there


def test_list_form_equals_the_array_form_and_state_reads_are_copies():
    arrays, lists = _design(), _design()
    qm = np.linspace(-1e-3, 2e-3, 7)
    for actuator in (arrays, lists):
        actuator.reset(qm, np.linspace(0.0, 0.1, 7))
    locked = [False, True, False, False, True, False, False]
    for k in range(50):
        tau_m = 40.0 * np.cos(0.2 * k + np.arange(7))
        q, dq = np.full(7, 1e-4 * k), np.full(7, 0.01)
        expected = arrays.advance(tau_m, q, dq, 5e-4, np.array(locked))
        got = lists.advance_lists(tau_m.tolist(), q.tolist(), dq.tolist(), 5e-4, locked)
        assert isinstance(got, list) and got == expected.tolist()
    assert [a.tolist() for a in (arrays.qm, arrays.vm, arrays.tau_spring, arrays.tau_friction)] \
        == [list(x) for x in lists.state_lists()]
    reading = lists.qm
    reading[0] = 99.0
    assert lists.qm[0] != 99.0 and lists.state_lists()[0][0] != 99.0


def test_matrix_exponential_matches_scipy_over_the_parameter_ranges():
    from ecat_arm_core.actuator import matrix_exponential
    worst = 0.0
    for dm in (1e-3, 0.17, 1.8, 100.0):
        for km in (10.0, 3e3, 2e4, 1e7):
            for damping in (0.0, 5.0, 1e3):
                for d in (1e-6, 1e-4):
                    a = np.array([[0.0, 1.0, 0.0], [-km / dm, -damping / dm, 1.0 / dm],
                                  [0.0, 0.0, 0.0]]) * d
                    exact = expm(a)
                    worst = max(worst, np.abs(matrix_exponential(a) - exact).max()
                                / np.abs(exact).max())
    assert worst < 1e-9
    np.testing.assert_array_equal(matrix_exponential(np.zeros((3, 3))), np.eye(3))
    with pytest.raises(ValueError, match='finite square matrix'):
        matrix_exponential(np.ones((2, 3)))
    with pytest.raises(ValueError, match='finite square matrix'):
        matrix_exponential(np.full((2, 2), np.nan))
