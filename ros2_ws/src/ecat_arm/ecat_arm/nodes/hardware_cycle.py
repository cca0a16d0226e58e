"""One bus cycle of the hardware, free of ROS plumbing: the hardware node and the in-process
runner both drive :class:`HardwareCycle`, so they publish/record byte-identical data for the
same plant state and apply commands in the same order (docs/design.md §2).

Per cycle k: :meth:`HardwareCycle.messages` serializes the state s_k stamped t_k (``/clock``,
``/joint_states`` (q, q', sensed joint torque), ``/motor_states`` (motor position, motor velocity,
torque actual), ``/ft_sensor/wrench``, ``/hardware/true_friction`` (ground truth: motor friction
torque per joint, then the contact force x, y, z in the world frame), and ``/diagnostics`` when
due); :meth:`HardwareCycle.advance` applies the cycle's commands and integrates the plant to
t_{k+1}. How the commands are collected (lock-step, real time, in-process) is the runner's.
"""
from __future__ import annotations

import struct
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import WrenchStamped
from numpy.typing import ArrayLike

from ecat_arm.joint_state_codec import JointStateCodec, StampedDoublesCodec, ns_to_stamp
from ecat_arm.topics import (
    CLOCK,
    DIAGNOSTICS,
    JOINT_STATES,
    MOTOR_STATES,
    TRUE_FRICTION,
    WRENCH,
)
from ecat_arm_core.hardware import HARDWARE_PARAMETERS, ArmHardware, HardwareState
from ecat_arm_core.parameters import Value

if TYPE_CHECKING:
    from ecat_arm.wire import WireHardware

PLANT_PARAMETERS = frozenset(s.name for s in HARDWARE_PARAMETERS)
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

    return StampedDoublesCodec(msg, assign, 6)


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


class _CdrWriter:
    """Little-endian XCDR1, as rmw_fastrtps writes it, with every alignment byte zero, padded
    with zeros to a multiple of 4 bytes: the payload Fast DDS delivers to a reader in another
    process (in the same process the published bytes arrive as they are), so the recorder of a
    composed graph, of one process per node and the in-process runner store the same bytes.

    rclpy's ``serialize_message`` leaves the alignment padding uninitialised (whatever the
    buffer held: equal messages came out as different bytes run to run) and may return stray
    bytes after the message; a bag written from its output is not byte-reproducible."""

    def __init__(self) -> None:
        self.buf = bytearray(_CDR_LE)

    def _align(self, size: int) -> None:
        self.buf += bytes(-(len(self.buf) - 4) % size)  # aligned from the end of the header

    def byte(self, value: bytes) -> None:
        self.buf += value

    def uint32(self, value: int) -> None:
        self._align(4)
        self.buf += struct.pack('<I', value)

    def stamp(self, sec: int, nanosec: int) -> None:
        self._align(4)
        self.buf += struct.pack('<iI', sec, nanosec)

    def string(self, text: str) -> None:
        data = text.encode()
        self.uint32(len(data) + 1)
        self.buf += data + b'\x00'

    def payload(self) -> bytes:
        return bytes(self.buf + bytes(-len(self.buf) % 4))


def _status(out: _CdrWriter, level: bytes, name: str, message: str, hardware_id: str,
            values: Mapping[str, object]) -> None:
    out.byte(level)
    out.string(name)
    out.string(message)
    out.string(hardware_id)
    out.uint32(len(values))
    for k, v in values.items():
        out.string(str(k))
        out.string(str(v))


class DiagnosticsEncoder:
    """/diagnostics: one status per drive (ERROR with the cause when faulted) and the bus.

    A diagnostic_msgs/DiagnosticArray in CDR (header; status[]: level, name, message,
    hardware_id, values[]: key, value), written here with zero padding (:class:`_CdrWriter`),
    so equal diagnostics are equal bytes in every run and every runtime.

    The drives' statuses, ~300 strings, are encoded again only when ``drives`` is another
    object (DiagnosticsSchedule rebuilds it when a drive changes): the header before them has a
    fixed size, so their bytes do not depend on the stamp, and the bus status is written after
    them each time (encoding everything took ~0.5 ms, a 1 kHz cycle's deadline every 100 ms)."""

    def __init__(self) -> None:
        self._drives: Sequence[dict] | None = None
        self._count = -1
        self._prefix = b''  # frame_id, status count and the drives' statuses

    def encode(self, t_ns: int, drives: Sequence[dict], bus: Mapping[str, object]) -> bytes:
        if drives is not self._drives or self._count != len(drives):
            out = _CdrWriter()
            out.stamp(0, 0)
            out.string('')  # frame_id
            out.uint32(len(drives) + 1)
            for d in drives:
                fault = str(d.get('fault', '') or d.get('cause', '') or '')
                _status(out, DiagnosticStatus.ERROR if fault else DiagnosticStatus.OK,
                        f'hardware: drive {d.get("name")}', fault or str(d.get('state')),
                        str(d.get('name')), d)
            self._drives, self._count, self._prefix = drives, len(drives), bytes(out.buf[12:])
        out = _CdrWriter()
        out.stamp(*ns_to_stamp(t_ns))
        out.buf += self._prefix
        _status(out, DiagnosticStatus.OK, 'hardware: bus', str(bus.get('mode', '')),
                'ethercat', bus)
        return out.payload()


def diagnostics_message(t_ns: int, drives: Sequence[dict], bus: Mapping[str, object]) -> bytes:
    """:class:`DiagnosticsEncoder`'s message, on its own (no cache)."""
    return DiagnosticsEncoder().encode(t_ns, drives, bus)


@dataclass
class BusCounters:
    """What the bus status of ``/diagnostics`` reports besides the drives: the pacing mode
    and what the pacing counted (always zero in-process, where no frame can be late); in
    real-time mode also the commands each drive missed and the state-to-command latency
    (``realtime``: the hardware's RealtimePacer, see hardware_pacing)."""

    mode: str
    lockstep_timeouts: int = 0
    deadline_misses: int = 0
    dropped_commands: int = 0
    realtime: Any = None

    def status(self, cycle: int) -> dict[str, object]:
        out: dict[str, object] = {
            'mode': self.mode, 'cycle': cycle, 'lockstep_timeouts': self.lockstep_timeouts,
            'deadline_misses': self.deadline_misses, 'dropped_commands': self.dropped_commands}
        if self.realtime is not None:
            summary = self.realtime.summary()
            missed = summary['missed_commands']
            out['missed_commands'] = sum(missed)
            out['missed_commands_by_drive'] = ' '.join(str(m) for m in missed)
            out['latency_p50_us'] = summary['p50_us']
            out['latency_p99_us'] = summary['p99_us']
            out['latency_max_us'] = summary['max_us']
            out['latency_histogram_us'] = ' '.join(
                f'{edge}:{count}' for edge, count in summary['latency_histogram_us'].items())
        return out


def _hardware(plant: Mapping[str, Value]) -> ArmHardware | WireHardware:
    """The arm on the bus ``plant['bus']`` names: in memory, or behind a real master."""
    if plant.get('bus', 'memory') == 'wire':
        from ecat_arm.wire import WireHardware  # pysoem and raw sockets only for a wire run
        return WireHardware(plant)
    return ArmHardware(plant)


class HardwareCycle:
    """The emulated arm one bus cycle at a time (see the module docstring).

    ``params`` are the hardware node's resolved parameters (plant parameters, plus
    ``duration`` and ``diagnostics_period``; others are ignored); ``mode`` names the pacing
    in the diagnostics (lock-step, real-time, in-process)."""

    def __init__(self, params: Mapping[str, Value], mode: str) -> None:
        plant = {k: v for k, v in params.items() if k in PLANT_PARAMETERS}
        self.hardware = hw = _hardware(plant)
        self.h_ns = int(round(hw.cycle_time * 1e9))
        self.duration_ns = int(round(float(params.get('duration', 0.0)) * 1e9))
        self.counters = BusCounters(mode)
        self._encoder = HardwareEncoder(hw.joint_names)
        self._schedule = DiagnosticsSchedule(float(params.get('diagnostics_period', 0.1)))
        self._diagnostics = DiagnosticsEncoder()

    @property
    def t_ns(self) -> int:
        """t_k of the current cycle k (ns)."""
        return self.hardware.cycle * self.h_ns

    @property
    def cycles(self) -> int:
        """Cycles in ``duration`` (the last state published is that of this cycle); 0: no end."""
        return -(-self.duration_ns // self.h_ns) if self.duration_ns else 0

    @property
    def finished(self) -> bool:
        """The duration has been run: the current state is the last one."""
        return bool(self.duration_ns) and self.t_ns >= self.duration_ns

    def state(self) -> HardwareState:
        return self.hardware.state()

    def messages(self, state: HardwareState | None = None) -> list[tuple[str, bytes]]:
        """(topic, serialized message) of the current cycle, in publishing order: the state,
        then ``/diagnostics`` when due (on a drive state change, else every period)."""
        t_ns = self.t_ns
        hw = self.hardware
        out = self._encoder.cycle(t_ns, hw.state() if state is None else state)
        drives = self._schedule.poll(t_ns, hw)
        if drives is not None:
            out.append((DIAGNOSTICS, self._diagnostics.encode(t_ns, drives,
                                                              self.counters.status(hw.cycle))))
        return out

    def advance(self, command: ArrayLike, received: ArrayLike) -> None:
        """Apply the cycle's commands (Nm; ``received[i]``: drive i got a frame with one) and
        integrate the plant to t_{k+1}."""
        self.hardware.step(command, received)

    def close(self) -> None:
        self.hardware.close()
