"""The impedance node answers each /joint_states with tau_d from that state, stamped with it."""
from __future__ import annotations

import time

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState

from ecat_arm.nodes.impedance import ImpedanceNode
from ecat_arm.topics import STATE_QOS
from ecat_arm_core.calibration import EXACT, impedance_knowledge
from ecat_arm_core.impedance import (
    IMPEDANCE_PARAMETERS,
    contact_reference_height,
    controller_from,
    effective_stiffness,
)

pytestmark = pytest.mark.ros

Q0 = [0.0, -0.6, 0.0, 1.2, 0.0, -1.3416, 0.0]  # the hardware's default posture, tool down
JOINTS = [f'joint{i}' for i in range(1, 8)]
DEFAULTS = {s.name: s.default for s in IMPEDANCE_PARAMETERS}


def _spin_until(executor, condition, timeout=60.0):
    deadline = time.monotonic() + timeout
    while not condition() and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.02)
    return condition()


def _matched(writer: Node, reader: Node, topic: str) -> bool:
    """Both ends of ``topic`` have matched: every publisher of ``writer`` has a reader and
    every subscription of ``reader`` a writer (a message sent before both have is lost)."""
    pubs = [p for p in writer.publishers if p.topic_name == topic]
    subs = [s for s in reader.subscriptions if s.topic_name == topic]
    return bool(pubs and subs) and all(p.get_subscription_count() >= 1 for p in pubs) and all(
        s.get_publisher_count() >= 1 for s in subs)


def _graph(context, overrides=()):
    node = ImpedanceNode(context=context, parameter_overrides=list(overrides))
    probe = Node('probe', context=context)
    out: dict[str, list] = {'desired': [], 'pose': [], 'ref': []}
    states = probe.create_publisher(JointState, '/joint_states', STATE_QOS)
    probe.create_subscription(JointState, '/desired_joint_torques', out['desired'].append,
                              STATE_QOS)
    probe.create_subscription(PoseStamped, '/impedance/pose', out['pose'].append, STATE_QOS)
    probe.create_subscription(PoseStamped, '/impedance/reference_pose', out['ref'].append,
                              STATE_QOS)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    executor.add_node(probe)
    assert _spin_until(executor, lambda: _matched(probe, node, '/joint_states') and all(
        _matched(node, probe, topic) for topic in ('/desired_joint_torques', '/impedance/pose',
                                                   '/impedance/reference_pose'))), \
        'the impedance node and the probe did not match'
    return node, probe, states, out, executor


def _state(t_ns, q, effort=(0.0,) * 7):
    msg = JointState()
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(t_ns, 1_000_000_000)
    msg.name = JOINTS
    msg.position, msg.velocity, msg.effort = list(q), [0.0] * 7, list(map(float, effort))
    return msg


def test_one_gravity_compensating_output_per_state_stamped_with_it(rclpy_context):
    node, probe, states, out, executor = _graph(rclpy_context)
    try:
        for t_ns in (0, 1_000_000, 1_000_000, 2_000_000):
            states.publish(_state(t_ns, Q0))
        # In order from each publisher: once the last stamp's answers are in, a second answer
        # to the repeated stamp would be too.
        assert _spin_until(executor, lambda: all(
            out[k] and out[k][-1].header.stamp.nanosec == 2_000_000 for k in out))
        desired = out['desired']
        assert len(desired) == 3 and len(out['pose']) == len(out['ref']) == 3  # not twice
        assert [m.header.stamp.nanosec for m in desired] == [0, 1_000_000, 2_000_000]
        assert list(desired[0].name) == ['joint2', 'joint4', 'joint6']
        model = controller_from(DEFAULTS).model
        # At engage X_r = X and the reference is at rest: tau_d is the gravity torque alone,
        # of the calibrated model, not of the exact one.
        g = model.gravity(np.array(Q0))[[1, 3, 5]]
        assert np.allclose(desired[0].effort, g, atol=1e-9)
        exact = controller_from(dict(DEFAULTS, **impedance_knowledge(EXACT))).model
        assert np.max(np.abs(exact.gravity(np.array(Q0))[[1, 3, 5]] - g)) > 0.01
        assert np.allclose(desired[0].velocity, 0.0)
        p, _ = model.tool_pose(np.array(Q0))
        pose = out['pose'][0].pose.position
        assert np.allclose([pose.x, pose.y, pose.z], p, atol=1e-12)
        # The approach has started to pull the reference down towards z_e + f_zd / k_eff.
        ref = out['ref'][2].pose.position
        assert ref.z < p[2] and ref.x == pytest.approx(p[0])
        assert len(node.compute_us) == 3
    finally:
        executor.shutdown()
        probe.destroy_node()
        node.destroy_node()


def test_force_correction_moves_z_r_by_the_force_estimated_from_the_sensed_torques(
        rclpy_context):
    tare_ns, approach_ns, last_ns = 5_000_000, 10_000_000, 40_000_000
    node, probe, states, out, executor = _graph(rclpy_context, [
        Parameter('force.correction.enabled', value=True),
        Parameter('force.correction.filter_time', value=0.0),
        Parameter('force.correction.tare_time', value=tare_ns * 1e-9),
        Parameter('approach_time', value=approach_ns * 1e-9)])
    model = controller_from(DEFAULTS).model
    q = np.array(Q0)
    g = model.gravity(q)
    j = model.jacobian(q)[np.ix_([0, 2, 4], [1, 3, 5])]  # x, z, ry by joints 2, 4, 6
    pressing = g.copy()
    pressing[[1, 3, 5]] += j.T @ np.array([0.0, -18.0, 0.0])  # F_e,z = -18 N, 2 N short
    try:
        for count, t_ns in enumerate(range(0, last_ns + 1, 1_000_000), start=1):
            states.publish(_state(t_ns, Q0, g if t_ns < tare_ns else pressing))
            assert _spin_until(executor, lambda n=count: len(out['ref']) >= n)
        z = [m.pose.position.z for m in out['ref']]
    finally:
        executor.shutdown()
        probe.destroy_node()
        node.destroy_node()
    # From the approach's end the offset integrates (f_zd - F_z) / (T_c k_eff) each cycle; the
    # reference of cycle k carries the offset of the estimates up to cycle k - 1.
    k_eff = effective_stiffness(DEFAULTS['stiffness'][2], DEFAULTS['surface.stiffness'])
    open_loop = contact_reference_height(DEFAULTS['surface.height'],
                                         DEFAULTS['surface.stiffness'],
                                         DEFAULTS['stiffness'][2], -20.0)
    updates = (last_ns - approach_ns) // 1_000_000
    expected = updates * 1e-3 * (-20.0 + 18.0) / (0.5 * k_eff)
    assert z[approach_ns // 1_000_000] == pytest.approx(open_loop, abs=1e-12)
    assert z[-1] - open_loop == pytest.approx(expected, rel=1e-6)


def test_live_gain_change_refused_when_not_positive_definite(rclpy_context):
    node, probe, _states, _out, executor = _graph(rclpy_context)
    try:
        bad = node.set_parameters([Parameter('stiffness', value=[2000.0, 2000.0, 0.0,
                                                                 100.0, 100.0, 100.0])])[0]
        assert not bad.successful and 'positive definite' in bad.reason
        fixed = node.set_parameters([Parameter('active_joints', value=['joint4'])])[0]
        assert not fixed.successful
        good = node.set_parameters([Parameter('force.fz_desired', value=-10.0)])[0]
        assert good.successful
    finally:
        executor.shutdown()
        probe.destroy_node()
        node.destroy_node()


def test_unreachable_reference_is_refused_at_engage(rclpy_context):
    node, probe, states, out, executor = _graph(
        rclpy_context, [Parameter('surface.height', value=-1.5)])
    try:
        states.publish(_state(0, Q0))
        assert _spin_until(executor, node.finished.done)
        assert node.finished.result() == 2
        # Whatever the node published before refusing is queued ahead of a marker sent now on
        # the same topic (delivery within one process is done in publish()).
        marker = probe.create_publisher(JointState, '/desired_joint_torques', STATE_QOS)
        reader = next(s for s in probe.subscriptions if s.topic_name == '/desired_joint_torques')
        assert _spin_until(executor, lambda: marker.get_subscription_count() >= 1
                           and reader.get_publisher_count() >= 2)
        marker.publish(_state(7, Q0))
        assert _spin_until(executor, lambda: out['desired'])
        assert [m.header.stamp.nanosec for m in out['desired']] == [7]  # the marker alone
    finally:
        executor.shutdown()
        probe.destroy_node()
        node.destroy_node()


def test_unknown_joint_in_mask_is_refused_at_construction(rclpy_context):
    with pytest.raises(ValueError, match='joint9'):
        ImpedanceNode(context=rclpy_context,
                      parameter_overrides=[Parameter('active_joints',
                                                     value=['joint2', 'joint9'])])


def _rss_kib() -> int:
    with open('/proc/self/status') as status:
        return next(int(line.split()[1]) for line in status if line.startswith('VmRSS:'))


def test_pose_quaternion_is_eigens_and_holds_no_memory():
    """The published orientation is Eigen's rotation-to-quaternion (pin.Quaternion's numbers),
    and converting a million cycles' worth does not grow the process: pin.Quaternion's Python
    object leaked 80 bytes per call, 14 % RSS growth in a 10-minute real-time run."""
    import pinocchio as pin

    from ecat_arm.nodes.impedance import _quaternion
    rng = np.random.default_rng(4)
    for _ in range(200):
        rotation = pin.exp3(rng.normal(size=3) * 2.0)
        assert _quaternion(rotation) == pin.Quaternion(rotation).coeffs().tolist()
    rotation = pin.exp3(np.array([0.3, -0.2, 0.1]))
    for _ in range(10_000):  # warm the allocator
        _quaternion(rotation)
    before = _rss_kib()
    for _ in range(200_000):
        _quaternion(rotation)
    assert _rss_kib() - before < 4 * 1024  # the leak: ~16 MB here
