"""``impedance``: torque-based Cartesian impedance control (paper §4) for the torque servos.

On every ``/joint_states`` message (cycle k, stamp t_k) it computes tau_d from that state with
:class:`ecat_arm_core.impedance.CartesianImpedance` and publishes, all stamped t_k:

- ``/desired_joint_torques``: name = the active joints, effort = tau_d, velocity = v_ff
  (q_r' = J^# X_r', zeros when ``velocity_feedforward`` is off); braked joints are not named
  (no torque demand);
- ``/impedance/pose`` and ``/impedance/reference_pose``: X and X_r of the tool (frame ``world``).

The first state engages the controller: its tool pose is the origin of the reference
(:class:`ecat_arm_core.impedance.PolishingTask`, times counted from that stamp), its posture
the null-space posture. A task the active joints cannot perform from there (singular, or a
reference outside the workspace) is refused: the node logs why and ends with exit code 2.
Gains, force and trajectory parameters are live (refused with a reason if they would make the
reference unreachable); the URDF, tool, joint mask and task axes are fixed while running.
``compute_us`` holds the time of the per-cycle computation of the last cycles.
"""
from __future__ import annotations

import time
from collections import deque
from typing import Any

import numpy as np
import pinocchio as pin
from geometry_msgs.msg import PoseStamped
from rclpy.node import Node
from rclpy.serialization import deserialize_message
from rclpy.task import Future
from sensor_msgs.msg import JointState

from ecat_arm.joint_state_codec import JointStateCodec, LayoutMismatch
from ecat_arm.node_runtime import STATE_QOS, run_node
from ecat_arm.parameter_binding import ParameterBinding
from ecat_arm_core.impedance import (
    IMPEDANCE_PARAMETERS,
    CartesianImpedance,
    PolishingTask,
    check_reachable,
    controller_from,
    gains_from,
    task_from,
)
from ecat_arm_core.parameters import ParamSpec, Value, joint_names

PARAMETERS: tuple[ParamSpec, ...] = IMPEDANCE_PARAMETERS
JOINTS = tuple(joint_names())
_WORLD = 'world'


def _set_pose(msg: PoseStamped, sec: int, nsec: int, position: np.ndarray,
              rotation: np.ndarray) -> None:
    msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nsec
    p = msg.pose.position
    p.x, p.y, p.z = float(position[0]), float(position[1]), float(position[2])
    x, y, z, w = pin.Quaternion(rotation).coeffs()
    o = msg.pose.orientation
    o.x, o.y, o.z, o.w = float(x), float(y), float(z), float(w)


class ImpedanceNode(Node):
    """The ``impedance`` node (see module docstring)."""

    _pose_msg: PoseStamped
    _ref_msg: PoseStamped
    _pub_desired: Any
    _pub_pose: Any
    _pub_ref: Any

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('impedance', **kwargs)
        self._controller: CartesianImpedance | None = None
        self._task: PolishingTask | None = None
        self._origin: np.ndarray | None = None      # engage tool position
        self._rotation0 = np.eye(3)
        self._q0 = np.zeros(len(JOINTS))
        self._t0_ns = 0
        self._last_t: int | None = None
        self.finished: Future = Future()
        self.compute_us: deque[float] = deque(maxlen=10000)
        self.params = ParameterBinding(self, PARAMETERS, on_change=self._on_params,
                                       validate_extra=self._refusal)
        values = self.params.values
        assert self._controller is not None
        self._active_names: list[str] = [JOINTS[i] for i in self._controller.active]
        self._feedforward: bool = bool(values['velocity_feedforward'])
        self._state_codec: JointStateCodec = JointStateCodec(JOINTS)
        self._desired_codec: JointStateCodec = JointStateCodec(self._active_names,
                                                               with_position=False)
        self._zero_velocity: tuple[float, ...] = (0.0,) * len(self._active_names)
        self._pose_msg = PoseStamped()
        self._ref_msg = PoseStamped()
        self._pose_msg.header.frame_id = self._ref_msg.header.frame_id = _WORLD
        self._pub_desired = self.create_publisher(JointState, '/desired_joint_torques', STATE_QOS)
        self._pub_pose = self.create_publisher(PoseStamped, '/impedance/pose', STATE_QOS)
        self._pub_ref = self.create_publisher(PoseStamped, '/impedance/reference_pose', STATE_QOS)
        self.create_subscription(JointState, '/joint_states', self._on_joint_state, STATE_QOS,
                                 raw=True)

    # -- parameters ------------------------------------------------------------------------
    def _refusal(self, proposed: dict[str, Value]) -> str | None:
        """Reason to refuse a parameter set as a whole (mask, K, task, reachability)."""
        try:
            if self._controller is None or \
                    proposed['model_error'] != self._controller.model.model_error:
                controller = controller_from(proposed)
            else:
                controller = self._controller
                CartesianImpedance(controller.model, controller.active, controller.task_axes,
                                   gains_from(proposed))
            task = task_from(proposed)
            if self._origin is not None:
                check_reachable(controller.model, self._q0, controller.active,
                                controller.task_axes, self._rotation0,
                                task.waypoints(self._origin, float(proposed['stiffness'][2])))  # type: ignore[index]
        except ValueError as exc:
            return str(exc)
        return None

    def _on_params(self, changed: dict[str, Value]) -> None:
        values = self.params.values if self._controller is not None else changed
        if self._controller is None or 'model_error' in changed:
            controller = controller_from(values)
            if self._controller is not None:
                controller.set_posture(self._q0)
            self._controller = controller
        else:
            self._controller.set_gains(gains_from(values))
        self._task = task_from(values)

    # -- the cycle ---------------------------------------------------------------------------
    def _read_state(self, data: bytes) -> tuple[int, int, np.ndarray, np.ndarray]:
        try:
            sec, nsec, q, v, _tau = self._state_codec.decode(data)
            return sec, nsec, np.array(q), np.array(v)
        except LayoutMismatch:
            msg = deserialize_message(data, JointState)
            names = list(msg.name)
            missing = [j for j in JOINTS if j not in names]
            if missing or len(msg.position) != len(names) or len(msg.velocity) != len(names):
                raise ValueError(
                    f'/joint_states lacks position/velocity of {missing or names}') from None
            idx = [names.index(j) for j in JOINTS]
            return (msg.header.stamp.sec, msg.header.stamp.nanosec,
                    np.array(msg.position)[idx], np.array(msg.velocity)[idx])

    def _engage(self, t_ns: int, q: np.ndarray) -> bool:
        controller, task = self._controller, self._task
        assert controller is not None and task is not None
        position, rotation = controller.model.tool_pose(q)
        stiffness_z = float(self.params.values['stiffness'][2])  # type: ignore[index]
        try:
            controller.check_controllable(q)
            check_reachable(controller.model, q, controller.active, controller.task_axes,
                            rotation, task.waypoints(position, stiffness_z))
        except ValueError as exc:
            self.get_logger().error(f'refusing the task: {exc}')
            self.finished.set_result(2)
            return False
        self._origin, self._rotation0, self._q0, self._t0_ns = position, rotation, q.copy(), t_ns
        controller.set_posture(q)
        self.get_logger().info(
            f'engaged at t={t_ns * 1e-9:.3f} s, tool at ({position[0]:.4f}, {position[1]:.4f}, '
            f'{position[2]:.4f}) m, joints {", ".join(self._active_names)}')
        return True

    def _on_joint_state(self, data: bytes) -> None:
        if self.finished.done():
            return
        try:
            sec, nsec, q, v = self._read_state(data)
        except ValueError as exc:
            self.get_logger().error(str(exc), throttle_duration_sec=1.0)
            return
        t_ns = sec * 1_000_000_000 + nsec
        if t_ns == self._last_t:
            return  # one output per cycle
        self._last_t = t_ns
        if self._origin is None and not self._engage(t_ns, q):
            return
        start = time.perf_counter()
        controller, task = self._controller, self._task
        assert controller is not None and task is not None and self._origin is not None
        stiffness_z = float(controller.gains.stiffness[2])
        position_ref, twist_ref, accel_ref = task.reference(
            (t_ns - self._t0_ns) * 1e-9, self._origin, stiffness_z)
        state = controller.model.state(q, v)
        tau = controller.torque(q, v, position_ref, self._rotation0, twist_ref, accel_ref, state)
        self.compute_us.append((time.perf_counter() - start) * 1e6)
        velocity: Any = controller.velocity_reference if self._feedforward else \
            self._zero_velocity
        self._pub_desired.publish(self._desired_codec.encode(
            sec, nsec, velocity=velocity, effort=tau[controller.active]))
        _set_pose(self._pose_msg, sec, nsec, state.position, state.rotation)
        _set_pose(self._ref_msg, sec, nsec, position_ref, self._rotation0)
        self._pub_pose.publish(self._pose_msg)
        self._pub_ref.publish(self._ref_msg)

    def close(self) -> None:
        if self.compute_us:
            us = np.array(self.compute_us)
            self.get_logger().info(f'impedance computation: mean {us.mean():.0f} us, '
                                   f'p99 {np.percentile(us, 99):.0f} us per cycle')


def main(args: list[str] | None = None) -> int:
    return run_node(ImpedanceNode, args)
