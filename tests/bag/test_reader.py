"""BagReader: cut-short files read up to their last complete chunk, fast and exact numpy series,
one-line errors for bad input; the writer's disk-full path leaves a readable bag."""
from __future__ import annotations

import errno
import struct
import time

import numpy as np
import pytest
from mcap_ros2.decoder import DecoderFactory
from rclpy.serialization import serialize_message
from synthetic_bags import joint_state

from ecat_arm.bag import BagReader, BagWriteError, Rosbag2McapWriter
from ecat_arm.bag import writer as writer_module

NAMES = [f'joint{i}' for i in range(1, 8)]


def _message(k: int, frame: str = 'base', names=NAMES) -> bytes:
    return serialize_message(joint_state(k * 1_000_000, names, [0.01 * k] * 7, [1.0] * 7,
                                         [float(k)] * 7)) if frame == 'base' else \
        serialize_message(_with_frame(k, frame, names))


def _with_frame(k, frame, names):
    m = joint_state(k * 1_000_000, names, [0.01 * k] * 7, [1.0] * 7, [float(k)] * 7)
    m.header.frame_id = frame
    return m


def test_file_of_a_killed_writer_reads_every_message_up_to_the_last_flush(tmp_path):
    w = Rosbag2McapWriter(tmp_path / 'killed', flush_period=60.0)
    ch = w.add_topic('/joint_states', 'sensor_msgs/msg/JointState')
    w.add_run_info(experiment='{name: x, kind: torque_step}')
    for k in range(300):
        w.write(ch, _message(k), k * 1_000_000, k * 1_000_000)
        if k == 249:
            w.flush()
    # what a SIGKILL leaves: the file as it is on disk, no summary, no metadata.yaml
    snapshot = (tmp_path / 'killed' / 'killed_0.mcap').read_bytes()
    (tmp_path / 'copy').mkdir()
    (tmp_path / 'copy' / 'copy_0.mcap').write_bytes(snapshot)
    reader = BagReader(tmp_path / 'copy')
    assert not reader.complete
    assert reader.topics['/joint_states'].count == 250
    assert reader.run_info().experiment == {'name': 'x', 'kind': 'torque_step'}
    np.testing.assert_array_equal(reader.series('/joint_states')['effort'][:, 3], np.arange(250))
    w.close()
    assert BagReader(tmp_path / 'killed').complete


def test_a_file_cut_anywhere_reads_a_prefix_of_the_messages(tmp_path):
    with Rosbag2McapWriter(tmp_path / 'full', chunk_size=2000) as w:
        ch = w.add_topic('/joint_states', 'sensor_msgs/msg/JointState')
        for k in range(200):
            w.write(ch, _message(k), k * 1_000_000, k * 1_000_000)
    data = (tmp_path / 'full' / 'full_0.mcap').read_bytes()
    cut_file = tmp_path / 'cut.mcap'
    counts = []
    for cut in range(4000, len(data), 997):
        cut_file.write_bytes(data[:cut])
        reader = BagReader(cut_file)
        assert not reader.complete
        effort = reader.series('/joint_states')['effort'][:, 0]
        np.testing.assert_array_equal(effort, np.arange(effort.size))  # a prefix, in order
        counts.append(effort.size)
    assert counts == sorted(counts) and 0 < counts[0] < counts[-1] <= 200


@pytest.mark.parametrize('case, message', [
    ('missing', 'no such file or directory'),
    ('not_mcap', 'not an MCAP file'),
    ('cut_in_header', 'cut off inside its header'),
    ('header_only', 'truncated MCAP file without one complete chunk'),
    ('empty_dir', r'not a bag directory \(0 .mcap files'),
    ('damaged', 'unreadable MCAP file: McapError: message on unknown channel 7'),
])
def test_bad_input_is_one_clear_line(tmp_path, case, message):
    path = tmp_path / case
    if case == 'not_mcap':
        path.write_text('rosbag2_bagfile_information: {}\n')
    elif case in ('cut_in_header', 'header_only'):
        with Rosbag2McapWriter(tmp_path / 'src') as w:
            ch = w.add_topic('/joint_states', 'sensor_msgs/msg/JointState')
            w.write(ch, _message(0), 0, 0)
        data = (tmp_path / 'src' / 'src_0.mcap').read_bytes()
        path.write_bytes(data[:40] if case == 'cut_in_header' else data[:200])
    elif case == 'empty_dir':
        path.mkdir()
    elif case == 'damaged':
        from mcap.writer import Writer
        with path.open('wb') as f:
            w = Writer(f)
            w.start('ros2', 'test')
            w.add_message(channel_id=7, log_time=0, data=b'', publish_time=0)
            w.finish()
    with pytest.raises(ValueError, match=message) as info:
        BagReader(path)
    assert '\n' not in str(info.value) and str(path) in str(info.value)


def test_series_of_missing_or_unsupported_topics_names_the_problem(tmp_path):
    with Rosbag2McapWriter(tmp_path / 'b') as w:
        w.add_topic('/joint_states', 'sensor_msgs/msg/JointState')
        w.add_topic('/rosout', 'rcl_interfaces/msg/Log')
    reader = BagReader(tmp_path / 'b')
    with pytest.raises(ValueError, match='no topic /ft_sensor/wrench in the bag'):
        reader.series('/ft_sensor/wrench')
    with pytest.raises(ValueError, match='topic /joint_states has no messages'):
        reader.series('/joint_states')
    with pytest.raises(ValueError, match='is rcl_interfaces/msg/Log'):
        reader.series('/rosout')


def test_series_decodes_50k_joint_states_in_seconds_and_exactly(tmp_path):
    n = 50_000
    template = bytearray(_message(0))
    layout_offsets = [i for i in range(len(template) - 8)
                      if template[i:i + 8] == struct.pack('<d', 1.0)]
    velocity_at = layout_offsets[0]  # first of the seven 1.0 velocities
    with Rosbag2McapWriter(tmp_path / 'big') as w:
        ch = w.add_topic('/joint_states', 'sensor_msgs/msg/JointState')
        for k in range(n):
            struct.pack_into('<iI', template, 4, k // 1000, (k % 1000) * 1_000_000)
            struct.pack_into('<d', template, velocity_at, k * 0.5)
            w.write(ch, bytes(template), k * 1_000_000, k * 1_000_000)
    start = time.perf_counter()
    reader = BagReader(tmp_path / 'big')
    s = reader.series('/joint_states')
    elapsed = time.perf_counter() - start
    print(f'read and series of {n} JointStates: {elapsed:.2f} s')  # reported, not asserted
    assert s['names'] == NAMES and s['frame_id'] == 'base'
    np.testing.assert_allclose(s['t'], np.arange(n) * 1e-3, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(s['velocity'][:, 0], np.arange(n) * 0.5)
    np.testing.assert_array_equal(s['velocity'][:, 1], 1.0)
    _, _, raw = reader.raw('/joint_states')
    decode = DecoderFactory().decoder_for('cdr', reader._channel('/joint_states').schema)
    for k in range(0, n, 9973):
        m = decode(raw[k])
        np.testing.assert_array_equal(s['velocity'][k], m.velocity)
        np.testing.assert_array_equal(s['position'][k], m.position)


def test_series_handles_changing_frames_and_empty_fields_and_refuses_renamed_joints(tmp_path):
    msgs = [_message(0), _message(1, frame='tool'), _message(2, frame='longer_frame')]
    empty = joint_state(3_000_000, NAMES, [0.03] * 7, [], [3.0] * 7)
    msgs.append(serialize_message(empty))
    renamed = _message(4, names=['jointX'] + NAMES[1:])
    with Rosbag2McapWriter(tmp_path / 'mixed') as w:
        ch = w.add_topic('/joint_states', 'sensor_msgs/msg/JointState')
        bad = w.add_topic('/renamed', 'sensor_msgs/msg/JointState')
        for k, data in enumerate(msgs):
            w.write(ch, data, k, k)
        w.write(bad, _message(0), 0, 0)
        w.write(bad, renamed, 1, 1)
    reader = BagReader(tmp_path / 'mixed')
    s = reader.series('/joint_states')
    np.testing.assert_array_equal(s['effort'][:, 6], [0.0, 1.0, 2.0, 3.0])
    np.testing.assert_allclose(s['position'][:, 0], [0.0, 0.01, 0.02, 0.03])
    assert np.isnan(s['velocity'][3]).all() and (s['velocity'][:3] == 1.0).all()
    with pytest.raises(ValueError, match='joint names change within the topic'):
        reader.series('/renamed')


class _FullDisk:
    """A file that takes ``room`` bytes and then fails like a full disk (partial last write)."""

    def __init__(self, path, room):
        self._file = path.open('xb')
        self._room = room

    def write(self, data):
        if len(data) > self._room:
            self._file.write(bytes(data[:self._room]))
            self._room = 0
            raise OSError(errno.ENOSPC, 'No space left on device')
        self._room -= len(data)
        return self._file.write(data)

    def tell(self):
        return self._file.tell()

    def flush(self):
        self._file.flush()

    def close(self):
        self._file.close()


def test_disk_full_stops_the_writer_with_one_error_and_keeps_the_bag_readable(tmp_path,
                                                                             monkeypatch):
    monkeypatch.setattr(writer_module, '_open_output', lambda path: _FullDisk(path, 60_000))
    w = Rosbag2McapWriter(tmp_path / 'full', chunk_size=8000)
    ch = w.add_topic('/joint_states', 'sensor_msgs/msg/JointState')
    written = 0
    with pytest.raises(BagWriteError, match='disk full after') as info:
        for k in range(10_000):
            w.write(ch, _message(k), k, k)
            written += 1
    assert info.value.errno == errno.ENOSPC
    with pytest.raises(BagWriteError, match='disk full'):
        w.write(ch, _message(0), 0, 0)
    with pytest.raises(BagWriteError, match='disk full'):
        w.close()
    reader = BagReader(tmp_path / 'full')
    count = reader.topics['/joint_states'].count
    assert 0 < count <= written < 10_000
    np.testing.assert_array_equal(reader.series('/joint_states')['effort'][:, 0], np.arange(count))
