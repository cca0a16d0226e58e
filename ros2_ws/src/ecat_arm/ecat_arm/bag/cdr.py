"""Fast numpy extraction of the stamped message types the analysis needs, straight from CDR.

XCDR1 (what rmw_fastrtps writes): a 4-byte encapsulation header (``00 01`` little endian,
``00 00`` big endian), then the fields, each primitive aligned to its size counted from the end
of the header; strings are a uint32 length (including the NUL) and the bytes; sequences a uint32
count and the items. Layouts handled here:

- ``sensor_msgs/msg/JointState``: Header, string[] name, float64[] position, velocity, effort
- ``geometry_msgs/msg/WrenchStamped``: Header, 6 float64 (force xyz, torque xyz)
- ``geometry_msgs/msg/PoseStamped``: Header, 7 float64 (position xyz, orientation xyzw)

where Header = int32 sec, uint32 nanosec, string frame_id. Messages of a topic usually share one
layout (same frame and joint names), so they are parsed as one (N, L) byte matrix: the layout
of the first message of each length gives the byte offsets, every row is checked to carry the
same names/counts at those offsets, and the float64 columns are viewed out in one step. Rows
that differ are parsed one by one. Decoding 10^5 JointStates takes well under a second.
"""
from __future__ import annotations

import struct
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import cache, partial

import numpy as np

_LE = b'\x00\x01'
_BE = b'\x00\x00'


@dataclass(frozen=True)
class Layout:
    """Where the parts of one message are: ``arrays`` = (offset, count) of each float64 block,
    ``strings`` = the names found, ``fixed`` = byte ranges that must match between messages of
    the same layout (string lengths and bytes, sequence counts), ``end`` = CDR length."""

    little_endian: bool
    strings: tuple[str, ...]
    arrays: tuple[tuple[int, int], ...]
    fixed: tuple[tuple[int, int], ...]
    end: int


def _align(offset: int, size: int) -> int:
    return 4 + ((offset - 4 + size - 1) // size) * size


def _encapsulation(data: bytes) -> str:
    head = bytes(data[:2])
    if len(data) < 12 or head not in (_LE, _BE):
        raise ValueError('not a CDR message (bad or missing encapsulation header)')
    return '<' if head == _LE else '>'


def _string(data: bytes, offset: int, order: str, fixed: list[tuple[int, int]]) -> tuple[str, int]:
    offset = _align(offset, 4)
    (length,) = struct.unpack_from(order + 'I', data, offset)
    start = offset + 4
    if length == 0 or start + length > len(data):
        raise ValueError('string runs past the end of the message')
    fixed.append((offset, start + length))
    return bytes(data[start:start + length - 1]).decode(), start + length


def _float_block(data: bytes, offset: int, count: int) -> tuple[tuple[int, int], int]:
    if count:
        offset = _align(offset, 8)
    end = offset + 8 * count
    if end > len(data):
        raise ValueError('float64 data runs past the end of the message')
    return (offset, count), end


def joint_state_layout(data: bytes) -> Layout:
    """Layout of a serialized sensor_msgs/msg/JointState."""
    order = _encapsulation(data)
    fixed: list[tuple[int, int]] = []
    frame, offset = _string(data, 12, order, fixed)
    offset = _align(offset, 4)
    (n_names,) = struct.unpack_from(order + 'I', data, offset)
    fixed.append((offset, offset + 4))
    offset += 4
    names = []
    for _ in range(n_names):
        name, offset = _string(data, offset, order, fixed)
        names.append(name)
    arrays = []
    for _ in range(3):  # position, velocity, effort
        offset = _align(offset, 4)
        (count,) = struct.unpack_from(order + 'I', data, offset)
        fixed.append((offset, offset + 4))
        block, offset = _float_block(data, offset + 4, count)
        arrays.append(block)
    return Layout(order == '<', (frame, *names), tuple(arrays), tuple(fixed), offset)


def stamped_doubles_layout(data: bytes, count: int) -> Layout:
    """Layout of a Header followed by ``count`` float64 (WrenchStamped 6, PoseStamped 7)."""
    order = _encapsulation(data)
    fixed: list[tuple[int, int]] = []
    frame, offset = _string(data, 12, order, fixed)
    block, end = _float_block(data, offset, count)
    return Layout(order == '<', (frame,), (block,), tuple(fixed), end)


def joint_state_length(data: bytes) -> int:
    """The CDR length of a serialized JointState (``serialize_message`` may return more)."""
    return joint_state_layout(data).end


def cdr_length(type_name: str, data: bytes) -> int:
    """The CDR length of a serialized ``type_name`` message: JointState by its layout, other
    types by walking them with rosbags' deserialiser (Jazzy type store)."""
    if type_name == 'sensor_msgs/msg/JointState':
        return joint_state_layout(data).end
    store = _type_store()
    _encapsulation(data)
    msgdef = store.get_msgdef(type_name)
    func = msgdef.deserialize_cdr_le if bytes(data[:2]) == _LE else msgdef.deserialize_cdr_be
    _, end = func(data[4:], 0, msgdef.cls, store)
    return int(end) + 4


@cache
def _type_store():
    from rosbags.typesys import Stores, get_typestore
    return get_typestore(Stores.ROS2_JAZZY)


def stamps_ns(data: Sequence[bytes]) -> np.ndarray:
    """Header stamps (int64 ns) of messages that start with a Header or a Time."""
    out = np.empty(len(data), dtype=np.int64)
    for i, d in enumerate(data):
        order = '<' if bytes(d[:2]) == _LE else '>'
        sec, nsec = struct.unpack_from(order + 'iI', d, 4)
        out[i] = sec * 1_000_000_000 + nsec
    return out


def extract(data: Sequence[bytes],
            kind: str) -> tuple[np.ndarray, list[np.ndarray], tuple[str, ...]]:
    """Stamps (int64 ns), the float64 blocks as (N, count) arrays, and the strings (frame and,
    for JointState, joint names) of the first message.

    ``kind`` is 'joint_state', 'wrench' or 'pose'. An empty block in a message whose
    neighbours carry values (a JointState without velocity) reads as NaN. Raises ValueError when
    a message cannot be parsed, a block changes size or the joint names change."""
    layout_of: Callable[[bytes], Layout]
    if kind == 'joint_state':
        layout_of = joint_state_layout
    elif kind in ('wrench', 'pose'):
        layout_of = partial(stamped_doubles_layout, count=6 if kind == 'wrench' else 7)
    else:
        raise ValueError(f'unknown message kind {kind!r}')
    n = len(data)
    if n == 0:
        raise ValueError('no messages')
    first = layout_of(data[0])
    widths = [count for _, count in first.arrays]
    stamps = np.empty(n, dtype=np.int64)
    per_row: dict[int, tuple[Layout, bytes]] = {}
    blocks_by_row: list[tuple[np.ndarray, Layout, np.ndarray]] = []
    lengths = np.fromiter((len(d) for d in data), dtype=np.int64, count=n)
    for length in np.unique(lengths):
        rows = np.flatnonzero(lengths == length)
        layout = layout_of(data[int(rows[0])])
        matrix = np.frombuffer(b''.join(data[int(i)] for i in rows), dtype=np.uint8).reshape(
            len(rows), int(length))
        ok = (matrix[:, 0:2] == matrix[0, 0:2]).all(axis=1)  # same encapsulation
        for a, b in layout.fixed:
            ok &= (matrix[:, a:b] == matrix[0, a:b]).all(axis=1)
        if not layout.little_endian:
            ok[:] = False
        good = rows[ok]
        if good.size:
            sub = matrix[ok]
            stamps[good] = (np.ascontiguousarray(sub[:, 4:8]).view('<i4')[:, 0].astype(np.int64)
                            * 1_000_000_000
                            + np.ascontiguousarray(sub[:, 8:12]).view('<u4')[:, 0])
            blocks_by_row.append((good, layout, sub))
        for i in rows[~ok]:
            per_row[int(i)] = (layout_of(data[int(i)]), data[int(i)])
    # widths: the largest count seen per block; smaller non-empty counts are an error
    all_layouts = [lay for _, lay, _ in blocks_by_row] + [lay for lay, _ in per_row.values()]
    for lay in all_layouts:
        if lay.strings[1:] != first.strings[1:]:
            raise ValueError(f'joint names change within the topic ({list(first.strings[1:])} '
                             f'then {list(lay.strings[1:])})')
        for j, (_, count) in enumerate(lay.arrays):
            if count and widths[j] and count != widths[j]:
                raise ValueError(f'float64 block {j} changes size within the topic '
                                 f'({widths[j]} then {count} values)')
            widths[j] = max(widths[j], count)
    arrays = [np.full((n, w), np.nan) for w in widths]
    for rows, lay, sub in blocks_by_row:
        for j, (offset, count) in enumerate(lay.arrays):
            if count:
                arrays[j][rows] = np.ascontiguousarray(
                    sub[:, offset:offset + 8 * count]).view('<f8')
    for i, (lay, d) in per_row.items():
        order = '<' if lay.little_endian else '>'
        sec, nsec = struct.unpack_from(order + 'iI', d, 4)
        stamps[i] = sec * 1_000_000_000 + nsec
        for j, (offset, count) in enumerate(lay.arrays):
            if count:
                arrays[j][i] = struct.unpack_from(f'{order}{count}d', d, offset)
    return stamps, arrays, first.strings
