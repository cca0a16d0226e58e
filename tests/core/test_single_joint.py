"""SingleJointRig: equilibrium, the actuator's resonance, stiction, the sensor, determinism."""
from __future__ import annotations

import math

import numpy as np
import pytest

from ecat_arm_core.actuator import ACTUATORS
from ecat_arm_core.single_joint import SingleJointRig

J4 = ACTUATORS['joint4']


@pytest.mark.parametrize('braked', [True, False])
def test_equilibrium_is_held_by_the_matching_motor_torque(braked):
    rig = SingleJointRig(J4, braked=braked, friction=False, sensor_noise=0.0)
    rig.reset(12.0)
    for _ in range(200):
        rig.step(12.0)
    assert rig.tau == pytest.approx(12.0, abs=1e-9)
    assert rig.v_m == pytest.approx(0.0, abs=1e-9)
    if not braked:
        assert rig.q == pytest.approx(12.0 / rig.env_stiffness, rel=1e-9)


def test_braked_open_loop_rings_at_sqrt_km_over_dm():
    rig = SingleJointRig(J4, braked=True, friction=False, sensor_noise=0.0)
    rig.reset(0.0)
    tau = []
    for _ in range(400):
        rig.step(10.0)
        tau.append(rig.tau)
    tau = np.array(tau) - 10.0
    crossings = np.nonzero(np.diff(np.sign(tau)) != 0)[0]
    w_d = math.pi / np.mean(np.diff(crossings[:8]) * rig.h)
    zeta = J4.motor_damping / (2 * math.sqrt(J4.stiffness * J4.rotor_inertia))
    assert w_d == pytest.approx(math.sqrt(J4.stiffness / J4.rotor_inertia * (1 - zeta ** 2)),
                                rel=0.01)


def test_elastic_static_gain_and_link_deflection():
    rig = SingleJointRig(J4, braked=False, friction=False, sensor_noise=0.0)
    rig.reset(0.0)
    for _ in range(3000):
        rig.step(20.0)
    assert rig.tau == pytest.approx(20.0, abs=1e-3)
    assert rig.q == pytest.approx(20.0 / rig.env_stiffness, rel=1e-3)


def test_stiction_holds_the_rotor_until_the_net_torque_exceeds_fs():
    rig = SingleJointRig(J4, braked=True, sensor_noise=0.0)
    rig.reset(10.0)
    for _ in range(100):
        rig.step(10.0 + 0.95 * J4.static_friction)
    assert rig.tau == pytest.approx(10.0, abs=1e-12)  # stuck: not a micro-radian of motion
    for _ in range(100):
        rig.step(10.0 + 1.2 * J4.static_friction)
    assert rig.tau > 10.5


def test_sensor_noise_quantisation_and_determinism():
    def readings(seed):
        rig = SingleJointRig(J4, braked=True, sensor_resolution=0.01, seed=seed)
        rig.reset(5.0)
        return np.array([rig.sensed_torque() for _ in range(4000)])
    a, b, c = readings(3), readings(3), readings(4)
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    assert np.std(a) == pytest.approx(J4.sensor_noise, rel=0.05)
    assert np.mean(a) == pytest.approx(5.0, abs=0.005)
    assert np.allclose(a / 0.01, np.round(a / 0.01), atol=1e-9)


def test_motor_velocity_is_the_encoder_difference_over_a_cycle():
    rig = SingleJointRig(J4, braked=True, friction=False, sensor_noise=0.0)
    rig.reset(0.0)
    qm0 = rig.encoder()
    rig.step(30.0)
    assert rig.v_m == pytest.approx((rig.encoder() - qm0) / rig.h, rel=1e-12)
    assert rig.v_m > 0.0
    res = rig.encoder_resolution
    assert (rig.v_m * rig.h / res) == pytest.approx(round(rig.v_m * rig.h / res), abs=1e-6)


@pytest.mark.parametrize('kwargs, match', [
    (dict(cycle_time=0.0), 'cycle_time'), (dict(env_stiffness=-1.0), 'env_stiffness'),
    (dict(sensor_noise=math.nan), 'sensor_noise'), (dict(link_steps=0), 'link_steps')])
def test_bad_rig_settings_are_refused(kwargs, match):
    with pytest.raises(ValueError, match=match):
        SingleJointRig(J4, braked=False, **kwargs)


def test_elastic_rig_senses_the_torque_against_the_integrated_link():
    rig = SingleJointRig(J4, braked=False, friction=False, sensor_noise=0.0, joint_damping=5.0)
    rig.reset(0.0)
    off_assumed = 0.0
    for k in range(300):
        rig.step(30.0 if k < 150 else 5.0)
        qm, vm = float(rig.actuator.qm[0]), float(rig.actuator.vm[0])
        assert rig.tau == J4.stiffness * (qm - rig.q) + 5.0 * (vm - rig.dq)
        off_assumed = max(off_assumed, abs(float(rig.actuator.tau_spring[0]) - rig.tau))
    assert off_assumed > 1e-3  # what the integration assumed for the link is not where it is
