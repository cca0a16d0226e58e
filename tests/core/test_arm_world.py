"""The PyBullet arm coupled to the actuators: integration accuracy against a 20 kHz reference,
contact stiffness, the F/T sensor, gravity against Pinocchio, independent clients."""
from __future__ import annotations

import numpy as np
import pinocchio as pin
import pybullet
import pytest

from ecat_arm_core import calibration
from ecat_arm_core.arm_world import (
    DEFAULT_INITIAL_POSITIONS,
    ArmWorld,
    ToolSpec,
    default_urdf,
    urdf_with_tool,
)
from ecat_arm_core.hardware import actuator_from_parameters, resolve_parameters

PRESS_JOINT = 3  # joint 4 presses the tool down at the default pose


NO_FRICTION = {f'joint{i}.{name}': 0.0 for i in range(1, 8)
               for name in ('coulomb_friction', 'static_friction')}


def _free_swing(max_time_step: float, substep: float, duration: float = 0.5,
                friction: bool = True) -> np.ndarray:
    """Link trajectory (one row per 1 ms) of the free arm under gravity after a 5 Nm motor
    torque step on every joint, from rest with unloaded springs."""
    world = ArmWorld(max_time_step=max_time_step)
    overrides = {} if friction else dict(NO_FRICTION)
    actuator = actuator_from_parameters(resolve_parameters({'actuator_substep': substep,
                                                            **overrides}))
    actuator.reset(world.joint_state()[0])
    tau_m = np.full(7, 5.0)
    rows = []
    for _ in range(int(round(duration / 1e-3))):
        world.advance(actuator, tau_m, 1e-3)
        rows.append(world.joint_state()[0])
    world.close()
    return np.array(rows)


@pytest.mark.parametrize('friction, swing', [(True, 0.15), (False, 0.4)])
def test_two_khz_coupling_tracks_a_20_khz_integration_within_1e_3_rad(friction, swing):
    reference = _free_swing(5e-5, 5e-5, friction=friction)
    coupled = _free_swing(5e-4, 1e-4, friction=friction)
    assert np.ptp(reference, axis=0).max() > swing  # a large, fast motion, not a rest test
    assert np.abs(coupled - reference).max() < 1e-3


def test_spring_torque_once_per_1_khz_step_is_far_off():
    """The same check catches the naive coupling (one link step per bus cycle)."""
    reference = _free_swing(5e-5, 5e-5, duration=0.2)
    naive = _free_swing(1e-3, 1e-4, duration=0.2)
    assert np.abs(naive - reference).max() > 1e-2


def _press(environment: str, extra_torques: list[float], **kwargs: float
           ) -> list[tuple[float, float, np.ndarray, np.ndarray]]:
    """Joint 4 presses the tool down with the other motors braked and the springs carrying
    gravity; for each extra joint-4 motor torque: (normal force, penetration, wrench,
    contact force) at rest. Friction off so the motor torque is what the spring carries."""
    world = ArmWorld(environment=environment, **kwargs)
    values = resolve_parameters(NO_FRICTION)
    actuator = actuator_from_parameters(values)
    q0, _ = world.joint_state()
    gravity = world.gravity_torques(q0)
    actuator.reset(q0 + gravity / actuator.stiffness)
    locked = np.ones(7, dtype=bool)
    locked[PRESS_JOINT] = False
    results = []
    for extra in extra_torques:
        command = gravity.copy()
        command[PRESS_JOINT] += extra
        for _ in range(1500):
            world.advance(actuator, command, 1e-3, locked)
        wrench, _, contact = world.tool_readings()
        results.append((-contact[2], world.penetration(), wrench, contact))
    world.close()
    return results


@pytest.mark.parametrize('environment, stiffness', [('rigid', 1e6), ('elastic', 5e3)])
def test_static_contact_force_is_the_nominal_stiffness_times_penetration(environment, stiffness):
    for normal, depth, _, _ in _press(environment, [8.0, 16.0]):
        assert normal > 15.0
        assert normal / depth == pytest.approx(stiffness, rel=0.1)


def test_contact_stiffness_and_damping_by_argument():
    (normal, depth, _, _), = _press('elastic', [8.0], stiffness=2500.0, damping=30.0)
    assert normal / depth == pytest.approx(2500.0, rel=0.1)


def test_ft_sensor_reads_the_contact_force_in_its_frame():
    world = ArmWorld(environment='rigid')
    _, rotation = world.sensor_pose()
    world.close()
    (normal, _, wrench, contact), = _press('rigid', [12.0])
    # The sensor sees the environment's force on the tool (= -F_e) in its own frame; the tool
    # points down, so pressing reads fz = -normal (the paper's f_z < 0 convention).
    np.testing.assert_allclose(rotation @ wrench[:3], -contact, atol=0.05 * normal)
    assert wrench[2] == pytest.approx(-normal, rel=0.01)
    # The wheel rim is on the sensor axis: the normal force has no moment about it.
    assert np.abs(wrench[3:]).max() < 0.01 * normal * ToolSpec().tip_offset


def test_sliding_friction_opposes_the_motion_of_the_tool():
    world = ArmWorld(environment='rigid', tool=ToolSpec(friction=0.2))
    values = resolve_parameters(NO_FRICTION)
    actuator = actuator_from_parameters(values)
    q0, _ = world.joint_state()
    gravity = world.gravity_torques(q0)
    actuator.reset(q0 + gravity / actuator.stiffness)
    locked = np.array([False, True, True, False, True, True, True])
    command = gravity.copy()
    command[PRESS_JOINT] += 16.0
    for _ in range(800):
        world.advance(actuator, command, 1e-3, locked)
    command[0] += 20.0  # turn the arm about the vertical axis: the tool slides along y
    for _ in range(200):
        world.advance(actuator, command, 1e-3, locked)
    before = world.tool_position()
    world.advance(actuator, command, 1e-3, locked)
    velocity = (world.tool_position() - before) / 1e-3
    contact = world.contact_force()
    world.close()
    assert abs(velocity[1]) > 0.05
    # The tool drags the surface along with it: F_e along the sliding direction, mu * normal.
    assert np.sign(contact[1]) == np.sign(velocity[1])
    assert abs(contact[1]) == pytest.approx(0.2 * -contact[2], rel=0.05)


def test_gravity_torques_match_pinocchio_on_the_same_urdf():
    world = ArmWorld()
    text, _ = urdf_with_tool(default_urdf(), ToolSpec())
    model = pin.buildModelFromXML(text)
    data = model.createData()
    rng = np.random.default_rng(1)
    for _ in range(3):
        q = rng.uniform(-1.5, 1.5, 7)
        expected = pin.computeGeneralizedGravity(model, data, q)
        np.testing.assert_allclose(world.gravity_torques(q), expected, rtol=1e-9, atol=1e-9)
    world.close()


def test_surface_sits_gap_below_the_tool_at_the_initial_pose():
    world = ArmWorld(environment='elastic', gap=0.004)
    tip = world.tool_position()
    assert world.surface_height == pytest.approx(tip[2] - 0.004, abs=1e-12)
    assert world.penetration() == 0.0
    world.close()


def test_worlds_in_one_process_are_independent_and_deterministic():
    first, second = ArmWorld(), ArmWorld()
    actuators = [actuator_from_parameters(resolve_parameters({})) for _ in range(2)]
    for world, actuator in zip((first, second), actuators):
        actuator.reset(world.joint_state()[0])
    for _ in range(100):
        for world, actuator in zip((first, second), actuators):
            world.advance(actuator, np.full(7, 30.0), 1e-3)
    np.testing.assert_array_equal(first.joint_state()[0], second.joint_state()[0])
    first.reset()
    assert np.any(first.joint_state()[0] != second.joint_state()[0])
    first.close()
    second.close()


def test_bad_world_arguments_raise_value_errors(tmp_path):
    with pytest.raises(ValueError, match='environment must be one of'):
        ArmWorld(environment='sand')
    with pytest.raises(ValueError, match='URDF not found'):
        ArmWorld(urdf=str(tmp_path / 'missing.urdf'))
    with pytest.raises(ValueError, match='initial_positions'):
        ArmWorld(initial_positions=[0.0] * 6)
    with pytest.raises(ValueError, match='no revolute joint'):
        ArmWorld(joints=['lbr_iiwa_joint_1'] * 6 + ['elbow'])


def test_link_inertias_are_the_diagonal_of_the_plants_mass_matrix_in_pybullet():
    # Pinocchio's model of the URDF and the tool body against the plant PyBullet integrates
    world = ArmWorld(tool=calibration.hardware_tool())
    q = [0.3, -0.5, 0.2, 1.1, -0.4, -1.0, 0.7]
    plant = np.array(pybullet.calculateMassMatrix(world._body, q,
                                                  physicsClientId=world._client))
    np.testing.assert_allclose(calibration.link_inertias(q), np.diag(plant), rtol=1e-9)
    start = calibration.link_inertias()  # the hardware's initial positions
    np.testing.assert_allclose(start, calibration.link_inertias(DEFAULT_INITIAL_POSITIONS))
    assert not np.allclose(start, calibration.link_inertias(q), rtol=1e-3)
