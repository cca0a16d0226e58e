"""The hardware's messages of one cycle, serialized: shared by the hardware node and the
in-process runner, so both write byte-identical data for the same plant state.

Topics (DESIGN.md §2): ``/clock``, ``/joint_states`` (q, q', sensed joint torque),
``/motor_states`` (motor position, motor velocity, applied motor torque), ``/ft_sensor/wrench``,
``/hardware/true_friction`` (ground truth: motor friction torque per joint, then the contact
force x, y, z in the world frame), ``/diagnostics`` (built on change / periodically).
"""
from __future__ import annotations

import struct
from collections.abc import Mapping, Sequence
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import WrenchStamped
from rclpy.serialization import serialize_message

from ecat_arm.joint_state_codec import JointStateCodec, StampedDoublesCodec, ns_to_stamp

CLOCK = '/clock'
JOINT_STATES = '/joint_states'
MOTOR_STATES = '/motor_states'
WRENCH = '/ft_sensor/wrench'
TRUE_FRICTION = '/hardware/true_friction'
DIAGNOSTICS = '/diagnostics'
RECORDER_PROGRESS = '/recorder/progress'  # rosgraph_msgs/Clock: how far the bag is written
TOPIC_TYPES = {
    CLOCK: 'rosgraph_msgs/msg/Clock',
    JOINT_STATES: 'sensor_msgs/msg/JointState',
    MOTOR_STATES: 'sensor_msgs/msg/JointState',
    WRENCH: 'geometry_msgs/msg/WrenchStamped',
    TRUE_FRICTION: 'sensor_msgs/msg/JointState',
    DIAGNOSTICS: 'diagnostic_msgs/msg/DiagnosticArray',
}
CONTACT_NAMES = ('contact_force_x', 'contact_force_y', 'contact_force_z')
_CLOCK = struct.Struct('<4siI')
_CDR_LE = b'\x00\x01\x00\x00'
_SIX = struct.Struct('<6d')


def clock_message(t_ns: int) -> bytes:
    """A serialized rosgraph_msgs/Clock holding ``t_ns``."""
    return _CLOCK.pack(_CDR_LE, *ns_to_stamp(t_ns))


def clock_stamp_ns(data: bytes) -> int:
    """The time in a serialized rosgraph_msgs/Clock (little-endian CDR, as on this graph)."""
    _, sec, nsec = _CLOCK.unpack_from(data)
    return sec * 1_000_000_000 + nsec


def wrench_codec(frame_id: str) -> StampedDoublesCodec:
    """WrenchStamped with this frame id: force x y z, torque x y z."""
    msg = WrenchStamped()
    msg.header.frame_id = frame_id

    def assign(m: WrenchStamped, x: Sequence[float]) -> None:
        f, t = m.wrench.force, m.wrench.torque
        f.x, f.y, f.z, t.x, t.y, t.z = x

    return StampedDoublesCodec(msg, assign, 6)  # type: ignore[arg-type]


def _floats(values: Any) -> list[float]:
    return values.tolist() if hasattr(values, 'tolist') else list(values)


class HardwareEncoder:
    """Serializes a HardwareState (ecat_arm_core.hardware) into the cycle's messages."""

    def __init__(self, joint_names: Sequence[str]) -> None:
        names = list(joint_names)
        self.state = JointStateCodec(names)
        self.truth = JointStateCodec(names + list(CONTACT_NAMES), with_position=False,
                                     with_velocity=False)
        self.wrench = wrench_codec('ft_sensor')

    def cycle(self, t_ns: int, s: Any) -> list[tuple[str, bytes]]:
        """(topic, serialized message) of one cycle's state, in publishing order."""
        sec, nsec = ns_to_stamp(t_ns)
        # Plain floats: struct packs them several times faster than numpy scalars.
        q, dq, tau, qm, vm, tau_m = (_floats(a) for a in (s.q, s.dq, s.tau, s.qm, s.vm,
                                                          s.tau_m))
        return [
            (CLOCK, clock_message(t_ns)),
            (JOINT_STATES, self.state.encode(sec, nsec, q, dq, tau)),
            (MOTOR_STATES, self.state.encode(sec, nsec, qm, vm, tau_m)),
            (WRENCH, self.wrench.encode(sec, nsec, _floats(s.wrench))),
            (TRUE_FRICTION, self.truth.encode(
                sec, nsec, effort=_floats(s.friction) + _floats(s.contact_force))),
        ]


class DiagnosticsSchedule:
    """When /diagnostics is due: at once on any drive state change, else every period."""

    def __init__(self, period: float) -> None:
        self.period_ns = int(round(period * 1e9))
        self._last_ns: int | None = None
        self._last_states: tuple = ()
        self._version: int | None = None
        self._drives: list[dict] = []
        self._states: tuple = ()

    def poll(self, t_ns: int, hardware: Any) -> list[dict] | None:
        """The drives' diagnostics of an :class:`~ecat_arm_core.hardware.ArmHardware` when a
        message is due, else None; they (and the states compared) are rebuilt only when its
        ``diagnostics_version`` moved (every cycle would cost more than the bus exchange)."""
        version = hardware.diagnostics_version
        if version != self._version:
            self._drives, self._version = hardware.diagnostics(), version
            self._states = tuple(d.get('state') for d in self._drives)
        if (self._last_ns is not None and self._states == self._last_states
                and t_ns - self._last_ns < self.period_ns):
            return None
        self._last_ns, self._last_states = t_ns, self._states
        return self._drives


def diagnostics_message(t_ns: int, drives: Sequence[dict], bus: Mapping[str, object]) -> bytes:
    """/diagnostics: one status per drive (ERROR with the cause when faulted) and the bus."""
    msg = DiagnosticArray()
    msg.header.stamp.sec, msg.header.stamp.nanosec = ns_to_stamp(t_ns)
    for d in drives:
        fault = str(d.get('fault', '') or d.get('cause', '') or '')
        status = DiagnosticStatus(
            level=DiagnosticStatus.ERROR if fault else DiagnosticStatus.OK,
            name=f'hardware: drive {d.get("name")}', hardware_id=str(d.get('name')),
            message=fault or str(d.get('state')))
        status.values = [KeyValue(key=str(k), value=str(v)) for k, v in d.items()]
        msg.status.append(status)
    status = DiagnosticStatus(level=DiagnosticStatus.OK, name='hardware: bus',
                              hardware_id='ethercat', message=str(bus.get('mode', '')))
    status.values = [KeyValue(key=str(k), value=str(v)) for k, v in bus.items()]
    msg.status.append(status)
    return serialize_message(msg)
