"""Cartesian impedance law (eqs. 25-31) closed around ideal torque sources in PyBullet."""
from __future__ import annotations

import numpy as np
import pinocchio as pin
import pybullet as pb
import pytest

from ecat_arm_core.arm_model import ArmModel, default_urdf
from ecat_arm_core.calibration import EXACT, impedance_knowledge
from ecat_arm_core.impedance import (
    IMPEDANCE_PARAMETERS,
    CartesianImpedance,
    ForceCorrection,
    ForceCorrectionSettings,
    ImpedanceGains,
    PolishingTask,
    check_reachable,
    contact_reference_height,
    controller_from,
    effective_stiffness,
)

ALL_AXES = ('x', 'y', 'z', 'rx', 'ry', 'rz')
PLANAR = (0.0, 0.5, 0.0, -1.6, 0.0, 1.058, 0.0)  # joints 2, 4, 6 in the x-z plane, tool down
TOOL = (0.0, 0.0, 0.1)
DEFAULTS = {s.name: s.default for s in IMPEDANCE_PARAMETERS}


class BareArm:
    """Ideal torque sources: the URDF arm in PyBullet, torque controlled, no damping; braked
    joints held by PyBullet's (constraint-based) position motors."""

    def __init__(self, q0, braked=()) -> None:
        self.c = pb.connect(pb.DIRECT)
        pb.setTimeStep(1e-3, physicsClientId=self.c)
        pb.setGravity(0, 0, -9.81, physicsClientId=self.c)
        self.body = pb.loadURDF(default_urdf(), useFixedBase=True,
                                flags=pb.URDF_USE_INERTIA_FROM_FILE, physicsClientId=self.c)
        for i in range(-1, 7):
            pb.changeDynamics(self.body, i, linearDamping=0, angularDamping=0, jointDamping=0,
                              physicsClientId=self.c)
        for i in range(7):
            pb.resetJointState(self.body, i, q0[i], 0.0, physicsClientId=self.c)
        self.free = [i for i in range(7) if i not in braked]
        pb.setJointMotorControlArray(self.body, self.free, pb.VELOCITY_CONTROL,
                                     forces=[0.0] * len(self.free), physicsClientId=self.c)
        for i in braked:
            pb.setJointMotorControl2(self.body, i, pb.POSITION_CONTROL, targetPosition=q0[i],
                                     force=1e4, physicsClientId=self.c)

    def state(self):
        s = pb.getJointStates(self.body, range(7), physicsClientId=self.c)
        return np.array([x[0] for x in s]), np.array([x[1] for x in s])

    def step(self, tau, force_at=None, force=None):
        pb.setJointMotorControlArray(self.body, self.free, pb.TORQUE_CONTROL,
                                     forces=[float(tau[i]) for i in self.free],
                                     physicsClientId=self.c)
        if force is not None:
            pb.applyExternalForce(self.body, 6, list(force), list(force_at), pb.WORLD_FRAME,
                                  physicsClientId=self.c)
        pb.stepSimulation(physicsClientId=self.c)

    def close(self):
        pb.disconnect(self.c)


def _run(arm, ctl, p_r, r_r, steps, force=None):
    zero = np.zeros(6)
    taus = []
    for _ in range(steps):
        q, v = arm.state()
        tau = ctl.torque(q, v, p_r, r_r, zero, zero)
        taus.append(tau)
        arm.step(tau, ctl.model.tool_pose(q)[0], force)
    return arm.state()[0], np.array(taus)


def test_free_space_7_joints_converges_and_displacement_gives_k():
    q0 = np.array([0.0, 0.6, 0.0, -1.2, 0.0, 1.0, 0.0])
    model = ArmModel(tool_offset=TOOL)
    k = (1500.0, 2500.0, 2000.0, 100.0, 100.0, 100.0)
    ctl = CartesianImpedance(model, range(7), ALL_AXES, ImpedanceGains(stiffness=k))
    ctl.set_posture(q0)
    p0, r0 = model.tool_pose(q0)
    p_r = p0 + np.array([0.03, -0.02, 0.01])
    arm = BareArm(q0)
    try:
        q, _ = _run(arm, ctl, p_r, r0, 1500)
        p, r = model.tool_pose(q)
        assert np.linalg.norm(p - p_r) < 1e-4
        force = np.array([10.0, -8.0, -5.0])
        q, _ = _run(arm, ctl, p_r, r0, 1500, force)
    finally:
        arm.close()
    p, r = model.tool_pose(q)
    measured = force / (p - p_r)
    assert measured == pytest.approx(k[:3], rel=0.02)


def test_planar_task_with_joints_2_4_6_braked_others():
    q0 = np.array(PLANAR)
    model = ArmModel(tool_offset=TOOL)
    k = (2000.0, 2000.0, 1000.0, 100.0, 100.0, 100.0)
    ctl = CartesianImpedance(model, (1, 3, 5), ('x', 'z', 'ry'), ImpedanceGains(stiffness=k))
    p0, r0 = model.tool_pose(q0)
    p_r = p0 + np.array([0.02, 0.0, -0.015])
    arm = BareArm(q0, braked=(0, 2, 4, 6))
    try:
        q, taus = _run(arm, ctl, p_r, r0, 1500)
        p, _ = model.tool_pose(q)
        assert abs(p[0] - p_r[0]) < 1e-4 and abs(p[2] - p_r[2]) < 1e-4
        assert np.all(taus[:, [0, 2, 4, 6]] == 0.0)  # braked joints: no torque demand
        force = np.array([12.0, 0.0, 6.0])
        q, _ = _run(arm, ctl, p_r, r0, 1500, force)
    finally:
        arm.close()
    p, _ = model.tool_pose(q)
    assert force[0] / (p[0] - p_r[0]) == pytest.approx(2000.0, rel=0.02)
    assert force[2] / (p[2] - p_r[2]) == pytest.approx(1000.0, rel=0.02)


def _straightforward_torque(ctl, model, q, v, p_r, r_r, twist, accel, posture):
    """Eqs. (25-26) as written, term by term, with explicit inverses: the reference for the
    factored implementation."""
    a, s = list(ctl.active), [ALL_AXES.index(x) for x in ctl.task_axes]
    j_full = model.jacobian(q)
    j = j_full[np.ix_(s, a)]
    d_aa = model.mass_matrix(q)[np.ix_(a, a)]
    nonlinear = model.inverse_dynamics(q, v, np.zeros(7))[a]      # C q' + g
    jdv = model.jacobian_dot_v(q, v)[s]
    p, r = model.tool_pose(q)
    lam = np.linalg.inv(j @ np.linalg.inv(d_aa) @ j.T)
    j_pinv = np.linalg.inv(d_aa) @ j.T @ lam
    w, vec = np.linalg.eigh(lam)
    lam_sqrt = vec @ np.diag(np.sqrt(w)) @ vec.T
    k = np.array(ctl.gains.stiffness)[s]
    if ctl.gains.damping is not None:
        b = np.diag(np.array(ctl.gains.damping)[s])
    else:
        zk = np.diag(np.array(ctl.gains.damping_ratio)[s] * np.sqrt(k))
        b = lam_sqrt @ zk + zk @ lam_sqrt
    error = np.concatenate((p_r - p, pin.log3(r_r @ r.T)))[s]
    force = np.diag(k) @ error + b @ (twist[s] - j @ v[a])
    qdd_ff = j_pinv @ (accel[s] - jdv)
    tau_a = j.T @ force + d_aa @ qdd_ff + nonlinear
    if len(a) > len(s):
        k_ns, zeta_ns = ctl.gains.nullspace_stiffness, ctl.gains.nullspace_damping_ratio
        d_ns = 2.0 * zeta_ns * np.sqrt(k_ns * np.diag(d_aa))
        tau_0 = k_ns * (posture[a] - q[a]) - d_ns * v[a]
        tau_a += (np.eye(len(a)) - j.T @ j_pinv.T) @ tau_0
    tau = np.zeros(7)
    tau[a] = tau_a
    return tau, j_pinv @ twist[s]


@pytest.mark.parametrize('active, axes, damping', [
    (range(7), ALL_AXES, None),
    (range(7), ALL_AXES, (300.0, 200.0, 250.0, 10.0, 12.0, 8.0)),
    ((1, 3, 5), ('x', 'z', 'ry'), None),
    ((0, 1, 3, 5), ('x', 'z', 'ry'), None),
    (range(7), ('x', 'y', 'z'), None),
])
def test_torque_equals_eqs_25_26_term_by_term_at_random_states(active, axes, damping):
    model = ArmModel(tool_offset=TOOL, tool_mass=0.3, tool_com=(0.0, 0.0, 0.075),
                     tool_inertia=(1.6e-4, 1.6e-4, 1.4e-4))
    gains = ImpedanceGains(stiffness=(1500.0, 2500.0, 2000.0, 100.0, 80.0, 120.0),
                           damping_ratio=(0.7, 0.8, 0.6, 0.7, 0.9, 0.5), damping=damping,
                           nullspace_stiffness=12.0, nullspace_damping_ratio=0.6)
    ctl = CartesianImpedance(model, active, axes, gains)
    rng = np.random.default_rng(3)
    q0 = np.array(PLANAR)
    posture = q0 + rng.normal(0.0, 0.2, 7)
    ctl.set_posture(posture)
    p0, r0 = model.tool_pose(q0)
    for _ in range(20):
        q = q0 + rng.normal(0.0, 0.15, 7)
        v = rng.normal(0.0, 1.0, 7)
        p_r = p0 + rng.normal(0.0, 0.02, 3)
        r_r = r0 @ pin.exp3(rng.normal(0.0, 0.05, 3))
        twist, accel = rng.normal(0.0, 0.2, 6), rng.normal(0.0, 2.0, 6)
        expected, v_ff = _straightforward_torque(ctl, model, q, v, p_r, r_r, twist, accel,
                                                 posture)
        tau = ctl.torque(q, v, p_r, r_r, twist, accel)
        scale = np.max(np.abs(expected))
        assert np.max(np.abs(tau - expected)) < 1e-9 * scale
        assert np.all(tau[[i for i in range(7) if i not in ctl.active]] == 0.0)
        assert np.max(np.abs(ctl.velocity_reference - v_ff)) < 1e-9 * np.max(np.abs(v_ff))


def test_effective_stiffness_and_contact_reference_eqs_30_31():
    assert effective_stiffness(2000.0, 5000.0) == pytest.approx(10000.0 / 7.0)
    assert contact_reference_height(0.4, 5000.0, 2000.0, -20.0) == pytest.approx(0.4 - 0.014)
    with pytest.raises(ValueError):
        effective_stiffness(0.0, 5000.0)


def test_polishing_reference_approaches_then_strokes_100mm():
    task = PolishingTask(surface_height=0.4, surface_stiffness=5000.0, force_z=-20.0,
                         approach_time=2.0, start_delay=3.0, duration=24.0, ramp_time=2.0)
    origin = np.array([-0.6, 0.0, 0.41])
    p, v, a = task.reference(0.0, origin, 2000.0)
    assert np.allclose(p, origin) and np.all(v == 0.0) and np.all(a == 0.0)
    p, v, _ = task.reference(2.5, origin, 2000.0)
    assert p[2] == pytest.approx(0.386) and v[2] == 0.0 and p[0] == origin[0]
    p, v, _ = task.reference(3.0 + 12.0, origin, 2000.0)
    assert p[0] == pytest.approx(origin[0] + 0.1) and v[0] == pytest.approx(0.0, abs=1e-12)
    _, v, _ = task.reference(3.0 + 6.0, origin, 2000.0)
    assert v[0] == pytest.approx(0.01)  # cruise 0.1 m / (12 s - 2 s)


def _ideal_torques(world, tau, dt: float) -> None:
    """Test double of perfect torque sources: tau straight onto the links of ArmWorld's arm
    (no actuators), in link steps of the world's own length."""
    import pybullet as p
    steps = max(1, round(dt / world.max_time_step))
    p.setTimeStep(dt / steps, physicsClientId=world._client)
    world._time_step = dt / steps
    for _ in range(steps):
        p.setJointMotorControlArray(world._body, world._indices, p.TORQUE_CONTROL,
                                    forces=list(map(float, tau)), physicsClientId=world._client)
        p.stepSimulation(physicsClientId=world._client)
    world._joints_cache = None


def _press_with_ideal_torques(knowledge, steps=2000):
    """All 7 joints, all axes, pressing with the open-loop eq. (30) on the elastic plate of
    ArmWorld driven by ideal torque sources (sensed torque = applied torque); the estimate of
    F_e from the applied torques is taken every cycle. Returns the final state, the controller,
    and per cycle the true and the estimated contact force (3)."""
    arm_world = pytest.importorskip('ecat_arm_core.arm_world')
    world = arm_world.ArmWorld(environment='elastic', gap=0.002)
    values = dict(DEFAULTS, **knowledge, active_joints=[f'joint{i}' for i in range(1, 8)],
                  task_axes=list(ALL_AXES))
    ctl = controller_from(values)
    task = PolishingTask(surface_height=world.surface_height,
                         surface_stiffness=world.contact_stiffness, force_z=-20.0,
                         approach_time=0.5, trajectory_enabled=False)
    try:
        q, v = world.joint_state()
        ctl.set_posture(q)
        origin, r0 = ctl.model.tool_pose(q)
        true, estimated = [], []
        tau = world.gravity_torques()  # the plant starts at rest on these
        for k in range(steps):
            q, v = world.joint_state()
            p_r, twist, accel = task.reference(k * 1e-3, origin, 2000.0)
            tau = ctl.torque(q, v, p_r, r0, twist, accel, tau_sensed=tau)
            estimated.append(ctl.contact_force[:3].copy())
            _ideal_torques(world, tau, 1e-3)
            true.append(world.contact_force())
        g_true = world.gravity_torques(q)
    finally:
        world.close()
    return q, g_true, ctl, np.array(true), np.array(estimated)


def test_contact_force_on_elastic_surface_matches_fz_desired():
    _, _, _, true, _ = _press_with_ideal_torques(impedance_knowledge(EXACT))
    assert np.mean(true[-300:, 2]) == pytest.approx(-20.0, rel=0.02)


def test_contact_force_estimate_from_joint_torques_in_static_contact():
    # Exact model: the estimate J^#T (tau_s - g_hat) is the contact force itself.
    _, _, _, true, estimated = _press_with_ideal_torques(impedance_knowledge(EXACT))
    assert np.mean(true[-300:, 2]) < -19.0  # pressing, at rest
    assert np.max(np.abs(estimated[-300:] - true[-300:])) < 0.01
    # Calibrated model: off by the model's gravity error J^#T (g - g_hat) (eq. 28's Delta g*),
    # a bias of a tenth of a newton or more, which is what the correction's tare removes.
    q, g_true, ctl, true, estimated = _press_with_ideal_torques(impedance_knowledge())
    state = ctl.model.state(q, np.zeros(7))
    j = state.jacobian
    lam = np.linalg.inv(j @ np.linalg.solve(state.mass_matrix, j.T))
    bias = (lam @ j @ np.linalg.solve(state.mass_matrix, g_true - state.nonlinear))[:3]
    assert np.max(np.abs(bias)) > 0.1
    assert np.max(np.abs(estimated[-300:] - true[-300:] - bias)) < 0.01


def _correction_run(settings, *, bias=1.5, contact_time=1.0, deficit=2.0, seconds=6.0):
    """ForceCorrection on a linear contact: the estimate reads ``bias`` out of contact and
    bias + F_e in contact, F_e = f_zd + deficit + k_true dz (the open loop presses ``deficit``
    N too little, k_e believed 10 % stiffer than it is)."""
    task = PolishingTask(surface_stiffness=5500.0, force_z=-20.0, approach_time=2.0,
                         correction=settings)
    k_true = effective_stiffness(2000.0, 5000.0)
    correction = ForceCorrection()
    times = np.arange(round(seconds * 1e3) + 1) * 1e-3
    force, offsets = [], []
    for t in times:
        f_e = -20.0 + deficit + k_true * correction.offset if t >= contact_time else 0.0
        force.append(f_e)
        offsets.append(correction.update(float(t), bias + f_e, task, 2000.0))
    return times, np.array(force), np.array(offsets), correction


def test_force_correction_tares_out_of_contact_then_integrates_to_fz_desired():
    settings = ForceCorrectionSettings(enabled=True, time_constant=0.5, filter_time=0.0,
                                       tare_time=0.2, max_offset=0.005)
    times, force, offsets, correction = _correction_run(settings)
    assert correction.tare == pytest.approx(1.5, abs=1e-12)
    assert np.all(offsets[times < 2.0] == 0.0)  # nothing integrated before the approach ends
    # First order in F_e with T_c k_eff_hat / k_eff_true.
    tau = 0.5 * effective_stiffness(2000.0, 5500.0) / effective_stiffness(2000.0, 5000.0)
    at_tau = force[np.searchsorted(times, 2.0 + tau)]
    assert (at_tau + 20.0) / 2.0 == pytest.approx(np.exp(-1.0), rel=0.01)
    assert force[-1] == pytest.approx(-20.0, abs=1e-3)
    assert correction.force == pytest.approx(force[-1], abs=1e-9)  # the tared estimate
    # The low-pass filter slows it but keeps the same end.
    _, filtered, _, _ = _correction_run(ForceCorrectionSettings(
        enabled=True, time_constant=0.5, filter_time=0.05, tare_time=0.2, max_offset=0.005))
    assert filtered[-1] == pytest.approx(-20.0, abs=1e-3)
    # Without the tare the bias is corrected into the contact force.
    _, untared, _, _ = _correction_run(ForceCorrectionSettings(
        enabled=True, time_constant=0.5, filter_time=0.0, tare_time=0.0, max_offset=0.005))
    assert untared[-1] == pytest.approx(-21.5, abs=5e-3)


def test_force_correction_is_bounded():
    settings = ForceCorrectionSettings(enabled=True, time_constant=0.5, filter_time=0.0,
                                       tare_time=0.2, max_offset=0.0005)
    _, force, offsets, _ = _correction_run(settings)
    assert offsets.min() == -0.0005 and offsets[-1] == -0.0005
    assert force[-1] == pytest.approx(-18.0 - effective_stiffness(2000.0, 5000.0) * 0.0005)


def test_force_correction_moves_only_z_r_and_is_checked_for_reach():
    task = PolishingTask(surface_height=0.4, surface_stiffness=5000.0, force_z=-20.0,
                         correction=ForceCorrectionSettings(enabled=True, max_offset=0.004))
    origin = np.array([-0.6, 0.0, 0.41])
    p, v, a = task.reference(10.0, origin, 2000.0, z_offset=-0.003)
    p0, v0, a0 = task.reference(10.0, origin, 2000.0)
    assert p[2] - p0[2] == pytest.approx(-0.003) and p[0] == p0[0]
    assert np.array_equal(v, v0) and np.array_equal(a, a0)
    z = task.waypoints(origin, 2000.0)[:, 2]
    assert z.min() == pytest.approx(0.386 - 0.004) and z.max() == pytest.approx(0.41 + 0.004)
    assert len(z) == 24


@pytest.mark.parametrize('change, message', [
    ({'active_joints': []}, 'empty'),
    ({'active_joints': ['joint2', 'joint9']}, 'unknown joint'),
    ({'stiffness': [2000.0, 2000.0, 0.0, 100.0, 100.0, 100.0]}, 'positive definite'),
    ({'task_axes': ['x', 'y', 'z', 'ry']}, 'cannot be controlled'),
    ({'stiffness': [2000.0] * 5}, '6 values'),
    ({'trajectory.ramp_time': 7.0}, 'quarter'),
    ({'link_mass_error': [0.05] * 6}, '7 values'),
    ({'force.correction.enabled': True, 'force.enabled': False}, 'force.enabled'),
    ({'force.correction.enabled': True, 'force.correction.tare_time': 2.0}, 'tare'),
    ({'force.correction.enabled': True, 'task_axes': ['x', 'ry']}, 'task axis z'),
])
def test_refuses_bad_settings(change, message):
    with pytest.raises(ValueError, match=message):
        controller_from(dict(DEFAULTS, **change))


def test_refuses_singular_task_selection():
    ctl = CartesianImpedance(ArmModel(), (1, 3, 5), ('x', 'y', 'z'))
    with pytest.raises(ValueError, match='not controllable'):
        ctl.check_controllable(np.array(PLANAR))  # joints 2, 4, 6 cannot move along y


def test_refuses_reference_outside_workspace():
    model = ArmModel(tool_offset=TOOL)
    q0 = np.array(PLANAR)
    p0, r0 = model.tool_pose(q0)
    reachable = PolishingTask(surface_height=p0[2] - 0.01, amplitude=0.1)
    check_reachable(model, q0, (1, 3, 5), ('x', 'z', 'ry'), r0, reachable.waypoints(p0, 2000.0))
    too_far = PolishingTask(surface_height=p0[2] - 0.01, amplitude=0.8)
    with pytest.raises(ValueError, match='outside the workspace'):
        check_reachable(model, q0, (1, 3, 5), ('x', 'z', 'ry'), r0,
                        too_far.waypoints(p0, 2000.0))
