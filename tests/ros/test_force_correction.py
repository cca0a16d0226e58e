"""Polishing with calibrated, not perfect, knowledge: what the impedance believes against what the
hardware is, and what the open-loop reference of eqs. (30-31) and the joint-torque force
correction give with that knowledge on the emulated arm (in-process runner, PD-ADRC servos)."""
from __future__ import annotations

import numpy as np
import pybullet as pb
import pytest

from ecat_arm.bag.reader import BagReader
from ecat_arm.runtime import graph
from ecat_arm.runtime.inprocess import simulate
from ecat_arm.runtime.launcher import plan_run
from ecat_arm.topics import JOINT_STATES, TRUE_FRICTION
from ecat_arm_core.arm_model import ArmModel
from ecat_arm_core.config import load_experiment, resolve
from ecat_arm_core.hardware import world_from_parameters
from ecat_arm_core.impedance import controller_from

pytestmark = pytest.mark.ros
EXPERIMENTS = ('polishing', 'polishing_force_corrected')
FZ_DESIRED = -20.0


@pytest.mark.parametrize('experiment', EXPERIMENTS)
def test_impedance_knowledge_is_the_hardwares_with_the_stated_errors(experiment):
    params = resolve(load_experiment(experiment), graph.specs_for)
    hw, imp = params['hardware'], params['impedance']
    world = world_from_parameters(hw)
    try:
        body, client = world._body, world._client
        tool = pb.getDynamicsInfo(body, world._tool_index, physicsClientId=client)
        links = [pb.getDynamicsInfo(body, i, physicsClientId=client) for i in world._indices]
        q0 = np.array(hw['initial_positions'])
        g_true = world.gravity_torques(q0)
        tip = world.tool_position()
        surface_height, contact_stiffness = world.surface_height, world.contact_stiffness
    finally:
        world.close()
    # The environment: x_e 0.2 mm above the plate, k_e 10 % stiffer.
    assert imp['surface.height'] - surface_height == pytest.approx(0.2e-3, abs=1e-7)
    assert imp['surface.stiffness'] / contact_stiffness == pytest.approx(1.10, rel=1e-12)
    # The tool: 10 % heavier (mass and inertia), its geometry exact.
    assert imp['tool_mass'] / tool[0] == pytest.approx(1.10, rel=1e-12)
    assert np.allclose(np.array(imp['tool_inertia']) / tool[2], 1.10, rtol=1e-12, atol=0.0)
    model = controller_from(imp).model
    assert np.allclose(model.tool_pose(q0)[0], tip, rtol=0.0, atol=1e-7)
    # The links: +5 -5 +5 ... % on mass and rotational inertia.
    errors = np.array(imp['link_mass_error'])
    assert np.array_equal(errors, 0.05 * np.array([1, -1, 1, -1, 1, -1, 1]))
    bare = ArmModel(str(imp['urdf']) or None, link_mass_error=errors).model
    for i, link in enumerate(links, start=1):
        assert bare.inertias[i].mass / link[0] == pytest.approx(1.0 + errors[i - 1], rel=1e-12)
        principal = np.sort(np.linalg.eigvalsh(bare.inertias[i].inertia))
        assert np.allclose(principal / np.sort(link[2]), 1.0 + errors[i - 1], rtol=1e-9)
    # With the errors taken out, the model's gravity is the plant's (PyBullet's).
    exact = ArmModel(str(imp['urdf']) or None, imp['tool_offset'], tool_mass=tool[0],
                     tool_com=imp['tool_com'], tool_inertia=tool[2])
    assert np.max(np.abs(exact.gravity(q0) - g_true)) < 1e-6 * np.max(np.abs(g_true))
    assert np.max(np.abs(model.gravity(q0) - g_true)) > 0.01  # and the errors are there


def _static_press(experiment, tmp_path, duration):
    """The polishing run without the stroke: approach, then press at f_zd. Returns the plan, the
    time from the start (s), the states (q, q', sensed tau) and the true contact force z."""
    plan = plan_run(experiment, duration=duration, sets=['impedance.trajectory.enabled=false'],
                    bag=str(tmp_path / experiment))
    simulate(plan)
    reader = BagReader(plan.bag_dir)
    states, truth = reader.series(JOINT_STATES), reader.series(TRUE_FRICTION)
    assert np.array_equal(states['t'], truth['t'])
    t = states['t'] - states['t'][0]
    return plan, t, states, truth['effort'][:, -1]


@pytest.mark.slow
def test_correction_reaches_fz_desired_where_the_open_loop_reference_does_not(tmp_path):
    duration = 5.0
    steady = {}
    for experiment in EXPERIMENTS:
        plan, t, states, force_z = _static_press(experiment, tmp_path, duration)
        last = t >= duration - 1.0
        steady[experiment] = float(np.mean(force_z[last]))
    # The calibration errors leave the paper's open loop ~0.7 N short of f_zd ...
    assert steady['polishing'] - FZ_DESIRED > 0.5
    # ... which the correction removes.
    assert abs(steady['polishing_force_corrected'] - FZ_DESIRED) < 0.1

    # The estimate from the joint torque sensors (noisy, quantised), tared over the first 0.2 s
    # (the tool touches the plate at ~0.4 s): the contact force to within 0.05 N in the static
    # contact of the last second.
    ctl = controller_from(plan.params['impedance'])
    estimates = []
    for q, v, tau in zip(states['position'], states['velocity'], states['effort']):
        p, r = ctl.model.tool_pose(q)
        ctl.torque(q, v, p, r, np.zeros(6), np.zeros(6), tau_sensed=tau)
        estimates.append(ctl.contact_force[ctl.task_axes.index('z')])
    estimates = np.array(estimates)
    tared = estimates - np.mean(estimates[t < 0.2])
    assert np.mean(tared[last]) == pytest.approx(np.mean(force_z[last]), abs=0.05)
    assert np.mean(force_z[last]) < -19.0  # in contact, pressing
