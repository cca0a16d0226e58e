"""Motor friction: the Stribeck curve, true stiction, and break-away on a free joint of the arm."""
from __future__ import annotations

import math

import numpy as np
import pytest

from ecat_arm_core.arm_world import ArmWorld
from ecat_arm_core.friction import StribeckFriction
from ecat_arm_core.hardware import actuator_from_parameters, resolve_parameters

F_C, F_S, V_S, F_V = 15.0, 22.0, 0.01, 0.5


def test_sliding_friction_follows_the_stribeck_curve():
    friction = StribeckFriction([F_C] * 4, [F_S] * 4, [V_S] * 4, [F_V] * 4)
    v = np.array([V_S, -V_S, 0.1, -2.0])
    expected = [F_C + (F_S - F_C) * math.exp(-1.0) + F_V * V_S,
                -(F_C + (F_S - F_C) * math.exp(-1.0) + F_V * V_S),
                F_C + (F_S - F_C) * math.exp(-100.0) + F_V * 0.1,
                -(F_C + 2.0 * F_V)]
    np.testing.assert_allclose(friction.sliding(v), expected, rtol=1e-12)
    # Continuous with the static level at v -> 0+.
    assert friction.sliding(np.full(4, 1e-9))[0] == pytest.approx(F_S, rel=1e-6)


def test_stiction_reacts_to_the_applied_torque_up_to_the_static_level():
    friction = StribeckFriction([F_C] * 3, [F_S] * 3, [V_S] * 3, [0.0] * 3)
    applied = np.array([10.0, -21.9, 30.0])
    at_rest = np.zeros(3)
    np.testing.assert_array_equal(friction.torque(at_rest, applied), [10.0, -21.9, F_S])
    np.testing.assert_array_equal(friction.sticks(at_rest, applied), [True, True, False])
    assert not friction.sticks(np.array([0.1, 0.0, 0.0]), applied)[0]


def test_static_friction_below_coulomb_is_refused():
    with pytest.raises(ValueError, match='static_friction must be >= coulomb_friction'):
        StribeckFriction([10.0], [8.0], [V_S], [0.0])
    with pytest.raises(ValueError, match='stribeck_velocity'):
        StribeckFriction([10.0], [12.0], [0.0], [0.0])


def _joint1_rig() -> tuple[ArmWorld, object, np.ndarray, np.ndarray]:
    """The iiwa with every motor braked but joint 1's (vertical axis: no gravity load), springs
    carrying gravity, design friction (joint 1: F_s = 25 Nm)."""
    values = resolve_parameters({})
    world = ArmWorld()
    actuator = actuator_from_parameters(values)
    q0, _ = world.joint_state()
    gravity = world.gravity_torques(q0)
    actuator.reset(q0 + gravity / actuator.stiffness)
    locked = np.array([False] + [True] * 6)
    return world, actuator, gravity, locked


def test_torque_below_static_friction_leaves_the_free_joint_exactly_at_rest():
    world, actuator, gravity, locked = _joint1_rig()
    f_s = actuator.friction.static[0]
    command = gravity.copy()
    command[0] = 0.95 * f_s
    q_start = world.joint_state()[0][0]
    for _ in range(1000):  # 1 s at 1 kHz
        world.advance(actuator, command, 1e-3, locked)
        assert actuator.vm[0] == 0.0
    assert actuator.tau_friction[0] == pytest.approx(0.95 * f_s, abs=1e-6)
    assert abs(world.joint_state()[0][0] - q_start) < 1e-9
    # Above F_s the same joint moves.
    command[0] = 1.1 * f_s
    for _ in range(300):
        world.advance(actuator, command, 1e-3, locked)
    assert actuator.vm[0] > 0.05
    assert world.joint_state()[0][0] - q_start > 2e-3
    world.close()


def test_break_away_torque_of_a_slow_ramp_is_the_static_friction():
    world, actuator, gravity, locked = _joint1_rig()
    f_s = actuator.friction.static[0]
    command = gravity.copy()
    ramp = 10.0  # Nm/s, 0.01 Nm per 1 ms cycle
    break_away = None
    for k in range(3000):
        command[0] = 15.0 + ramp * k * 1e-3
        world.advance(actuator, command, 1e-3, locked)
        if actuator.vm[0] != 0.0:
            break_away = command[0] - actuator.tau_spring[0]  # net torque on the rotor
            break
    world.close()
    assert f_s == 25.0  # joint 1's design F_s (docs/design.md §3)
    assert break_away is not None
    # Never before the static level, and within the cycle's ramp increment (0.01 Nm) after it.
    assert f_s < break_away <= f_s + ramp * 1e-3


# -- stiction at its exact level -------------------------------------------------------------

def test_stick_band_edge_is_exactly_the_static_level_not_the_coulomb_level():
    friction = StribeckFriction([F_C] * 6, [F_S] * 6, [V_S] * 6, [F_V] * 6)
    at_rest = np.zeros(6)
    above = np.nextafter(F_S, math.inf)
    applied = np.array([F_S, -F_S, above, -above, 1e6, F_C + 1.0])
    np.testing.assert_array_equal(friction.sticks(at_rest, applied),
                                  [True, True, False, False, False, True])
    # The reaction: the applied torque inside the band, exactly +-F_s beyond it (22 Nm: not
    # F_c = 15 Nm, not 22.88 = 1.04 F_s).
    np.testing.assert_array_equal(friction.torque(at_rest, applied),
                                  [F_S, -F_S, F_S, -F_S, F_S, F_C + 1.0])
    # Moving joints slide whatever the applied torque; at v = 0 the sliding curve is 0.
    v = np.array([1e-3, -1e-3, 0.0, 0.0, 0.0, 0.0])
    assert friction.sticks(v, np.zeros(6)).tolist() == [False, False, True, True, True, True]
    level = F_C + (F_S - F_C) * math.exp(-0.01)
    # numpy's vectorised exp and math.exp may differ in the last bit (CPU-dependent SIMD
    # paths): the curve is checked to 1e-14, which no wrong level or term passes.
    np.testing.assert_allclose(friction.torque(v, np.full(6, 100.0))[:2],
                               [level + F_V * 1e-3, -level - F_V * 1e-3], rtol=1e-14, atol=0)
    np.testing.assert_array_equal(friction.sliding(np.zeros(6)), np.zeros(6))


def test_per_joint_levels_are_kept_per_joint():
    friction = StribeckFriction([1.0, 2.0], [3.0, 5.0], [0.1, 0.2], [0.5, 0.0])
    assert friction.n == 2
    np.testing.assert_array_equal(friction.torque(np.zeros(2), np.array([9.0, -9.0])),
                                  [3.0, -5.0])
    np.testing.assert_allclose(friction.sliding(np.array([0.1, -0.2])),
                               [1.0 + 2.0 * math.exp(-1.0) + 0.05, -(2.0 + 3.0 * math.exp(-1.0))],
                               rtol=1e-15)
    scalar = StribeckFriction(1.0, 2.0, 0.5, 0.0)
    assert scalar.n == 1 and scalar.static.tolist() == [2.0]


@pytest.mark.parametrize('args, message', [
    (([-1.0], [2.0], [0.1], [0.0]), 'coulomb_friction must be >= 0'),
    (([1.0], [2.0], [0.1], [-0.1]), 'viscous_friction must be >= 0'),
    (([1.0], [2.0], [-0.1], [0.0]), 'stribeck_velocity must be > 0'),
    (([1.0, 1.0], [2.0], [0.1], [0.0]), 'static_friction has 1 values, expected 2'),
    (([[1.0]], [2.0], [0.1], [0.0]), 'coulomb_friction must be a 1-D array'),
    (([1.0], [math.inf], [0.1], [0.0]), 'static_friction must be finite'),
    (([1.0], [2.0], [0.1], [math.nan]), 'viscous_friction must be finite'),
])
def test_bad_friction_parameters_are_refused(args, message):
    with pytest.raises(ValueError, match=message):
        StribeckFriction(*args)
    # The edges themselves are allowed: F_c = 0, F_s = F_c, F_v = 0.
    StribeckFriction([0.0], [0.0], [1e-9], [0.0])


def test_break_away_of_the_papers_22_nm_joint_is_22_nm():
    """Joint 4's actuator (the paper's F_s = 22 Nm) on the braked rig, rotor at rest, spring
    relaxed: a motor torque of exactly 22 Nm holds it, the next double above breaks away, and a
    slow ramp breaks away within its 1 mNm increment above 22 Nm."""
    from ecat_arm_core.actuator import ACTUATORS
    from ecat_arm_core.hardware import resolve_parameters
    from ecat_arm_core.single_joint import SingleJointRig

    j4 = ACTUATORS['joint4']
    assert (j4.static_friction, j4.coulomb_friction) == (22.0, 15.0)
    assert resolve_parameters({})['joint4.static_friction'] == 22.0
    rig = SingleJointRig(j4, braked=True, sensor_noise=0.0)
    rig.reset(0.0)
    for _ in range(50):
        rig.step(22.0)
    assert rig.actuator.vm[0] == 0.0 and rig.tau == 0.0
    assert rig.actuator.tau_friction[0] == 22.0
    rig.step(float(np.nextafter(22.0, math.inf)))
    assert rig.actuator.vm[0] > 0.0

    rig.reset(0.0)
    tau_m = 21.9
    while rig.actuator.vm[0] == 0.0 and tau_m < 30.0:
        tau_m = round(tau_m + 0.001, 3)
        rig.step(tau_m)
    assert tau_m == 22.001
