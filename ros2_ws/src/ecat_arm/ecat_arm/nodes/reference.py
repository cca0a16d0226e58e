"""``reference``: a joint torque reference (square, sine, step, chirp, constant) for the servos.

On every ``/clock`` message (t_k, published by the hardware before the state of cycle k) it
publishes one ``/desired_joint_torques`` message stamped t_k: name = [joint], effort = [tau_d(t_k)]
and, with ``series_stiffness`` K_s_hat > 0, velocity = [v_ff(t_k)], the velocity feed-forward of
the paper's Fig. 4: ``v_ff = dtau_d/K_s_hat``, the motor velocity that makes the torque rise at
the reference's rate through joint spring and environment in series (a fixed link needs
``dtau/Km``, a compliant contact more); otherwise an empty velocity (no v_ff). The servos get
dtau_d from their own reference TD (``use_dtau_d``). Both values are pure functions of the stamp
(:mod:`ecat_arm_core.signals`), never of the node clock, so a lock-step run is
deterministic; a repeated stamp is not answered twice. Parameters: REFERENCE_PARAMETERS, all
live (a change applies from the next cycle).
"""
from __future__ import annotations

from typing import Any

from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from ecat_arm.joint_state_codec import JointStateCodec
from ecat_arm.nodes.hardware_cycle import clock_stamp_ns
from ecat_arm.runtime.node_runtime import run_node
from ecat_arm.runtime.parameter_binding import ParameterBinding
from ecat_arm.topics import CLOCK, DESIRED_TORQUES, STATE_QOS
from ecat_arm_core.parameters import ParamSpec, Value
from ecat_arm_core.signals import REFERENCE_PARAMETERS, torque_reference, torque_reference_rate

PARAMETERS: tuple[ParamSpec, ...] = REFERENCE_PARAMETERS


class ReferenceCycle:
    """The reference's output for one cycle, free of ROS plumbing (the node and the in-process
    runner share it): /desired_joint_torques at t_k, serialized, and the demand per joint."""

    def __init__(self, values: dict[str, Value]) -> None:
        self.joint = str(values['joint'])
        self._signal = torque_reference(values)
        self._rate = torque_reference_rate(values)
        stiffness = float(values.get('series_stiffness', 0.0))
        self._compliance = 1.0 / stiffness if stiffness > 0.0 else 0.0
        self._codec = JointStateCodec([self.joint], with_position=False,
                                      with_velocity=stiffness > 0.0)

    def step(self, t_ns: int) -> tuple[bytes, dict[str, tuple[float, float]]]:
        sec, nsec = divmod(t_ns, 1_000_000_000)
        t = t_ns * 1e-9
        tau_d = float(self._signal(t))
        if not self._compliance:
            return self._codec.encode(sec, nsec, effort=(tau_d,)), {self.joint: (tau_d, 0.0)}
        v_ff = self._rate(t) * self._compliance
        return (self._codec.encode(sec, nsec, velocity=(v_ff,), effort=(tau_d,)),
                {self.joint: (tau_d, v_ff)})


class ReferenceNode(Node):
    """The ``reference`` node (see module docstring)."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('reference', **kwargs)
        self._cycle: ReferenceCycle | None = None
        self._last_t: int | None = None
        self._values: dict[str, Value] = {}
        self.params = ParameterBinding(self, PARAMETERS, on_change=self._on_params,
                                       validate_extra=_refusal)
        self._pub = self.create_publisher(JointState, DESIRED_TORQUES, STATE_QOS)
        self.create_subscription(Clock, CLOCK, self._on_clock, STATE_QOS, raw=True)

    def _on_params(self, changed: dict[str, Value]) -> None:
        self._values.update(changed)  # all values on the first call, then what changed
        self._cycle = ReferenceCycle(self._values)

    def _on_clock(self, data: bytes) -> None:
        t_ns = clock_stamp_ns(data)
        if t_ns == self._last_t:
            return  # one output per cycle
        self._last_t = t_ns
        assert self._cycle is not None
        self._pub.publish(self._cycle.step(t_ns)[0])


def _refusal(values: dict[str, Value]) -> str | None:
    try:
        torque_reference(values)
    except ValueError as exc:
        return str(exc)
    return None


def main(args: list[str] | None = None) -> int:
    return run_node(ReferenceNode, args)
