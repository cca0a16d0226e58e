"""``joint{i}_torque_servo``: one joint's torque servo (a thin wrapper of TorqueServo).

Subscribes ``/joint_states`` (sensed joint torque), ``/motor_states`` (motor velocity) and
``/desired_joint_torques`` (tau_d, v_ff); publishes ``/joint{i}/motor_torque_command`` stamped
with the state it answers. Timing contract (DESIGN.md §2): at cycle k the servo uses the state
of cycle k and the desired torque stamped t_{k-1}, so the impedance/reference nodes and the
servos compute in parallel and the result does not depend on message arrival order. With
``wait_for_desired`` (lock-step runs with a desired-torque source) the servo waits for that
message; at cycle 0, and for a joint the desired message does not name, it holds the last
desired torque (initially the sensed torque of the first cycle: no jump at start-up). A servo
started into a running graph holds it too for a stamp whose desired torque it missed.

If no state arrives for ``state_timeout`` seconds (wall clock) the servo stops commanding and
says so: the hardware has stopped or died.
"""
from __future__ import annotations

import time
from typing import Any

from rclpy.clock import Clock as RosClock
from rclpy.clock_type import ClockType
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState

from ecat_arm.joint_state_codec import JointStateCodec, LayoutMismatch
from ecat_arm.node_runtime import STATE_QOS, run_node
from ecat_arm.parameter_binding import ParameterBinding
from ecat_arm_core.control.servo import SERVO_PARAMETERS, TorqueServo, servo_params_problem
from ecat_arm_core.parameters import ParamSpec, Value

NODE_PARAMETERS: tuple[ParamSpec, ...] = (
    ParamSpec('wait_for_desired', False, 'lock-step: wait for the desired torque of the previous '
              'cycle before answering a state', read_only=True),
    ParamSpec('cycle_time', 0.001, 'bus cycle h (s), as the hardware runs it', 0.00025, 0.004,
              read_only=True),
    ParamSpec('state_timeout', 1.0, 'stop commanding when no state came for this long (s, wall)',
              0.01, 600.0),
)
PARAMETERS: tuple[ParamSpec, ...] = tuple(SERVO_PARAMETERS) + NODE_PARAMETERS
JOINTS = [f'joint{i}' for i in range(1, 8)]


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


class TorqueServoNode(Node):
    """One joint torque servo node (see module docstring)."""

    def __init__(self, node_name: str = 'torque_servo', **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        self._servo: TorqueServo | None = None
        self.params = ParameterBinding(self, PARAMETERS, on_change=self._on_params,
                                       validate_extra=self._refusal)
        p = self.params.values
        joint = str(p['joint'])
        if joint not in JOINTS:
            raise ValueError(f'{self.get_name()}: joint must be one of {JOINTS}, got {joint!r}')
        self._index = JOINTS.index(joint)
        self._servo = TorqueServo(p, float(p['cycle_time']))
        self._wait = bool(p['wait_for_desired'])
        self._state_codec = JointStateCodec(JOINTS)
        self._cmd_codec = JointStateCodec([joint], with_position=False, with_velocity=False)
        self._desired_reader = DesiredTorque(joint)
        self._pub = self.create_publisher(JointState, f'/{joint}/motor_torque_command', STATE_QOS)
        self.create_subscription(JointState, '/joint_states', self._on_joint_state, STATE_QOS,
                                 raw=True)
        self.create_subscription(JointState, '/motor_states', self._on_motor_state, STATE_QOS,
                                 raw=True)
        self.create_subscription(JointState, '/desired_joint_torques', self._on_desired,
                                 STATE_QOS, raw=True)
        self._joint_t = self._motor_t = -1
        self._tau = self._vm = 0.0
        self._answered_t = -1          # stamp of the last state answered
        self._prev_t: int | None = None  # stamp of the state before the one pending
        self._tau_d: float | None = None
        self._vff = 0.0
        self._desired: dict[int, tuple[float | None, float]] = {}  # by stamp
        self._desired_latest: tuple[float | None, float] | None = None
        self._last_state_wall = time.monotonic()
        self._stale = False
        self.create_timer(0.1, self._check_stale,
                          clock=RosClock(clock_type=ClockType.STEADY_TIME))

    @staticmethod
    def _refusal(proposed: dict[str, Value]) -> str | None:
        """Refuse combinations the servo cannot run (e.g. h0 below the cycle time)."""
        return servo_params_problem(proposed, float(proposed['cycle_time']))

    def _on_params(self, changed: dict[str, Value]) -> None:
        if self._servo is not None:
            self._servo.set_params(changed)

    # -- inputs ------------------------------------------------------------------------------
    def _on_joint_state(self, data: bytes) -> None:
        sec, nsec, _q, _v, tau = self._state_codec.decode_joint(data, self._index)
        self._joint_t = sec * 1_000_000_000 + nsec
        self._tau = tau
        self._try_answer()

    def _on_motor_state(self, data: bytes) -> None:
        sec, nsec, _qm, vm, _tm = self._state_codec.decode_joint(data, self._index)
        self._motor_t = sec * 1_000_000_000 + nsec
        self._vm = vm
        self._try_answer()

    def _on_desired(self, data: bytes) -> None:
        try:
            t, tau_d, vff = self._desired_reader.read(data)
        except (LayoutMismatch, ValueError):
            self.get_logger().warning('dropped a malformed /desired_joint_torques message',
                                      throttle_duration_sec=1.0)
            return
        self._desired[t] = self._desired_latest = (tau_d, vff)
        if len(self._desired) > 16:
            del self._desired[min(self._desired)]
        self._try_answer()

    # -- the cycle ---------------------------------------------------------------------------
    def _try_answer(self) -> None:
        t = self._joint_t
        if t != self._motor_t or t <= self._answered_t:
            return
        if self._wait:
            if self._answered_t >= 0:
                entry = self._desired.get(self._answered_t)
                if entry is not None:
                    self._use_desired(entry)
                elif not any(s > self._answered_t for s in self._desired):
                    return  # tau_d stamped t_{k-1} not here yet
                # else it was missed (published before this servo joined a running graph;
                # later stamps arrive in order after it): hold the last desired torque.
                for old in [s for s in self._desired if s <= self._answered_t]:
                    del self._desired[old]
        elif self._desired_latest is not None:
            self._use_desired(self._desired_latest)
        self._last_state_wall = time.monotonic()
        if self._stale:
            self._stale = False
            self.get_logger().info('state stream is back: commanding again')
        servo = self._servo
        assert servo is not None
        if self._tau_d is None:
            self._tau_d = self._tau  # hold: no jump before the first desired torque
        u = servo.step(self._tau, self._vm, self._tau_d, self._vff)
        self._answered_t = t
        sec, nsec = divmod(t, 1_000_000_000)
        self._pub.publish(self._cmd_codec.encode(sec, nsec, effort=(u,)))

    def close(self) -> None:
        self._pub.wait_for_all_acked(Duration(seconds=1.0))

    def _use_desired(self, entry: tuple[float | None, float]) -> None:
        if entry[0] is not None:  # a message that does not name this joint: hold
            self._tau_d, self._vff = entry

    def _check_stale(self) -> None:
        if self._answered_t < 0 or self._stale:
            return
        if time.monotonic() - self._last_state_wall > float(self.params.values['state_timeout']):
            self._stale = True
            self.get_logger().error(
                f'no /joint_states for {self.params.values["state_timeout"]} s: the hardware '
                'has stopped or died; not commanding until the state stream is back')


def main(args: list[str] | None = None) -> int:
    return run_node(TorqueServoNode, args)
