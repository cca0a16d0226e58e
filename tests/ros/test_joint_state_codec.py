"""JointStateCodec writes exactly what rclpy's serializer writes and reads it back."""
from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState

from ecat_arm.joint_state_codec import JointStateCodec, LayoutMismatch, _layout
from ecat_arm.nodes.hardware_cycle import HardwareEncoder

NAMES = [f'joint{i}' for i in range(1, 8)]


def _rclpy_bytes(msg) -> bytes:
    """rclpy's serialization with its (uninitialised) alignment padding zeroed, stray bytes
    after the message dropped."""
    blob = bytearray(serialize_message(msg))
    pads, length = _layout(bytes(blob), len(msg.name))
    for start, end in pads:
        blob[start:end] = bytes(end - start)
    return bytes(blob[:length])


def _msg(sec, nsec, names, position, velocity, effort, frame_id=''):
    m = JointState()
    m.header.stamp.sec, m.header.stamp.nanosec = sec, nsec
    m.header.frame_id = frame_id
    m.name, m.position, m.velocity, m.effort = list(names), position, velocity, effort
    return m


def test_encode_equals_rclpy_up_to_padding() -> None:
    codec = JointStateCodec(NAMES)
    q = [0.1 * i - 0.3 for i in range(7)]
    v = [-1e-300, 2.5, math.pi, -0.0, 7.0, 1e9, 3.0]
    e = [float(i) ** 3 for i in range(7)]
    for sec, nsec in ((0, 0), (12, 999_999_999), (2**31 - 1, 1)):
        assert codec.encode(sec, nsec, q, v, e) == _rclpy_bytes(_msg(sec, nsec, NAMES, q, v, e))


def test_one_joint_effort_only_layout() -> None:
    codec = JointStateCodec(['joint4'], with_position=False, with_velocity=False)
    data = codec.encode(3, 500, effort=[12.25])
    assert data == _rclpy_bytes(_msg(3, 500, ['joint4'], [], [], [12.25]))
    assert len(data) == 60  # ... 4-byte effort count, 4 padding, one double
    assert deserialize_message(data, JointState).effort.tolist() == [12.25]
    sec, nsec, q, v, e = codec.decode_joint(data, 0)
    assert (sec, nsec, e) == (3, 500, 12.25) and math.isnan(q) and math.isnan(v)


def test_decode_reads_back_rclpy_messages() -> None:
    codec = JointStateCodec(NAMES, 'base')
    q, v, e = [1.0] * 7, [2.0 + i for i in range(7)], [-3.5] * 7
    data = serialize_message(_msg(5, 6, NAMES, q, v, e, 'base'))
    assert codec.decode(data) == (5, 6, tuple(q), tuple(v), tuple(e))
    assert codec.decode_joint(data, 3) == (5, 6, 1.0, 5.0, -3.5)


@pytest.mark.parametrize('names, lengths', [
    (['joint1', 'joint2', 'joint3', 'joint4', 'joint5', 'joint6', 'jointX'], (7, 7, 7)),
    (NAMES, (7, 7, 6)),
    (NAMES[:6], (6, 6, 6)),
])
def test_other_layouts_are_refused(names, lengths) -> None:
    codec = JointStateCodec(NAMES)
    data = serialize_message(_msg(1, 2, names, *([0.0] * n for n in lengths)))
    with pytest.raises(LayoutMismatch):
        codec.decode(data)


def test_hardware_encoder_messages_deserialize() -> None:
    class State:
        q = [0.1] * 7
        dq = [0.2] * 7
        tau = [0.3] * 7
        qm = [0.4] * 7
        vm = [0.5] * 7
        tau_m = [0.6] * 7
        wrench = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]
        friction = [0.7] * 7
        contact_force = [0.0, 0.0, -20.0]

    from geometry_msgs.msg import WrenchStamped
    from rosgraph_msgs.msg import Clock
    out = dict(HardwareEncoder(NAMES).cycle(1_500_000_000, State()))
    clock = deserialize_message(out['/clock'], Clock)
    assert (clock.clock.sec, clock.clock.nanosec) == (1, 500_000_000)
    wrench = deserialize_message(out['/ft_sensor/wrench'], WrenchStamped)
    assert wrench.header.frame_id == 'ft_sensor' and wrench.wrench.torque.z == 6.0
    truth = deserialize_message(out['/hardware/true_friction'], JointState)
    assert list(truth.name)[-3:] == ['contact_force_x', 'contact_force_y', 'contact_force_z']
    assert list(truth.effort)[-1] == -20.0
    motor = deserialize_message(out['/motor_states'], JointState)
    assert list(motor.velocity) == [0.5] * 7 and motor.header.stamp.nanosec == 500_000_000


def test_padding_is_ignored_when_reading_and_zero_when_writing() -> None:
    codec = JointStateCodec(NAMES)
    data = bytearray(serialize_message(_msg(1, 2, NAMES, [0.0] * 7, [1.0] * 7, [2.0] * 7)))
    # After the empty frame id (length at 12, one NUL at 16) bytes 17-19 are padding; joint1's
    # name (length at 24, 'joint1' NUL at 28-34) is followed by one padding byte, 35.
    assert _layout(bytes(data), 7)[0][:2] == [(17, 20), (35, 36)]
    for pad in (17, 18, 19, 35):
        data[pad] = 0x5A
    assert codec.decode_joint(bytes(data), 1)[3] == 1.0
    data[28] = ord('J')  # a real difference is still refused
    with pytest.raises(LayoutMismatch):
        codec.decode(bytes(data))
    out = codec.encode(1, 2, [0.0] * 7, [1.0] * 7, [2.0] * 7)
    assert out[17:20] == b'\x00\x00\x00' and out[35:36] == b'\x00'


@settings(max_examples=300, deadline=None)
@given(data=st.one_of(st.binary(max_size=400),
                      st.builds(lambda cut, junk: bytes(_TEMPLATE[:cut]) + junk,
                                st.integers(0, 300), st.binary(max_size=64))),
       flip=st.integers(0, 299))
def test_arbitrary_bytes_decode_or_raise_layout_mismatch(data, flip) -> None:
    """The hardware's command path: whatever arrives, decoding returns numbers or raises
    LayoutMismatch (dropped with a warning), never anything else."""
    codec = JointStateCodec(NAMES)
    for blob in (data, bytes(b ^ 0xFF if i == flip else b for i, b in enumerate(_TEMPLATE))):
        try:
            sec, nsec, q, v, e = codec.decode_joint(blob, 3)
        except LayoutMismatch:
            continue
        assert isinstance(sec, int) and isinstance(q, float) and isinstance(e, float)


_TEMPLATE = JointStateCodec(NAMES).encode(1, 2, [0.0] * 7, [0.0] * 7, [0.0] * 7)
