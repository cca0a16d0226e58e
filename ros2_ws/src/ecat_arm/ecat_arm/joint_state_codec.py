"""Fast CDR encoding/decoding of sensor_msgs/JointState with a fixed joint list.

``rclpy.serialization.deserialize_message`` costs ~35 µs per 7-joint JointState (it builds Python
lists, strings and arrays); at 1 kHz with seven servos each reading two state topics that alone is
half the cycle budget. In a running graph the joint names never change, so the byte layout of a
JointState is fixed except for the stamp and the numbers. :class:`JointStateCodec` learns that
layout once from rclpy's own serializer (so it follows whatever CDR the rmw uses) and then

- ``encode`` writes stamp and arrays into a preallocated template with ``struct.pack_into``;
- ``decode_*`` checks the message against the template (names, frame id and array lengths must
  match byte for byte, else :class:`LayoutMismatch`) and reads numbers at fixed offsets.

The result is what rclpy's serializer writes, with the alignment padding (which rclpy leaves
uninitialised) zeroed, so equal messages are equal bytes in every process (tested).
"""
from __future__ import annotations

import struct
from collections.abc import Callable, Sequence

from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState

_DOUBLE = struct.Struct('<d')
_NAN = float('nan')
_STAMP = struct.Struct('<iI')


class LayoutMismatch(ValueError):
    """A message whose names, frame id or array lengths differ from the codec's layout."""


def _layout(blob: bytes, n_names: int) -> tuple[list[tuple[int, int]], int]:
    """(start, end) of the alignment padding in a serialized JointState (XCDR1: 4-byte strings
    and counts, 8-byte doubles, aligned relative to the body after the 4-byte header), and the
    message's length. rclpy leaves padding bytes uninitialised and serialize_message may return
    stray bytes after the message: templates zero the one and drop the other."""
    pads: list[tuple[int, int]] = []
    at = 4 + 8  # encapsulation header, stamp

    def align(to: int) -> None:
        nonlocal at
        end = 4 + -(-(at - 4) // to) * to
        if end > at:
            pads.append((at, end))
        at = end

    def string() -> None:
        nonlocal at
        align(4)
        (length,) = struct.unpack_from('<I', blob, at)
        at += 4 + length

    string()  # frame_id
    align(4)
    at += 4  # name count
    for _ in range(n_names):
        string()
    for _array in range(3):
        align(4)
        (count,) = struct.unpack_from('<I', blob, at)
        at += 4
        if count:
            align(8)
            at += 8 * count
    return pads, at


def _find(blob: bytes, needle: bytes) -> int:
    at = blob.find(needle)
    if at < 0 or blob.find(needle, at + 1) >= 0:
        raise RuntimeError('could not locate a JointState field in its serialization')
    return at


class JointStateCodec:
    """Encoder/decoder for JointStates with these ``names`` and these array lengths.

    ``with_position``/``with_velocity``/``with_effort`` say which arrays are present (full length)
    or empty; e.g. a one-joint motor torque command has only ``effort``.
    """

    def __init__(self, names: Sequence[str], frame_id: str = '', *, with_position: bool = True,
                 with_velocity: bool = True, with_effort: bool = True) -> None:
        self.names = tuple(names)
        n = self.n = len(self.names)
        present = (with_position, with_velocity, with_effort)
        # Distinct marker values locate each array in the serialized template.
        markers = [[float(1000 * (f + 1) + i) + 0.5 for i in range(n)] if on else []
                   for f, on in enumerate(present)]
        msg = JointState()
        msg.header.frame_id = frame_id
        msg.name = list(self.names)
        msg.position, msg.velocity, msg.effort = markers
        raw = serialize_message(msg)
        pads, length = _layout(raw, n)
        template = bytearray(raw[:length])
        for start, end in pads:
            template[start:end] = bytes(end - start)
        blob = bytes(template)
        self._template = template
        self._offsets: list[int | None] = [
            _find(blob, struct.pack(f'<{n}d', *m)) if m else None for m in markers]
        self._array = struct.Struct(f'<{n}d')
        # Everything after the stamp up to the first array but the padding must match exactly.
        first = min((o for o in self._offsets if o is not None), default=len(blob))
        edges = [12] + [x for start, end in pads if end <= first for x in (start, end)] + [first]
        self._segments = [(edges[i], edges[i + 1], blob[edges[i]:edges[i + 1]])
                          for i in range(0, len(edges), 2) if edges[i + 1] > edges[i]]
        self._size = len(blob)
        self._fixed_end = first
        self._fixed = blob[12:first]  # with zero padding, as this codec writes it

    @property
    def size(self) -> int:
        return self._size

    # -- encoding --------------------------------------------------------------------------
    def encode(self, sec: int, nanosec: int, position: Sequence[float] | None = None,
               velocity: Sequence[float] | None = None,
               effort: Sequence[float] | None = None) -> bytes:
        """Serialized JointState with this stamp and arrays (each of length n, where present)."""
        buf = self._template
        _STAMP.pack_into(buf, 4, sec, nanosec)
        for off, values in zip(self._offsets, (position, velocity, effort)):
            if off is not None:
                self._array.pack_into(buf, off, *values)  # type: ignore[misc]
        return bytes(buf)

    # -- decoding --------------------------------------------------------------------------
    def _check(self, data: bytes) -> None:
        if len(data) == self._size and data[12:self._fixed_end] == self._fixed:
            return  # the common case: written by a codec like this one (zero padding)
        if len(data) != self._size or any(data[a:b] != ref for a, b, ref in self._segments):
            raise LayoutMismatch(
                f'JointState layout differs from the expected joints {list(self.names)}')

    @staticmethod
    def stamp(data: bytes) -> tuple[int, int]:
        """(sec, nanosec) of a serialized message that starts with a std_msgs/Header."""
        return _STAMP.unpack_from(data, 4)

    def decode(self, data: bytes) -> tuple[int, int, tuple | None, tuple | None, tuple | None]:
        """(sec, nanosec, position, velocity, effort); absent arrays are None."""
        self._check(data)
        sec, nsec = _STAMP.unpack_from(data, 4)
        arrays = [self._array.unpack_from(data, off) if off is not None else None
                  for off in self._offsets]
        return sec, nsec, arrays[0], arrays[1], arrays[2]

    def decode_joint(self, data: bytes, index: int) -> tuple[int, int, float, float, float]:
        """(sec, nanosec, position[i], velocity[i], effort[i]) of one joint (NaN if absent)."""
        self._check(data)
        sec, nsec = _STAMP.unpack_from(data, 4)
        unpack = _DOUBLE.unpack_from
        vals = [unpack(data, off + 8 * index)[0] if off is not None else _NAN
                for off in self._offsets]
        return sec, nsec, vals[0], vals[1], vals[2]


class StampedDoublesCodec:
    """A stamped message whose payload is ``n`` contiguous doubles after a fixed frame id —
    WrenchStamped (force, torque), PoseStamped (position, orientation x y z w) — written by
    packing stamp and numbers into a template learned from rclpy's serializer (padding zeroed,
    stray bytes dropped, as :class:`JointStateCodec` does)."""

    def __init__(self, msg: object, assign: Callable[[object, Sequence[float]], None],
                 n: int) -> None:
        marks = [2000.5 + i for i in range(n)]
        assign(msg, marks)
        self._numbers = struct.Struct(f'<{n}d')
        blob = serialize_message(msg)
        self._at = _find(blob, self._numbers.pack(*marks))
        frame_id = msg.header.frame_id  # type: ignore[attr-defined]
        name_end = 16 + len(frame_id.encode()) + 1
        self._buf = bytearray(blob[:self._at + self._numbers.size])
        self._buf[name_end:self._at] = bytes(self._at - name_end)

    def encode(self, sec: int, nsec: int, numbers: Sequence[float]) -> bytes:
        _STAMP.pack_into(self._buf, 4, sec, nsec)
        self._numbers.pack_into(self._buf, self._at, *numbers)
        return bytes(self._buf)


def ns_to_stamp(t_ns: int) -> tuple[int, int]:
    return t_ns // 1_000_000_000, t_ns % 1_000_000_000
