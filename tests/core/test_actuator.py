"""Flexible-joint actuator (Spong model): resonance, exact linear response, momentum balance of
the averaged spring torque, brakes and input checks."""
from __future__ import annotations

import functools
import math

import numpy as np
import pytest
from scipy.linalg import expm

from ecat_arm_core.actuator import FlexibleJointActuator, spring_mode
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


# -- the actuator against a plain re-implementation of its documented law ---------------------

@functools.cache
def _integrating_zoh(p: tuple, d: float) -> np.ndarray:
    """expm over ``d`` of (e, w, f, s): e' = w, Dm w' = f - (Bm + F_v + Dj) w - Km e, f' = 0,
    s' = Km e + Dj w (the integral of the spring torque)."""
    dm, bm, km, _fc, _fs, _vs, fv, dj = p
    a = np.array([[0.0, 1.0, 0.0, 0.0], [-km / dm, -(bm + fv + dj) / dm, 1.0 / dm, 0.0],
                  [0.0, 0.0, 0.0, 0.0], [km, dj, 0.0, 0.0]])
    return expm(a * d)


def _reference_advance(p: tuple, qm: float, vm: float, tau: float, q0: float, dq: float,
                       dt: float, substep: float, brake: bool) -> tuple:
    """One joint over ``dt`` as the module docstring states it, written independently: sub-steps
    of ``dt / ceil(dt / substep)``; a resting rotor stays while the net torque ``tau + Dj dq -
    Km e`` (e at the sub-step's end) is inside +-F_s, else breaks away with friction
    ``sign * F_s``; sliding, the Stribeck level at the sub-step's start velocity; a velocity
    sign change with the net torque inside the band sticks the rotor. The spring torque
    ``Km e + Dj w`` is integrated exactly over each sliding sub-step (a fourth state of the
    matrix exponential), not by the module's momentum balance. Returns qm, vm, the averaged
    spring torque, the end spring torque and the end friction."""
    dm, bm, km, fc, fs, vs, fv, dj = p
    if brake:
        return (qm, 0.0, km * (qm - q0 - 0.5 * dq * dt) - dj * dq,
                km * (qm - q0 - dq * dt) - dj * dq, 0.0)
    count = max(1, math.ceil(dt / substep - 1e-9))
    d = dt / count
    zoh = _integrating_zoh(p, d)
    e, w, v = qm - q0, vm - dq, vm
    integral = friction = 0.0
    q_step = dq * d
    for _ in range(count):
        applied = tau + dj * dq - km * (e - q_step)
        if v == 0.0:
            if abs(applied) <= fs:
                integral += d * (km * (e + e - q_step) / 2.0 - dj * dq)
                e -= q_step
                friction = applied
                continue
            friction = math.copysign(fs, applied)
        else:
            friction = math.copysign(fc + (fs - fc) * math.exp(-(v / vs) ** 2), v)
        x = zoh @ np.array([e, w, tau - (bm + fv) * dq - friction, 0.0])
        v_new = float(x[1]) + dq
        if v != 0.0 and v_new * v <= 0.0 and abs(applied) <= fs:
            integral += d * (km * (e + e - q_step) / 2.0 - dj * dq)
            e -= q_step
            w, v = -dq, 0.0
            friction = applied
            continue
        e, w, v = float(x[0]), float(x[1]), v_new
        integral += float(x[3])
    return e + q0 + dq * dt, v, integral / dt, km * e + dj * (v - dq), friction + fv * v


@pytest.mark.parametrize('dt', [1e-3, 5e-4, 3e-4, 1e-4, 2.5e-5])
def test_advance_equals_a_plain_reimplementation_through_stick_slip_and_brakes(dt):
    # Four actuators of the design table, with viscous friction and joint damping switched on.
    params = [(3.3, 20.0, 2.0e4, 18.0, 25.0, 0.01, 0.8, 10.0),
              (1.8, 15.0, 1.2e4, 15.0, 22.0, 0.01, 0.5, 5.0),
              (1.34, 12.0, 8.0e3, 10.0, 14.0, 0.02, 0.0, 2.0),
              (0.17, 4.5, 3.0e3, 4.0, 6.0, 0.005, 0.2, 0.0)]
    columns = [np.array(c) for c in zip(*params)]
    actuator = FlexibleJointActuator(*columns, substep=1e-4)
    rng = np.random.default_rng(12)
    regimes = {'stuck': 0, 'break-away': 0, 'sliding': 0, 'reversal stick': 0, 'braked': 0}
    fs = columns[4]
    for k in range(300):
        if k % 50 == 0:  # restart some rotors exactly at rest, some moving
            actuator.reset(rng.normal(0.0, 2e-3, 4),
                           np.where(rng.random(4) < 0.5, 0.0, rng.normal(0.0, 0.05, 4)))
        tau = fs * rng.uniform(-1.6, 1.6, 4) + actuator.tau_spring
        q0 = rng.normal(0.0, 1e-3, 4)
        dq = rng.normal(0.0, 0.02, 4)
        brakes = rng.random(4) < 0.05
        before_qm, before_vm = actuator.qm, actuator.vm
        average = actuator.advance(tau, q0, dq, dt, brakes)
        for j in range(4):
            expected = _reference_advance(params[j], before_qm[j], before_vm[j], tau[j], q0[j],
                                          dq[j], dt, 1e-4, bool(brakes[j]))
            got = (actuator.qm[j], actuator.vm[j], average[j], actuator.tau_spring[j],
                   actuator.tau_friction[j])
            assert got == pytest.approx(expected, rel=1e-9, abs=1e-9), (k, j)
            if brakes[j]:
                regimes['braked'] += 1
            elif before_vm[j] == 0.0:
                regimes['stuck' if got[1] == 0.0 else 'break-away'] += 1
            else:
                regimes['sliding' if got[1] != 0.0 else 'reversal stick'] += 1
    assert min(regimes.values()) >= 10, regimes


def test_state_reads_reset_and_the_sensed_torque():
    actuator = FlexibleJointActuator([1.0, 2.0], [0.0, 0.0], [100.0, 200.0], [0.0, 0.0],
                                     [0.0, 0.0], [0.1, 0.1], [0.0, 0.0], [3.0, 4.0])
    assert actuator.n == 2 and actuator.substep == 1e-4
    actuator.reset([0.5, -0.25], [1.0, 2.0], q=[0.25, 0.25])
    # Km (qm - q) + Dj vm, the link at rest.
    assert actuator.tau_spring.tolist() == [100.0 * 0.25 + 3.0, 200.0 * -0.5 + 8.0]
    assert actuator.tau_friction.tolist() == [0.0, 0.0]
    assert actuator.qm.tolist() == [0.5, -0.25] and actuator.vm.tolist() == [1.0, 2.0]
    assert actuator.transmitted_torque_lists([0.5, 0.0], [0.5, -1.0]) == \
        [100.0 * 0.0 + 3.0 * 0.5, 200.0 * -0.25 + 4.0 * 3.0]
    actuator.reset([0.5, -0.25])
    assert actuator.tau_spring.tolist() == [0.0, 0.0] and actuator.vm.tolist() == [0.0, 0.0]
    with pytest.raises(ValueError, match='qm has 3 values, expected 2'):
        actuator.reset([0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match='vm has 1 values, expected 2'):
        actuator.reset([0.0, 0.0], [0.0])


@pytest.mark.parametrize('overrides, message', [
    (dict(rotor_inertia=[0.0]), 'rotor_inertia must be > 0'),
    (dict(stiffness=[-1.0]), 'stiffness must be > 0'),
    (dict(motor_damping=[-0.1]), 'motor_damping and joint_damping must be >= 0'),
    (dict(joint_damping=[-0.1]), 'motor_damping and joint_damping must be >= 0'),
    (dict(substep=0.0), 'substep must be a positive time'),
    (dict(substep=math.inf), 'substep must be a positive time'),
    (dict(substep=math.nan), 'substep must be a positive time'),
    (dict(coulomb_friction=[1.0, 1.0], static_friction=[2.0, 2.0], stribeck_velocity=[0.1, 0.1],
          viscous_friction=[0.0, 0.0]), 'friction parameters have 2 joints, expected 1'),
])
def test_bad_actuator_parameters_are_refused(overrides, message):
    valid = dict(rotor_inertia=[1.0], motor_damping=[0.0], stiffness=[1.0],
                 coulomb_friction=[0.0], static_friction=[0.0], stribeck_velocity=[0.1],
                 viscous_friction=[0.0], joint_damping=[0.0], substep=1e-4)
    with pytest.raises(ValueError, match=message):
        FlexibleJointActuator(**{**valid, **overrides})
    FlexibleJointActuator(**valid)  # zero damping is allowed


def test_advance_refuses_non_finite_inputs_per_argument():
    actuator = _design()
    for bad in ('tau_m', 'q', 'dq'):
        values = {'tau_m': [0.0] * 7, 'q': [0.0] * 7, 'dq': [0.0] * 7}
        values[bad] = [0.0] * 6 + [math.inf]
        with pytest.raises(ValueError, match='tau_m, q and dq must be finite'):
            actuator.advance_lists(values['tau_m'], values['q'], values['dq'], 1e-3)
        values[bad] = [0.0] * 6
        with pytest.raises(ValueError, match='must have 7 values each'):
            actuator.advance_lists(values['tau_m'], values['q'], values['dq'], 1e-3)
    for dt in (math.nan, math.inf, -1e-3):
        with pytest.raises(ValueError, match='dt must be a positive time'):
            actuator.advance_lists([0.0] * 7, [0.0] * 7, [0.0] * 7, dt)


def test_sub_step_count_and_the_cached_constants_follow_dt():
    actuator = _design()
    assert actuator._joint_constants(1e-3)[:2] == (10, pytest.approx(1e-4))
    assert actuator._joint_constants(3e-4)[:2] == (3, pytest.approx(1e-4))
    assert actuator._joint_constants(2.5e-5)[:2] == (1, 2.5e-5)
    assert actuator._joint_constants(1.5e-4)[:2] == (2, 7.5e-5)
    first = actuator._joint_constants(1e-3)
    assert actuator._joint_constants(1e-3) is first
    km, dj, fs, moving = first[2][3]
    assert (km, dj, fs) == (1.2e4, 5.0, 22.0)
    assert moving[:6] == (15.0, 7.0, 100.0, 0.0, 1.8, 15.0)


def test_sensed_torque_needs_one_link_state_per_joint():
    actuator = _design()
    with pytest.raises(ValueError):
        actuator.transmitted_torque_lists([0.0] * 6, [0.0] * 7)
    with pytest.raises(ValueError):
        actuator.transmitted_torque_lists([0.0] * 7, [0.0] * 8)


def test_a_fresh_actuator_rests_at_zero_and_names_each_bad_array():
    actuator = FlexibleJointActuator([1.0, 2.0], [0.0, 0.0], [100.0, 200.0], [0.0, 0.0],
                                     [0.0, 0.0], [0.1, 0.1], [0.0, 0.0], [0.0, 0.0])
    assert [a.tolist() for a in (actuator.qm, actuator.vm, actuator.tau_spring,
                                 actuator.tau_friction)] == [[0.0, 0.0]] * 4
    valid = dict(rotor_inertia=[1.0, 1.0], motor_damping=[0.0, 0.0], stiffness=[1.0, 1.0],
                 coulomb_friction=[0.0, 0.0], static_friction=[0.0, 0.0],
                 stribeck_velocity=[0.1, 0.1], viscous_friction=[0.0, 0.0],
                 joint_damping=[0.0, 0.0])
    for name in ('motor_damping', 'stiffness', 'joint_damping', 'stribeck_velocity',
                 'viscous_friction'):
        with pytest.raises(ValueError, match=rf'^{name} has 3 values, expected 2$'):
            FlexibleJointActuator(**{**valid, name: [1.0, 1.0, 1.0]})
    with pytest.raises(ValueError, match=r'^rotor_inertia must be finite, got \[nan\]$'):
        FlexibleJointActuator(**{**valid, 'rotor_inertia': [math.nan]})
    with pytest.raises(ValueError, match=r'^motor_damping and joint_damping must be >= 0$'):
        FlexibleJointActuator(**{**valid, 'joint_damping': [0.0, -1.0]})
    with pytest.raises(ValueError, match=r'^static_friction must be >= coulomb_friction, got '
                                         r'F_s=\[0\.0, 0\.0\] F_c=\[1\.0, 1\.0\]$'):
        FlexibleJointActuator(**{**valid, 'coulomb_friction': [1.0, 1.0]})
    with pytest.raises(ValueError, match=r'^advance: tau_m, q and dq must be finite$'):
        actuator.advance_lists([0.0, 0.0], [0.0, math.nan], [0.0, 0.0], 1e-3)
    with pytest.raises(ValueError, match=r'^advance: tau_m, q and dq must be finite$'):
        actuator.advance_lists([0.0, 0.0], [0.0, 0.0], [math.inf, 0.0], 1e-3)
    with pytest.raises(ValueError, match=r'^q has 3 values, expected 2$'):
        actuator.reset([0.0, 0.0], q=[0.0, 0.0, 0.0])


@pytest.mark.parametrize('km, dm, jl', [(12000.0, 1.8, 0.589), (3000.0, 0.17, 0.0162),
                                        (20000.0, 3.3, 2.68)])
def test_spring_mode_is_the_two_mass_eigenfrequency(km, dm, jl):
    # rotor and link on the spring: M x'' + K x = 0, K = km [[1, -1], [-1, 1]]
    stiffness = km * np.array([[1.0, -1.0], [-1.0, 1.0]])
    omega2 = np.linalg.eigvals(np.linalg.solve(np.diag([dm, jl]), stiffness)).real.max()
    assert spring_mode(km, dm, jl) == pytest.approx(math.sqrt(omega2), rel=1e-12)
    assert spring_mode(km, dm) == pytest.approx(math.sqrt(km / dm), rel=1e-15)  # link held
    assert spring_mode(km, dm) < spring_mode(km, dm, 1e3 * dm) < spring_mode(km, dm, jl)


def test_spring_mode_takes_any_positive_stiffness_and_inertia():
    assert spring_mode(0.5, 2.0) == 0.5
    assert spring_mode(0.5, 0.25, 0.25) == 2.0


@pytest.mark.parametrize('args', [(0.0, 1.0, 1.0), (1.0, 0.0, 1.0), (1.0, 1.0, 0.0),
                                  (-1.0, 1.0), (1.0, -1.0)])
def test_spring_mode_refuses_a_nonpositive_stiffness_or_inertia(args):
    with pytest.raises(ValueError, match=r'^spring_mode needs a positive stiffness, rotor and '
                                         r'link inertia, got '):
        spring_mode(*args)
