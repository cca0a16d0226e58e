"""``joint{i}_torque_servo``: one joint's torque servo (a thin wrapper of TorqueServo).

Subscribes ``/joint_states`` (sensed joint torque), ``/motor_states`` (motor velocity, and as
effort the drive's torque actual: the torque applied over the last cycle, which the laws' observers
take as their input) and ``/desired_joint_torques`` (tau_d, v_ff); publishes
``/joint{i}/motor_torque_command`` stamped with the state it answers. Timing contract
(docs/design.md §2): at cycle k the servo uses the state of cycle k and the desired torque stamped
t_{k-1}, so the impedance/reference nodes and the servos compute in parallel and the result does
not depend on message arrival order. With ``wait_for_desired`` (lock-step runs with a desired-
torque source) the servo waits for that message; at cycle 0, and for a joint the desired message
does not name, it holds the last desired torque (initially the sensed torque of the first cycle: no
jump at start-up). A servo started into a running graph holds it too for a stamp whose desired
torque it missed.

If no state arrives for ``state_timeout`` seconds (wall clock) the servo stops commanding and
says so: the hardware has stopped or died.
"""
from __future__ import annotations

import time
from collections.abc import Mapping
from typing import Any

from rclpy.clock import Clock as RosClock
from rclpy.clock_type import ClockType
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState

from ecat_arm.joint_state_codec import JointStateCodec, LayoutMismatch
from ecat_arm.runtime.node_runtime import run_node
from ecat_arm.runtime.parameter_binding import ParameterBinding
from ecat_arm.topics import (
    DESIRED_TORQUES,
    JOINT_STATES,
    MOTOR_STATES,
    STATE_QOS,
    motor_torque_command,
)
from ecat_arm_core.control.servo import TorqueServo, servo_parameters, servo_params_problem
from ecat_arm_core.parameters import ParamSpec, Value, joint_names

NODE_PARAMETERS: tuple[ParamSpec, ...] = (
    ParamSpec('wait_for_desired', False, 'lock-step: wait for the desired torque of the previous '
              'cycle before answering a state', read_only=True),
    ParamSpec('cycle_time', 0.001, 'bus cycle h (s), as the hardware runs it', 0.00025, 0.004,
              read_only=True),
    ParamSpec('state_timeout', 1.0, 'stop commanding when no state came for this long (s, wall)',
              0.01, 600.0),
)
PARAMETERS: tuple[ParamSpec, ...] = servo_parameters() + NODE_PARAMETERS
JOINTS = list(joint_names())


class DesiredTorque:
    """Reads this joint's tau_d and v_ff from /desired_joint_torques, whatever joints it names."""

    def __init__(self, joint: str) -> None:
        self.joint = joint
        self._codec: JointStateCodec | None = None
        self._index = -1

    def read(self, data: bytes) -> tuple[int, float | None, float]:
        """(stamp ns, tau_d or None if the message does not name the joint, v_ff)."""
        try:
            if self._codec is None:
                raise LayoutMismatch('first message')
            sec, nsec, _q, vff, tau_d = self._codec.decode_joint(data, self._index)
        except LayoutMismatch:
            msg = deserialize_message(data, JointState)
            names = list(msg.name)
            n = len(names)
            if len(msg.effort) != n or {len(msg.velocity), len(msg.position)} - {0, n}:
                raise
            self._codec = JointStateCodec(names, msg.header.frame_id,
                                          with_position=len(msg.position) == n,
                                          with_velocity=len(msg.velocity) == n, with_effort=True)
            self._index = names.index(self.joint) if self.joint in names else -1
            return self.read(data)
        if self._index < 0:
            return sec * 1_000_000_000 + nsec, None, 0.0
        return sec * 1_000_000_000 + nsec, tau_d, 0.0 if vff != vff else vff


class ServoCycle:
    """One servo's cycle, free of ROS plumbing: the node and the in-process runner share it.

    The timing rule (docs/design.md §2): the command answering the state stamped t_k uses the
    desired torque stamped t_{k-1} (the previous state answered). Before the first desired
    torque, and for a desired message that does not name this joint, the servo holds the last
    desired torque (initially the sensed torque of its first state: no jump at start-up).
    """

    def __init__(self, params: Mapping[str, Value], cycle_time: float) -> None:
        self.joint = str(params['joint'])
        self.index = JOINTS.index(self.joint)
        self.topic = motor_torque_command(self.joint)
        self.servo = TorqueServo(params, cycle_time)
        self.answered_t = -1           # stamp of the last state answered
        self._codec = JointStateCodec([self.joint], with_position=False, with_velocity=False)
        self._desired: dict[int, tuple[float | None, float]] = {}  # by stamp
        self._latest: tuple[float | None, float] | None = None
        self._tau_d: float | None = None
        self._vff = 0.0

    def receive_desired(self, t_ns: int, tau_d: float | None, v_ff: float) -> None:
        """The desired torque stamped ``t_ns`` (None: the message does not name this joint)."""
        self._desired[t_ns] = self._latest = (tau_d, v_ff)
        if len(self._desired) > 16:
            del self._desired[min(self._desired)]

    def desired_pending(self) -> bool:
        """Lock-step: the desired torque stamped t_{k-1} has not arrived yet. A stamp that can
        no longer come (later ones did: published before this servo joined a running graph)
        is not waited for; the servo holds then."""
        t = self.answered_t
        return t >= 0 and t not in self._desired and not any(s > t for s in self._desired)

    def answer(self, t_ns: int, tau: float, v_m: float, tau_m: float, *,
               lockstep: bool = True) -> bytes:
        """The command for the state stamped ``t_ns`` (sensed torque ``tau``, motor velocity
        ``v_m``, torque actual ``tau_m``), serialized, stamped ``t_ns``. ``lockstep``: use the
        desired torque stamped t_{k-1}; otherwise (real time) the newest one received."""
        if lockstep:
            entry = self._desired.get(self.answered_t)
            for old in [s for s in self._desired if s <= self.answered_t]:
                del self._desired[old]
        else:
            entry = self._latest
        if entry is not None and entry[0] is not None:
            self._tau_d, self._vff = entry
        if self._tau_d is None:
            self._tau_d = tau
        u = self.servo.step(tau, v_m, self._tau_d, self._vff, tau_m)
        self.answered_t = t_ns
        sec, nsec = divmod(t_ns, 1_000_000_000)
        return self._codec.encode(sec, nsec, effort=(u,))


class TorqueServoNode(Node):
    """One joint torque servo node (see module docstring)."""

    def __init__(self, node_name: str = 'torque_servo', **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        self._cycle: ServoCycle | None = None
        self.params = ParameterBinding(self, PARAMETERS, on_change=self._on_params,
                                       validate_extra=self._refusal)
        p = self.params.values
        self._cycle = cycle = ServoCycle(p, float(p['cycle_time']))
        self._lockstep = bool(p['wait_for_desired'])
        self._state_codec = JointStateCodec(JOINTS)
        self._desired_reader = DesiredTorque(cycle.joint)
        self._pub = self.create_publisher(JointState, cycle.topic, STATE_QOS)
        for topic, callback in ((JOINT_STATES, self._on_joint_state),
                                (MOTOR_STATES, self._on_motor_state),
                                (DESIRED_TORQUES, self._on_desired)):
            self.create_subscription(JointState, topic, callback, STATE_QOS, raw=True)
        self._joint_t = self._motor_t = -1
        self._tau = self._vm = self._tm = 0.0
        self._last_state_wall = time.monotonic()
        self._stale = False
        self.create_timer(0.1, self._check_stale,
                          clock=RosClock(clock_type=ClockType.STEADY_TIME))

    @staticmethod
    def _refusal(proposed: dict[str, Value]) -> str | None:
        """Refuse combinations the servo cannot run (e.g. h0 below the cycle time)."""
        return servo_params_problem(proposed, float(proposed['cycle_time']))

    def _on_params(self, changed: dict[str, Value]) -> None:
        cycle = self._cycle
        if cycle is not None:
            cycle.servo.set_params(changed)
            answered = cycle.answered_t
            self.get_logger().info('applied from the ' + (
                f'state after t={answered * 1e-9:.6f} s' if answered >= 0 else 'first state'))

    # -- inputs ------------------------------------------------------------------------------
    def _on_joint_state(self, data: bytes) -> None:
        sec, nsec, _q, _v, tau = self._state_codec.decode_joint(data, self._index)
        self._joint_t = sec * 1_000_000_000 + nsec
        self._tau = tau
        self._try_answer()

    def _on_motor_state(self, data: bytes) -> None:
        sec, nsec, _qm, vm, tm = self._state_codec.decode_joint(data, self._index)
        self._motor_t = sec * 1_000_000_000 + nsec
        self._vm, self._tm = vm, tm
        self._try_answer()

    def _on_desired(self, data: bytes) -> None:
        try:
            t, tau_d, vff = self._desired_reader.read(data)
        except (LayoutMismatch, ValueError):
            self.get_logger().warning('dropped a malformed /desired_joint_torques message',
                                      throttle_duration_sec=1.0)
            return
        assert self._cycle is not None
        self._cycle.receive_desired(t, tau_d, vff)
        self._try_answer()

    # -- the cycle ---------------------------------------------------------------------------
    @property
    def _index(self) -> int:
        assert self._cycle is not None
        return self._cycle.index

    def _try_answer(self) -> None:
        cycle = self._cycle
        assert cycle is not None
        t = self._joint_t
        if t != self._motor_t or t <= cycle.answered_t:
            return
        if self._lockstep and cycle.desired_pending():
            return
        self._last_state_wall = time.monotonic()
        if self._stale:
            self._stale = False
            self.get_logger().info('state stream is back: commanding again')
        self._pub.publish(cycle.answer(t, self._tau, self._vm, self._tm,
                                     lockstep=self._lockstep))

    def close(self) -> None:
        self._pub.wait_for_all_acked(Duration(seconds=1.0))

    def _check_stale(self) -> None:
        assert self._cycle is not None
        if self._cycle.answered_t < 0 or self._stale:
            return
        if time.monotonic() - self._last_state_wall > float(self.params.values['state_timeout']):
            self._stale = True
            self.get_logger().error(
                f'no /joint_states for {self.params.values["state_timeout"]} s: the hardware '
                'has stopped or died; not commanding until the state stream is back')


def main(args: list[str] | None = None) -> int:
    return run_node(TorqueServoNode, args)
