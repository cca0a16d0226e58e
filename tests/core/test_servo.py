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
