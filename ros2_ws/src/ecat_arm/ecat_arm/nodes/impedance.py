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
With ``force.correction.enabled`` each state's sensed joint torques (``/joint_states`` effort)
give the contact force estimate that corrects z_r
(:class:`ecat_arm_core.impedance.ForceCorrection`); the reference pose includes the correction.
Gains, force and trajectory parameters are live (refused with a reason if they would make the
reference unreachable); the URDF, tool, joint mask, task axes and force correction settings are
fixed while running.

The work of one cycle is :class:`ImpedanceCycle`, free of ROS plumbing, so the in-process runner
computes and serializes exactly what this node publishes.
"""
from __future__ import annotations

import time
from collections import deque
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import pinocchio as pin
from geometry_msgs.msg import PoseStamped
from rclpy.node import Node
from rclpy.serialization import deserialize_message
from rclpy.task import Future
from sensor_msgs.msg import JointState

from ecat_arm.joint_state_codec import JointStateCodec, LayoutMismatch, StampedDoublesCodec
from ecat_arm.runtime.node_runtime import run_node
from ecat_arm.runtime.parameter_binding import ParameterBinding
from ecat_arm.topics import DESIRED_TORQUES, JOINT_STATES, POSE, REFERENCE_POSE, STATE_QOS
from ecat_arm_core.impedance import (
    IMPEDANCE_PARAMETERS,
    CartesianImpedance,
    ForceCorrection,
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


def pose_codec(frame_id: str) -> StampedDoublesCodec:
    """PoseStamped with this frame id: position x y z, orientation x y z w."""
    msg = PoseStamped()
    msg.header.frame_id = frame_id

    def assign(m: PoseStamped, x: Sequence[float]) -> None:
        p, o = m.pose.position, m.pose.orientation
        p.x, p.y, p.z, o.x, o.y, o.z, o.w = x

    return StampedDoublesCodec(msg, assign, 7)


_NO_TRANSLATION = np.zeros(3)


def _quaternion(rotation: np.ndarray) -> list[float]:
    """[x, y, z, w] of a rotation matrix (PoseStamped's order): Eigen's conversion, the same
    numbers as ``pin.Quaternion(rotation).coeffs()``, whose Python object leaks 80 bytes per
    call in pinocchio 4.1 (~80 kB/s at 1 kHz)."""
    return pin.SE3ToXYZQUAT(pin.SE3(rotation, _NO_TRANSLATION))[3:].tolist()


class ImpedanceCycle:
    """The impedance node's computation and messages for one cycle (see module docstring)."""

    def __init__(self, values: Mapping[str, Value]) -> None:
        self.values: dict[str, Value] = dict(values)
        self.controller: CartesianImpedance = controller_from(self.values)
        self.task: PolishingTask = task_from(self.values)
        self.origin: np.ndarray | None = None      # engage tool position
        self.rotation0 = np.eye(3)
        self._quaternion0 = _quaternion(self.rotation0)   # of the engage orientation
        self.q0 = np.zeros(len(JOINTS))
        self.t0_ns = 0
        self.correction: ForceCorrection | None = None   # engaged with the task when enabled
        self.active_names = [JOINTS[i] for i in self.controller.active]
        self._all_joints = len(self.active_names) == len(JOINTS)
        # Row of F_e,z in the estimate on the task axes (present when the correction is on).
        axes = self.controller.task_axes
        self._z_row = axes.index('z') if 'z' in axes else -1
        self._feedforward = bool(self.values['velocity_feedforward'])
        self._desired_codec = JointStateCodec(self.active_names, with_position=False)
        self._zero_velocity = (0.0,) * len(self.active_names)
        self._pose_codec = pose_codec(_WORLD)
        self.compute_us: deque[float] = deque(maxlen=10000)

    # -- parameters ------------------------------------------------------------------------
    def refusal(self, proposed: Mapping[str, Value]) -> str | None:
        """Reason to refuse a parameter set as a whole (mask, K, task, reachability)."""
        try:
            if tuple(proposed['link_mass_error']) != self.controller.model.link_mass_error:
                controller = controller_from(proposed)
            else:
                controller = self.controller
                CartesianImpedance(controller.model, controller.active, controller.task_axes,
                                   gains_from(proposed))
            task = task_from(proposed)
            if self.origin is not None:
                stiffness_z = float(proposed['stiffness'][2])
                check_reachable(controller.model, self.q0, controller.active,
                                controller.task_axes, self.rotation0,
                                task.waypoints(self.origin, stiffness_z))
        except ValueError as exc:
            return str(exc)
        return None

    def apply(self, changed: Mapping[str, Value]) -> None:
        """Take an accepted change (gains, force, trajectory) from the next cycle on."""
        self.values.update(changed)
        if 'link_mass_error' in changed:
            self.controller = controller_from(self.values)
            self.controller.set_posture(self.q0)
        else:
            self.controller.set_gains(gains_from(self.values))
        self.task = task_from(self.values)
        self._feedforward = bool(self.values['velocity_feedforward'])

    # -- the cycle ---------------------------------------------------------------------------
    def engage(self, t_ns: int, q: np.ndarray) -> str:
        """Start the task from this state; raises ValueError when it cannot be done from here.
        Returns a line describing the engage pose."""
        controller, task = self.controller, self.task
        position, rotation = controller.model.tool_pose(q)
        stiffness_z = float(self.values['stiffness'][2])
        controller.check_controllable(q)
        check_reachable(controller.model, q, controller.active, controller.task_axes,
                        rotation, task.waypoints(position, stiffness_z))
        self.origin, self.rotation0, self.q0, self.t0_ns = position, rotation, q.copy(), t_ns
        self._quaternion0 = _quaternion(rotation)
        controller.set_posture(q)
        self.correction = ForceCorrection() if task.correction.enabled else None
        return (f'engaged at t={t_ns * 1e-9:.3f} s, tool at ({position[0]:.4f}, '
                f'{position[1]:.4f}, {position[2]:.4f}) m, joints {", ".join(self.active_names)}')

    def step(self, t_ns: int, q: np.ndarray, v: np.ndarray, tau_sensed: np.ndarray
             ) -> list[tuple[str, bytes, dict[str, tuple[float, float]]]]:
        """This cycle's messages for the state (q, q', sensed joint torques): (topic, serialized
        message, {joint: (tau_d, v_ff)} for the servos). The controller must be engaged."""
        assert self.origin is not None
        start = time.perf_counter()
        controller, correction = self.controller, self.correction
        t = (t_ns - self.t0_ns) * 1e-9
        stiffness_z = float(controller.gains.stiffness[2])
        position_ref, twist_ref, accel_ref = self.task.reference(
            t, self.origin, stiffness_z, correction.offset if correction is not None else 0.0)
        state = controller.model.state(q, v)
        tau = controller.torque(q, v, position_ref, self.rotation0, twist_ref, accel_ref, state,
                                tau_sensed if correction is not None else None)
        if correction is not None:
            # This state's estimate moves z_r from the next cycle on.
            correction.update(t, float(controller.contact_force[self._z_row]), self.task,
                              stiffness_z)
        self.compute_us.append((time.perf_counter() - start) * 1e6)
        # Plain floats from here: the codecs and the demand take them faster than numpy.
        effort = (tau if self._all_joints else tau.take(controller.active)).tolist()
        velocity = (controller.velocity_reference.tolist() if self._feedforward
                    else self._zero_velocity)
        sec, nsec = divmod(t_ns, 1_000_000_000)
        desired = self._desired_codec.encode(sec, nsec, velocity=velocity, effort=effort)
        pose = self._pose_codec.encode(
            sec, nsec, state.position.tolist() + _quaternion(state.rotation))
        reference = self._pose_codec.encode(sec, nsec,
                                            position_ref.tolist() + self._quaternion0)
        demand = dict(zip(self.active_names, zip(effort, velocity)))
        return [(DESIRED_TORQUES, desired, demand), (POSE, pose, {}),
                (REFERENCE_POSE, reference, {})]


class ImpedanceNode(Node):
    """The ``impedance`` node (see module docstring)."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('impedance', **kwargs)
        self._cycle: ImpedanceCycle | None = None
        self._last_t: int | None = None
        self.finished: Future = Future()
        self.params = ParameterBinding(self, PARAMETERS, on_change=self._on_params,
                                       validate_extra=self._refusal)
        self._state_codec = JointStateCodec(JOINTS)
        self._pubs = {topic: self.create_publisher(message, topic, STATE_QOS)
                      for topic, message in ((DESIRED_TORQUES, JointState), (POSE, PoseStamped),
                                             (REFERENCE_POSE, PoseStamped))}
        self.create_subscription(JointState, JOINT_STATES, self._on_joint_state, STATE_QOS,
                                 raw=True)

    @property
    def compute_us(self) -> deque[float]:
        """Per-cycle computation times of the last cycles (µs)."""
        return self._cycle.compute_us if self._cycle is not None else deque()

    # -- parameters ------------------------------------------------------------------------
    def _refusal(self, proposed: dict[str, Value]) -> str | None:
        if self._cycle is None:
            try:
                ImpedanceCycle(proposed)
            except ValueError as exc:
                return str(exc)
            return None
        return self._cycle.refusal(proposed)

    def _on_params(self, changed: dict[str, Value]) -> None:
        if self._cycle is None:
            self._cycle = ImpedanceCycle(changed)  # all values on the first call
        else:
            self._cycle.apply(changed)

    # -- the cycle ---------------------------------------------------------------------------
    def _read_state(self, data: bytes
                    ) -> tuple[int, int, np.ndarray, np.ndarray, np.ndarray]:
        try:
            sec, nsec, q, v, tau = self._state_codec.decode(data)
            return sec, nsec, np.array(q), np.array(v), np.array(tau)
        except LayoutMismatch:
            msg = deserialize_message(data, JointState)
            names = list(msg.name)
            missing = [j for j in JOINTS if j not in names]
            if missing or any(len(f) != len(names)
                              for f in (msg.position, msg.velocity, msg.effort)):
                raise ValueError(f'/joint_states lacks position/velocity/effort of '
                                 f'{missing or names}') from None
            idx = [names.index(j) for j in JOINTS]
            return (msg.header.stamp.sec, msg.header.stamp.nanosec,
                    np.array(msg.position)[idx], np.array(msg.velocity)[idx],
                    np.array(msg.effort)[idx])

    def _on_joint_state(self, data: bytes) -> None:
        if self.finished.done():
            return
        try:
            sec, nsec, q, v, tau = self._read_state(data)
        except ValueError as exc:
            self.get_logger().error(str(exc), throttle_duration_sec=1.0)
            return
        t_ns = sec * 1_000_000_000 + nsec
        if t_ns == self._last_t:
            return  # one output per cycle
        self._last_t = t_ns
        cycle = self._cycle
        assert cycle is not None
        if cycle.origin is None:
            try:
                self.get_logger().info(cycle.engage(t_ns, q))
            except ValueError as exc:
                self.get_logger().error(f'refusing the task: {exc}')
                self.finished.set_result(2)
                return
        for topic, msg, _demand in cycle.step(t_ns, q, v, tau):
            self._pubs[topic].publish(msg)

    def close(self) -> None:
        if self.compute_us:
            us = np.array(self.compute_us)
            self.get_logger().info(f'impedance computation: mean {us.mean():.0f} us, '
                                   f'p99 {np.percentile(us, 99):.0f} us per cycle')


def main(args: list[str] | None = None) -> int:
    return run_node(ImpedanceNode, args)
