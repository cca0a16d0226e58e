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
    assert break_away is not None
    assert break_away == pytest.approx(f_s, rel=0.05)
    assert break_away >= f_s  # never before the static level
