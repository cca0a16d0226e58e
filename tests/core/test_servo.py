"""TorqueServo: its parameters, bumpless gain changes and switches, bad input, the config."""
from __future__ import annotations

import copy
import math
from pathlib import Path

import numpy as np
import pytest

from ecat_arm_core.actuator import ACTUATORS
from ecat_arm_core.config import load_param_file
from ecat_arm_core.control.registry import CONTROLLERS, RENAMED
from ecat_arm_core.control.servo import TorqueServo, servo_parameters, servo_params_problem
from ecat_arm_core.control.tuning import PlantKnowledge, default_gains
from ecat_arm_core.parameters import spec_table
from ecat_arm_core.single_joint import SingleJointRig

H = 1e-3
J4 = ACTUATORS['joint4']
SPECS = spec_table(servo_parameters())
CONFIG = Path(__file__).resolve().parents[2] / 'config' / 'servos.yaml'


def params(controller='pd_adrc', **overrides):
    p = default_gains(PlantKnowledge(J4.rotor_inertia, J4.stiffness, J4.tau_max, H))
    p.update(joint='joint4', controller=controller, **overrides)
    return p


def test_every_gain_of_every_controller_is_a_parameter_with_a_valid_default():
    names = ('joint', 'controller', 'dm_hat', 'km_hat', 'tau_limit', 'use_dtau_d', 'blend_time',
             'td.r0', 'td.h0', 'pd_adrc.kp', 'pd_adrc.kd', 'pd_adrc.w0', 'pd_adrc.wc',
             'pd_adrc.use_vff', 'adrc.w0', 'adrc.wc', 'dlr.k_t', 'dlr.d_s', 'tdc.m', 'tdc.k_p',
             'tdc.k_d', 'pid.kp', 'pid.ki', 'pid.kd')
    assert sorted(SPECS) == sorted(names)
    for name in names:
        assert SPECS[name].check(SPECS[name].default) is None
    assert SPECS['joint'].read_only
    assert SPECS['controller'].choices == ('pd_adrc', 'adrc', 'dlr', 'tdc', 'pid')
    assert tuple(CONTROLLERS) == SPECS['controller'].choices


def test_every_old_name_maps_to_a_servo_parameter_and_is_refused_with_it():
    assert set(RENAMED.values()) <= set(SPECS) and not set(RENAMED) & set(SPECS)
    assert RENAMED['kp'] == 'pd_adrc.kp' and RENAMED['K_T'] == 'dlr.k_t'
    with pytest.raises(ValueError, match=r'^kp: renamed, use pd_adrc\.kp$'):
        TorqueServo({**params(), 'kp': 0.05}, H)
    servo = TorqueServo(params(), H)
    with pytest.raises(ValueError, match=r'^M: renamed, use tdc\.m$'):
        servo.set_params({'M': 1e-5})


@pytest.mark.parametrize('name, value, reason', [
    ('pd_adrc.kp', float('nan'), 'finite'), ('pd_adrc.w0', 0.0, 'below'),
    ('dlr.k_t', 1e3, 'above'), ('controller', 'lqr', 'one of'), ('pd_adrc.use_vff', 1, 'bool'),
    ('tdc.m', -1e-4, 'below')])
def test_bad_values_are_refused_with_a_reason(name, value, reason):
    assert reason in SPECS[name].check(value)
    servo = TorqueServo(params(), H)
    with pytest.raises(ValueError, match=reason):
        servo.set_params({name: value})
    assert servo.params[name] == params()[name]


def test_filter_factor_below_cycle_time_is_refused():
    assert 'td.h0' in servo_params_problem({'td.h0': 5e-4}, H)
    with pytest.raises(ValueError, match='td.h0'):
        TorqueServo(params(**{'td.h0': 5e-4}), H)
    servo = TorqueServo(params(), H)
    with pytest.raises(ValueError, match='td.h0'):
        servo.set_params({'td.h0': 5e-4})
    with pytest.raises(ValueError, match='joint'):
        servo.set_params({'joint': 'joint2'})


def test_names_that_are_not_servo_parameters_are_ignored():
    servo = TorqueServo({**params(), 'cycle_time': 0.001, 'state_timeout': 1.0}, H)
    assert 'cycle_time' not in servo.params


def rig_loop(servo, rig, reference, duration, on_step=None):
    n = int(round(duration / H))
    u = np.empty(n)
    for k in range(n):
        if on_step is not None:
            on_step(k, servo)
        tau_d = reference(rig.t)
        u[k] = servo.step(rig.sensed_torque(), rig.v_m, tau_d)
        rig.step(u[k])
    return u


def test_gain_change_takes_effect_at_the_next_step_without_a_bump():
    rig = SingleJointRig(J4, braked=False)
    servo = TorqueServo(params(), H)
    rig.reset(5.0)
    servo.reset(5.0, 0.0, 5.0)
    change_at = 60  # in the middle of the rise, where the error is large

    def change(k, s):
        if k == change_at:
            s.set_params({'pd_adrc.kp': 3 * params()['pd_adrc.kp'], 'pd_adrc.w0': 600.0})
    u = rig_loop(servo, rig, lambda t: 25.0 if t >= 0.01 else 5.0, 0.4, change)
    untouched = _unchanged_run(lambda t: 25.0 if t >= 0.01 else 5.0, 0.4, 5.0)
    # The change step outputs what the old law commands at that very sample.
    assert u[change_at] == untouched[change_at] and u[change_at + 1] != untouched[change_at + 1]
    steps = np.abs(np.diff(u))
    before = np.max(steps[change_at - 20:change_at - 1])
    assert np.max(steps[change_at:change_at + 20]) < 2.0 * before
    assert servo.controller.gains.kp == pytest.approx(3 * params()['pd_adrc.kp'])
    assert servo.controller.eso.w0 == 600.0
    # The new law is in charge once the blend is over.
    assert abs(servo.offset) < 1e-6 * max(1.0, abs(u[-1]))
    # Without the transfer the output would have jumped by Δkp*kap*e.
    kap = params()['pd_adrc.wc'] * J4.rotor_inertia
    assert 2 * params()['pd_adrc.kp'] * kap * 10.0 > 5 * before


def _unchanged_run(reference, duration, start):
    """The same rig run with the default PD-ADRC and no parameter change."""
    rig = SingleJointRig(J4, braked=False)
    servo = TorqueServo(params(), H)
    rig.reset(start)
    servo.reset(start, 0.0, start)
    return rig_loop(servo, rig, reference, duration)


@pytest.mark.parametrize('name, value', [('blend_time', 0.05), ('tau_limit', 100.0),
                                         ('adrc.w0', 500.0)])
def test_a_change_that_does_not_alter_the_active_law_does_not_transfer(name, value):
    servo = TorqueServo(params(), H)
    servo.reset(10.0, 0.0, 10.0)
    for _ in range(20):
        servo.step(10.1, 0.0, 12.0)
    servo.offset = 0.5  # a blend still running must keep decaying, not restart
    servo.set_params({name: value})
    servo.step(10.1, 0.0, 12.0)
    assert servo.offset == pytest.approx(0.5 * math.exp(-H / servo.params['blend_time']),
                                         rel=1e-12)


def test_the_b0_compensation_uses_the_torque_of_the_prediction():
    """A dm_hat change shifts the ESO's disturbance so that f + b0*u_applied does not jump,
    with u_applied the torque actual of the sample the new gains first predict with."""
    servo = TorqueServo(params(), H)
    servo.reset(10.0, 0.0, 10.0)
    for k in range(30):
        servo.step(10.0, 0.0, 10.0, tau_applied=9.0 + 0.1 * k)
    eso = servo.controller.eso
    before = eso.z[1] + eso.b0 * 12.0
    servo.set_params({'dm_hat': 2.0 * J4.rotor_inertia})
    twin = copy.deepcopy(servo.controller.eso)
    twin.set_gains(eso.w0, 1.0 / (2.0 * J4.rotor_inertia))
    twin.z[1] = before - twin.b0 * 12.0
    twin.update(0.0, 12.0)
    servo.step(10.0, 0.0, 10.0, tau_applied=12.0)
    assert servo.controller.eso.z == pytest.approx(twin.z, rel=1e-12)


@pytest.mark.parametrize('target', [c for c in CONTROLLERS if c != 'pd_adrc'])
def test_controller_switch_is_bumpless_and_the_new_law_tracks(target):
    rig = SingleJointRig(J4, braked=False)
    servo = TorqueServo(params(), H)
    rig.reset(15.0)
    servo.reset(15.0, 0.0, 15.0)
    switch_at = 300

    def switch(k, s):
        if k == switch_at:
            s.set_params({'controller': target})
    u = rig_loop(servo, rig, lambda t: 15.0 + 2.0 * math.sin(2 * math.pi * t), 1.3, switch)
    assert servo.controller.name == target
    untouched = _unchanged_run(lambda t: 15.0 + 2.0 * math.sin(2 * math.pi * t), 1.3, 15.0)
    assert u[switch_at] == untouched[switch_at]  # the old law's output at that sample
    steps = np.abs(np.diff(u))
    # Afterwards no step beyond what the new law does anyway (its own noise ripple; at least
    # 1 Nm, for the quiet low-bandwidth ADRC whose ordinary steps are ~0.4 Nm).
    ordinary = np.max(steps[900:1250])
    assert np.max(steps[switch_at:switch_at + 50]) < max(1.5 * ordinary, 1.0)
    # ...and keeps the torque near the reference: within 1.5 Nm for the stiff laws, within
    # 6 Nm for ADRC, TDC and PID, whose low gains (tuned for the arm's delayed loop) leave part of
    # the free rig's 22 Nm stiction standing.
    tau_d = 15.0 + 2.0 * math.sin(2 * math.pi * rig.t)
    assert abs(rig.tau - tau_d) < (6.0 if target in ('adrc', 'tdc', 'pid') else 1.5)


def _switch_run(target, switch_at, n):
    """The noise-free rig on a slow sine from 15 Nm; the servo switches from PD-ADRC to
    ``target`` at sample ``switch_at`` (never for None). Returns the commands."""
    rig = SingleJointRig(J4, braked=False, sensor_noise=0.0)
    servo = TorqueServo(params(), H)
    rig.reset(15.0)
    servo.reset(15.0, 0.0, 15.0)

    def switch(k, s):
        if target is not None and k == switch_at:
            s.set_params({'controller': target})
    return rig_loop(servo, rig, lambda t: 15.0 + 2.0 * math.sin(2 * math.pi * t), n * H, switch)


@pytest.mark.parametrize('target', [c for c in CONTROLLERS if c != 'pd_adrc'])
def test_controller_switch_jump_is_bounded_by_the_old_laws_command(target, monkeypatch):
    """At the switch sample the command is exactly what the old law (PD-ADRC) commands there;
    at the next sample it is within two of the old law's own per-cycle steps of what the old
    law would command, and within 3 Nm for the next 5 samples. Without the transfer (the new
    law's offset dropped) DLR and PID would be 10-20 Nm off: the bound is what catches a
    missing transfer, not the new law's own ripple."""
    switch_at, n = 300, 310
    old = _switch_run(None, switch_at, n)
    u = _switch_run(target, switch_at, n)
    assert u[:switch_at + 1].tolist() == old[:switch_at + 1].tolist()
    old_step = float(np.max(np.abs(np.diff(old[switch_at - 20:switch_at + 1]))))
    assert 0.1 < old_step < 1.0
    deviation = np.abs(u - old)[switch_at:switch_at + 6]
    assert deviation[1] <= 2.0 * old_step
    assert np.max(deviation) <= 3.0
    monkeypatch.setattr(CONTROLLERS[target].law, 'transfer', lambda self, delta: 0.0)
    without = np.abs(_switch_run(target, switch_at, n) - old)[switch_at:switch_at + 6]
    if target in ('dlr', 'pid'):
        assert without[1] > 10.0 * old_step and np.min(without[1:]) > 3.0
    else:  # ADRC and TDC continue from the old command by themselves on this rig
        assert without[1] <= 2.0 * old_step


def test_non_finite_inputs_hold_the_last_output():
    servo = TorqueServo(params(), H)
    servo.reset(10.0, 0.0, 10.0)
    u = [servo.step(10.0, 0.0, 12.0) for _ in range(5)]
    for bad in (dict(tau=math.nan), dict(v_m=math.inf), dict(tau_d=-math.inf),
                dict(v_ff=math.nan)):
        args = dict(tau=10.0, v_m=0.0, tau_d=12.0, v_ff=0.0) | bad
        assert servo.step(**args) == u[-1]
    assert servo.rejected_samples == 4
    assert math.isfinite(servo.step(10.0, 0.0, 12.0))


def test_output_is_saturated_to_tau_limit():
    servo = TorqueServo(params('dlr', tau_limit=30.0), H)
    servo.reset(0.0, 0.0, 0.0)
    outputs = [servo.step(0.0, 0.0, 100.0) for _ in range(50)]
    assert max(outputs) == 30.0 and min(outputs) >= -30.0


def test_first_step_without_reset_starts_from_the_sensed_torque():
    servo = TorqueServo(params(), H)
    assert servo.step(7.0, 0.0, 7.0) == 7.0


def test_config_servos_yaml_holds_the_tuned_gains_for_every_joint():
    config = load_param_file(CONFIG)
    assert sorted(config) == sorted(f'{j}_torque_servo' for j in ACTUATORS)
    for joint, actuator in ACTUATORS.items():
        values = config[f'{joint}_torque_servo']
        assert values['joint'] == joint and values['controller'] == 'pd_adrc'
        assert values['tau_limit'] == actuator.tau_max
        expected = default_gains(PlantKnowledge(actuator.rotor_inertia, actuator.stiffness,
                                                actuator.tau_max, H))
        for name, value in expected.items():
            assert values[name] == pytest.approx(value, rel=1e-5), (joint, name)
        # every gain of every law under its name now; the two servo options keep defaults
        assert set(SPECS) - set(values) == {'use_dtau_d', 'blend_time'}
        for name, value in values.items():
            assert SPECS[name].check(value) is None
        TorqueServo(values, H)


# -- the servo's own logic, exactly -----------------------------------------------------------

def test_blend_after_a_switch_decays_the_offset_by_exp_minus_h_over_blend_time():
    """Constant inputs into a switch to the stateless DLR: the output at the switch is the old
    law's, then DLR's constant output plus the offset decaying as exp(-k h / blend_time)."""
    servo = TorqueServo(params(**{'blend_time': 0.004}), H)
    servo.reset(10.0, 0.0, 10.0)
    for _ in range(30):
        servo.step(10.0, 0.0, 12.0)
    twin = copy.deepcopy(servo)
    u_old = twin.step(10.0, 0.0, 12.0)
    servo.set_params({'controller': 'dlr'})
    assert servo.step(10.0, 0.0, 12.0) == u_old
    k_t = servo.params['dlr.k_t']
    u_dlr = 12.0 + k_t * 2.0
    assert servo.offset == pytest.approx(u_old - u_dlr, rel=1e-12)
    for k in range(1, 6):
        assert servo.step(10.0, 0.0, 12.0) == pytest.approx(
            u_dlr + (u_old - u_dlr) * math.exp(-k * H / 0.004), rel=1e-12)
    # blend_time 0: the new law at once.
    servo.set_params({'controller': 'pd_adrc', 'blend_time': 0.0})
    servo.step(10.0, 0.0, 12.0)
    servo.set_params({'controller': 'dlr'})
    servo.step(10.0, 0.0, 12.0)
    assert servo.step(10.0, 0.0, 12.0) == pytest.approx(u_dlr, rel=1e-12)


def test_changes_accumulate_until_the_next_step_and_retune_both_filters():
    servo = TorqueServo(params(**{'use_dtau_d': True}), H)
    servo.reset(10.0, 0.0, 10.0)
    servo.set_params({'td.r0': 5e5})
    servo.set_params({'td.h0': 3e-3})
    servo.set_params({'tau_limit': 50.0})
    assert servo.params['td.r0'] != 5e5 and servo.td.r0 != 5e5  # pending
    servo.step(10.0, 0.0, 12.0)
    assert (servo.td.r0, servo.td.h0) == (5e5, 3e-3)
    assert (servo.reference_td.r0, servo.reference_td.h0) == (5e5, 3e-3)
    assert servo.params['tau_limit'] == 50.0
    # A change to the value in force is no change.
    offset = servo.offset
    servo.set_params({'td.r0': 5e5})
    servo.step(10.0, 0.0, 12.0)
    assert servo.offset == pytest.approx(offset * math.exp(-H / 0.02), rel=1e-12, abs=1e-300)


def test_reference_derivatives_come_from_a_second_td_started_at_the_reference():
    from ecat_arm_core.control.tracking_differentiator import TrackingDifferentiator
    p = params('dlr', **{'use_dtau_d': True, 'dlr.d_s': 0.01, 'dlr.k_t': 2.0})
    servo = TorqueServo(p, H)
    servo.reset(10.0, 0.0, 10.0)
    sensed = TrackingDifferentiator(H, p['td.r0'], p['td.h0'])
    sensed.reset(10.0)
    ref = TrackingDifferentiator(H, p['td.r0'], p['td.h0'])
    ref.reset(12.0)
    for k in range(6):
        tau_d = 12.0 + 0.5 * k
        sensed.update(10.0)
        ref.update(tau_d)
        u = servo.step(10.0, 0.0, tau_d)
        law = tau_d + 2.0 * (tau_d - 10.0) + 0.01 * (ref.rate - sensed.rate)
        if k > 0:  # the first step continues from the reset's output
            assert u == pytest.approx(law + servo.offset, rel=1e-12)
    # Switched off, the derivatives are 0; switched on again the TD restarts at tau_d.
    servo.set_params({'use_dtau_d': False})
    servo.step(10.0, 0.0, 20.0)
    offset = servo.offset
    assert servo.step(10.0, 0.0, 20.0) == pytest.approx(
        20.0 + 2.0 * 10.0 - 0.01 * servo.td.rate + offset * math.exp(-H / 0.02), rel=1e-12)
    servo.set_params({'use_dtau_d': True})
    servo.step(10.0, 0.0, 30.0)  # applied after this step's filters ran
    servo.step(10.0, 0.0, 30.0)
    assert servo.reference_td.value == 30.0 and servo.reference_td.rate == 0.0


def test_the_observers_get_the_torque_actual_or_else_the_last_output():
    a, b = TorqueServo(params(), H), TorqueServo(params(), H)
    for servo in (a, b):
        servo.reset(10.0, 0.0, 10.0)
    for _ in range(5):
        u = a.step(10.0, 0.01, 12.0)
        assert b.step(10.0, 0.01, 12.0, tau_applied=b.u) == u
    assert a.controller.eso.z == b.controller.eso.z
    a.step(10.0, 0.01, 12.0, tau_applied=3.0)
    b.step(10.0, 0.01, 12.0)
    assert a.controller.eso.z != b.controller.eso.z
    assert a.step(10.0, 0.0, 12.0, tau_applied=math.nan) == a.u  # non-finite torque actual
    assert a.rejected_samples == 1


def test_reset_starts_every_state_from_the_given_equilibrium():
    servo = TorqueServo(params('adrc'), H)
    servo.offset = 3.0
    servo.reset(8.0, 0.2, 9.0)
    assert (servo.u, servo.offset) == (9.0, 0.0)
    assert (servo.td.value, servo.td.rate) == (8.0, 0.0)
    b0 = servo.controller.eso.b0
    assert servo.controller.eso.z == [8.0, 0.0, -b0 * 9.0]
    # The first step continues from u (then blends into the law).
    assert servo.step(8.0, 0.2, 8.0) == 9.0
    for name, args in (('tau', (math.nan, 0.0)), ('v_m', (0.0, math.inf)),
                       ('u', (0.0, 0.0, -math.inf))):
        with pytest.raises(ValueError, match=rf'^reset: {name} must be finite, got '):
            servo.reset(*args)


def test_a_lowered_limit_holds_at_once_and_a_raised_one_from_the_next_step():
    servo = TorqueServo(params('dlr', tau_limit=100.0, blend_time=0.0), H)
    servo.reset(0.0, 0.0, 80.0)
    servo.set_params({'tau_limit': 30.0})
    assert servo.step(0.0, 0.0, math.nan) == 30.0  # held, already within the new limit
    servo.set_params({'tau_limit': 90.0})
    assert servo.step(0.0, 0.0, math.nan) == 30.0  # the higher limit is not in force yet
    assert servo.step(0.0, 0.0, 500.0) == 30.0     # the first step continues from the output
    assert servo.step(0.0, 0.0, 500.0) == 90.0 and servo.u == 90.0
    servo.set_params({'tau_limit': 20.0})
    assert servo.step(0.0, 0.0, -500.0) == -20.0


def test_servo_refuses_bad_settings_with_the_exact_reason():
    with pytest.raises(ValueError, match=r'^cycle_time must be a positive time, got 0\.0$'):
        TorqueServo(params(), 0.0)
    with pytest.raises(ValueError, match=r'^cycle_time must be a positive time, got inf$'):
        TorqueServo(params(), math.inf)
    servo = TorqueServo(params(), H)
    with pytest.raises(ValueError, match=r'^joint is fixed while the servo runs$'):
        servo.set_params({'joint': 'joint2'})
    servo.set_params({'joint': 'joint4'})  # the same joint is no change
    with pytest.raises(ValueError, match=r'^td\.h0=0\.0005 must be at least the cycle time '
                                         r'0\.001$'):
        servo.set_params({'td.h0': 5e-4})
    assert servo_params_problem({'td.h0': 1e-3 * (1 - 1e-10)}, 1e-3) is None
    assert servo_params_problem({}, 1e-3) is None
    with pytest.raises(ValueError, match=r"^td\.h0 must be a number, got 'x'$"):
        servo_params_problem({'td.h0': 'x'}, 1e-3)
    with pytest.raises(ValueError, match=r'^td\.h0 must be a number, got True$'):
        servo_params_problem({'td.h0': True}, 1e-3)
    # A set of values refused as a whole applies nothing, also not later.
    with pytest.raises(ValueError, match='td.h0'):
        servo.set_params({'td.r0': 7e5, 'td.h0': 5e-4})
    servo.step(0.0, 0.0, 0.0)
    assert servo.params['td.r0'] != 7e5


def test_a_law_that_overflows_is_held_and_restarted():
    servo = TorqueServo(params('dlr', **{'dlr.k_t': 100.0}), H)
    servo.reset(0.0, 0.0, 5.0)
    assert servo.step(0.0, 0.0, 1e307) == 5.0   # k_t * 1e307 overflows: held
    assert servo.rejected_samples == 1
    u = servo.step(0.0, 0.0, 1.0)               # restarted: continues from the held output
    assert u == 5.0
    assert servo.step(0.0, 0.0, 1.0) != 5.0


@pytest.mark.parametrize('name, value', [('td.r0', 5e5), ('td.h0', 3e-3)])
def test_one_td_factor_alone_retunes_both_filters(name, value):
    servo = TorqueServo(params(**{'use_dtau_d': True}), H)
    servo.reset(10.0, 0.0, 10.0)
    other = 'td.h0' if name == 'td.r0' else 'td.r0'
    servo.set_params({name: value})
    servo.step(10.0, 0.0, 12.0)
    attribute = {'td.r0': 'r0', 'td.h0': 'h0'}
    for td in (servo.td, servo.reference_td):
        assert getattr(td, attribute[name]) == value
        assert getattr(td, attribute[other]) == params()[other]


def test_a_switch_from_an_overflowing_old_law_continues_from_the_last_output():
    servo = TorqueServo(params('dlr', **{'dlr.k_t': 100.0, 'blend_time': 0.0}), H)
    servo.reset(0.0, 0.0, 5.0)
    for _ in range(3):
        u = servo.step(0.0, 0.0, 0.01)
    assert u == pytest.approx(1.01)
    servo.set_params({'controller': 'pid'})
    # The old law would command 1e307 + 100 * 1e307 = inf: the transfer takes the last output.
    assert servo.step(0.0, 0.0, 1e307) == u
    assert servo.controller.name == 'pid' and math.isfinite(servo.controller.integral)


def test_reset_output_defaults_to_zero():
    servo = TorqueServo(params(), H)
    servo.reset(10.0, 0.0)
    assert servo.u == 0.0
    assert servo.step(10.0, 0.0, 10.0) == 0.0


def test_the_servos_own_parameters_as_ecat_arm_param_shows_them():
    """Built inside the test (the module's SPECS are built once, at import): name, default,
    description, range, read-only and choices of the servo's own parameters."""
    from ecat_arm_core.parameters import joint_names
    own = servo_parameters()[:9]
    assert [(s.name, s.default, s.description, s.low, s.high, s.read_only) for s in own] == [
        ('joint', 'joint1', 'joint this servo drives', None, None, True),
        ('controller', 'pd_adrc', 'torque control law', None, None, False),
        ('dm_hat', 1.8, 'estimated rotor inertia Dm, link-referred (kg m^2)', 1e-3, 100.0,
         False),
        ('km_hat', 12000.0, 'estimated joint stiffness Km (Nm/rad)', 10.0, 1e6, False),
        ('tau_limit', 176.0, 'motor torque command limit (Nm)', 0.1, 5000.0, False),
        ('td.r0', pytest.approx(2346666.6666666665, rel=1e-12),
         'TD speed factor: acceleration bound of the filtered torque (Nm/s^2)', 1.0, 1e9, False),
        ('td.h0', 0.0015, 'TD filter factor (s), at least the cycle time', 1e-4, 0.1, False),
        ('use_dtau_d', False, 'differentiate the desired torque with a second TD (dtau_d, '
         'ddtau_d); otherwise they are 0', None, None, False),
        ('blend_time', 0.02, 'bumpless transfer: time constant with which the output offset '
         'after a gain change or controller switch decays (s)', 0.0, 10.0, False)]
    assert own[0].choices == tuple(joint_names()) and own[1].choices == tuple(CONTROLLERS)
    fresh = TorqueServo({}, H)
    assert fresh.params['joint'] == 'joint1' and fresh.controller.name == 'pd_adrc'
    assert (fresh.u, fresh.offset, fresh.rejected_samples) == (0.0, 0.0, 0)


def test_unknown_names_anywhere_in_the_parameters_are_skipped_not_the_rest():
    servo = TorqueServo({'cycle_time': 0.001, 'pd_adrc.kp': 0.123, 'state_timeout': 1.0,
                         'pd_adrc.kd': 0.0045}, H)
    assert servo.params['pd_adrc.kp'] == 0.123 and servo.params['pd_adrc.kd'] == 0.0045


def test_first_step_without_reset_gives_the_torque_actual_to_the_observers():
    a, b = TorqueServo(params(), H), TorqueServo(params(), H)
    b.reset(7.0, 0.1, 7.0)
    a.step(7.0, 0.1, 7.0, tau_applied=3.0)
    b.step(7.0, 0.1, 7.0, tau_applied=3.0)
    assert a.controller.eso.z == b.controller.eso.z
    c = TorqueServo(params(), H)
    c.step(7.0, 0.1, 7.0)
    assert c.controller.eso.z != a.controller.eso.z


def test_every_overflow_is_counted_and_the_filter_factor_edge_is_allowed():
    servo = TorqueServo(params('dlr', **{'dlr.k_t': 100.0}), H)
    servo.reset(0.0, 0.0, 5.0)
    for count in (1, 2, 3):
        servo.step(0.0, 0.0, 1e307)
        assert servo.rejected_samples == count
    assert servo_params_problem({'td.h0': 1e-3 * (1.0 - 1e-9)}, 1e-3) is None
    assert servo_params_problem({'td.h0': 1e-3 * (1.0 - 2e-9)}, 1e-3) is not None
