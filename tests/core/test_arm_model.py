"""ArmModel (Pinocchio) against PyBullet on the same URDF and against finite differences."""
from __future__ import annotations

import numpy as np
import pinocchio as pin
import pybullet as pb
import pytest

from ecat_arm_core.arm_model import ArmModel, default_urdf

TOOL = (0.0, 0.0, 0.1)


@pytest.fixture(scope='module')
def bullet():
    client = pb.connect(pb.DIRECT)
    pb.setGravity(0, 0, -9.81, physicsClientId=client)
    body = pb.loadURDF(default_urdf(), useFixedBase=True, flags=pb.URDF_USE_INERTIA_FROM_FILE,
                       physicsClientId=client)
    yield client, body
    pb.disconnect(client)


@pytest.fixture(scope='module')
def model() -> ArmModel:
    return ArmModel(tool_offset=TOOL)


def _states(count: int, seed: int = 1):
    rng = np.random.default_rng(seed)
    for _ in range(count):
        yield rng.uniform(-2.0, 2.0, 7), rng.uniform(-2.0, 2.0, 7), rng.uniform(-5.0, 5.0, 7)


def test_gravity_matches_pybullet_inverse_dynamics_at_rest(bullet, model):
    client, body = bullet
    for q, _, _ in _states(10):
        expected = np.array(pb.calculateInverseDynamics(body, q.tolist(), [0.0] * 7, [0.0] * 7,
                                                        physicsClientId=client))
        assert np.allclose(model.gravity(q), expected, rtol=1e-6, atol=1e-6 * np.abs(
            expected).max())


def test_inverse_dynamics_matches_pybullet_at_random_states(bullet, model):
    client, body = bullet
    for q, v, a in _states(10, seed=2):
        expected = np.array(pb.calculateInverseDynamics(body, q.tolist(), v.tolist(), a.tolist(),
                                                        physicsClientId=client))
        got = model.inverse_dynamics(q, v, a)
        assert np.max(np.abs(got - expected)) <= 1e-6 * np.max(np.abs(expected))


def test_mass_matrix_and_coriolis_reassemble_rnea(model):
    for q, v, a in _states(5, seed=3):
        d = model.mass_matrix(q)
        assert np.allclose(d, d.T) and np.all(np.linalg.eigvalsh(d) > 0.0)
        rhs = d @ a + model.coriolis(q, v) @ v + model.gravity(q)
        assert np.allclose(rhs, model.inverse_dynamics(q, v, a), atol=1e-10)
        state = model.state(q, v)
        assert np.allclose(state.mass_matrix, d, atol=1e-12)
        assert np.allclose(state.nonlinear, model.inverse_dynamics(q, v, np.zeros(7)),
                           atol=1e-10)


def test_jacobian_matches_finite_differences_of_forward_kinematics(model):
    eps = 1e-6
    for q, _, _ in _states(5, seed=4):
        p0, r0 = model.tool_pose(q)
        fd = np.zeros((6, 7))
        for i in range(7):
            dq = np.zeros(7)
            dq[i] = eps
            p1, r1 = model.tool_pose(q + dq)
            fd[:3, i] = (p1 - p0) / eps
            fd[3:, i] = pin.log3(r1 @ r0.T) / eps  # world-frame rotation vector
        assert np.max(np.abs(model.jacobian(q) - fd)) < 1e-5


def test_jacobian_matches_pybullet_calculate_jacobian(bullet, model):
    client, body = bullet
    for q, _, _ in _states(5, seed=5):
        for i in range(7):
            pb.resetJointState(body, i, q[i], physicsClientId=client)
        # PyBullet takes the point in the last link's URDF frame (same as the flange frame).
        lin, ang = pb.calculateJacobian(body, 6, list(TOOL), q.tolist(), [0.0] * 7, [0.0] * 7,
                                        physicsClientId=client)
        assert np.max(np.abs(np.vstack((lin, ang)) - model.jacobian(q))) < 1e-9
        flange = pb.getLinkState(body, 6, computeForwardKinematics=True,
                                 physicsClientId=client)[4]
        p, r = model.tool_pose(q)
        assert np.allclose(p - r @ np.array(TOOL), flange, atol=1e-6)


def test_jacobian_dot_v_matches_finite_differences(model):
    eps = 1e-6
    for q, v, _ in _states(5, seed=6):
        fd = (model.jacobian(q + eps * v) - model.jacobian(q - eps * v)) / (2 * eps) @ v
        assert np.max(np.abs(model.jacobian_dot_v(q, v) - fd)) < 1e-6
        assert np.allclose(model.state(q, v).jacobian_dot_v, model.jacobian_dot_v(q, v))


def test_link_mass_error_scales_each_link_alone_and_not_the_tool():
    tool = {'tool_offset': TOOL, 'tool_mass': 0.3, 'tool_com': (0.0, 0.0, 0.075),
            'tool_inertia': (1.6e-4, 1.6e-4, 1.4e-4)}
    exact = ArmModel(**tool)
    q, v, a = next(_states(1, seed=7))
    # g and D are linear in the masses/inertias (centres of mass unchanged): a uniform +20 %
    # on the links scales the links' part of rnea by 1.2 and leaves the tool's.
    bare = ArmModel(tool_offset=TOOL)
    heavy = ArmModel(link_mass_error=[0.2] * 7, **tool)
    tool_part = exact.inverse_dynamics(q, v, a) - bare.inverse_dynamics(q, v, a)
    assert np.allclose(heavy.inverse_dynamics(q, v, a),
                       1.2 * bare.inverse_dynamics(q, v, a) + tool_part)
    # One link's error changes rnea by that error times that link's own contribution.
    pattern = np.array([0.05, -0.05, 0.05, -0.05, 0.05, -0.05, 0.05])
    expected = exact.inverse_dynamics(q, v, a)
    for i in range(7):
        alone = np.zeros(7)
        alone[i] = 1.0  # doubled: its contribution once more
        expected += pattern[i] * (ArmModel(link_mass_error=alone, **tool).inverse_dynamics(
            q, v, a) - exact.inverse_dynamics(q, v, a))
    assert np.allclose(ArmModel(link_mass_error=pattern, **tool).inverse_dynamics(q, v, a),
                       expected, rtol=0.0, atol=1e-9)
    masses = [ArmModel(link_mass_error=pattern).model.inertias[i].mass for i in range(1, 8)]
    urdf = [bare.model.inertias[i].mass for i in range(1, 8)]
    assert np.allclose(np.array(masses) / urdf, 1.0 + pattern, rtol=0.0, atol=1e-12)


@pytest.mark.parametrize('kwargs, message', [
    ({'urdf': '/nonexistent/arm.urdf'}, 'URDF not found'),
    ({'link_mass_error': [0.05] * 6}, 'link_mass_error'),
    ({'link_mass_error': [-1.0] + [0.0] * 6}, 'link_mass_error'),
    ({'tool_offset': (0.0, 0.1)}, 'tool_offset'),
    ({'flange': 'no_such_link'}, 'no link'),
])
def test_refuses_bad_construction(kwargs, message):
    with pytest.raises(ValueError, match=message):
        ArmModel(**kwargs)


def test_state_matches_the_single_quantities_and_survives_the_next_call(model):
    states = list(_states(3, seed=8))
    kept = [(model.state(q, v), q, v) for q, v, _ in states]
    for state, q, v in kept:  # every state checked after all were computed
        p, r = model.tool_pose(q)
        assert np.allclose(state.position, p, rtol=0.0, atol=1e-12)
        assert np.allclose(state.rotation, r, rtol=0.0, atol=1e-12)
        assert np.allclose(state.jacobian, model.jacobian(q), rtol=0.0, atol=1e-12)
        assert np.allclose(state.jacobian_dot_v, model.jacobian_dot_v(q, v), rtol=0.0,
                           atol=1e-12)
        d = model.mass_matrix(q)
        assert np.array_equal(d, d.T) and np.array_equal(state.mass_matrix, state.mass_matrix.T)
        assert np.allclose(state.mass_matrix, d, rtol=0.0, atol=1e-12)
        assert np.allclose(state.nonlinear, model.inverse_dynamics(q, v, np.zeros(7)),
                           rtol=0.0, atol=1e-10)
