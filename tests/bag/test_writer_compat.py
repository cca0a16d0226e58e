"""Bags from Rosbag2McapWriter read back by independent implementations (rosbags, mcap_ros2)
with identical counts, types and content, and with the layout ros2 bag record -s mcap writes."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rclpy.serialization import serialize_message
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_typestore
from synthetic_bags import joint_state

from ecat_arm.bag import BagReader, Rosbag2McapWriter
from ecat_arm.bag.interfaces import DELIMITER, message_definition, type_hash

SHARE = Path(__import__('sys').prefix) / 'share'
N = 200


def _messages():
    """(topic, type, message factory(k)) for the graph's types, including a JointState with
    empty velocity (serialize_message adds stray bytes there, the writer must cut them)."""
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    from geometry_msgs.msg import PoseStamped, WrenchStamped
    from rcl_interfaces.msg import Log, Parameter, ParameterEvent, ParameterValue
    from rosgraph_msgs.msg import Clock

    def clock(k):
        m = Clock()
        m.clock.sec, m.clock.nanosec = divmod(k * 1_000_000, 10**9)
        return m

    def wrench(k):
        m = WrenchStamped()
        m.header.stamp = clock(k).clock
        m.header.frame_id = 'ft_sensor'
        m.wrench.force.z = -20.0 + 0.01 * k
        m.wrench.torque.x = 0.5 * k
        return m

    def pose(k):
        m = PoseStamped()
        m.header.stamp = clock(k).clock
        m.pose.position.x = 1e-3 * k
        m.pose.orientation.w = 1.0
        return m

    def diagnostics(k):
        m = DiagnosticArray()
        m.header.stamp = clock(k).clock
        m.status = [DiagnosticStatus(level=b'\x00', name='drive4', message='Operation enabled',
                                     values=[KeyValue(key='statusword', value=f'{0x27 + k}')])]
        return m

    def event(k):
        m = ParameterEvent(node='/joint4_torque_servo')
        m.stamp = clock(k).clock
        m.changed_parameters = [Parameter(name='pd_adrc.w0', value=ParameterValue(
            type=3, double_value=400.0 + k))]
        return m

    def log(k):
        m = Log(level=20, name='hardware', msg=f'cycle {k}', file='f.py', function='g', line=k)
        m.stamp = clock(k).clock
        return m

    return [
        ('/clock', 'rosgraph_msgs/msg/Clock', clock),
        ('/joint_states', 'sensor_msgs/msg/JointState',
         lambda k: joint_state(k * 1_000_000, ['joint4', 'joint6'], [0.1 * k, 0.2],
                               [] if k % 3 == 0 else [1.0, 2.0], [5.0 + k, -1.0])),
        ('/ft_sensor/wrench', 'geometry_msgs/msg/WrenchStamped', wrench),
        ('/impedance/pose', 'geometry_msgs/msg/PoseStamped', pose),
        ('/diagnostics', 'diagnostic_msgs/msg/DiagnosticArray', diagnostics),
        ('/parameter_events', 'rcl_interfaces/msg/ParameterEvent', event),
        ('/rosout', 'rcl_interfaces/msg/Log', log),
    ]


@pytest.fixture(scope='module')
def bag(tmp_path_factory):
    path = tmp_path_factory.mktemp('bags') / 'compat_run'
    with Rosbag2McapWriter(path, chunk_size=4096) as w:
        channels = [(w.add_topic(topic, type_name, {'depth': 100}), make)
                    for topic, type_name, make in _messages()]
        w.add_run_info(experiment='{name: step, kind: torque_step, controller: pd_adrc}',
                       run_parameters='hardware: {ros__parameters: {cycle_time: 0.001}}',
                       git_revision='0123abc')
        for k in range(N):
            for channel, make in channels:
                w.write(channel, serialize_message(make(k)), 10**9 + k * 1_000_000, k * 1_000_000)
    return path


def test_metadata_yaml_has_every_rosbag2_version_9_field(bag):
    info = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert info['version'] == 9 and info['storage_identifier'] == 'mcap'
    assert info['ros_distro'] == 'jazzy'
    assert info['message_count'] == 7 * N
    assert info['starting_time'] == {'nanoseconds_since_epoch': 10**9}
    assert info['duration'] == {'nanoseconds': (N - 1) * 1_000_000}
    assert info['relative_file_paths'] == ['compat_run_0.mcap']
    assert info['files'] == [{'path': 'compat_run_0.mcap',
                              'starting_time': {'nanoseconds_since_epoch': 10**9},
                              'duration': {'nanoseconds': (N - 1) * 1_000_000},
                              'message_count': 7 * N}]
    assert (info['compression_format'], info['compression_mode']) == ('', '')
    assert info['custom_data'] == {'experiment.name': 'step', 'experiment.kind': 'torque_step',
                                   'experiment.controller': 'pd_adrc', 'git_revision': '0123abc'}
    topics = {t['topic_metadata']['name']: t for t in info['topics_with_message_count']}
    js = topics['/joint_states']
    assert js['message_count'] == N
    meta = js['topic_metadata']
    assert meta['type'] == 'sensor_msgs/msg/JointState' and meta['serialization_format'] == 'cdr'
    assert meta['type_description_hash'] == (
        'RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e')
    qos = meta['offered_qos_profiles'][0]
    assert (qos['history'], qos['depth'], qos['reliability'], qos['durability']) == (
        'keep_last', 100, 'reliable', 'volatile')


def test_mcap_file_has_ros2_profile_schemas_channels_statistics_and_rosbag2_record(bag):
    with (bag / 'compat_run_0.mcap').open('rb') as f:
        reader = make_reader(f)
        header = reader.get_header()
        summary = reader.get_summary()
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
    assert header.profile == 'ros2'
    assert summary.statistics.message_count == 7 * N
    assert summary.statistics.chunk_count == len(summary.chunk_indexes) > 1
    assert all(ci.message_index_offsets for ci in summary.chunk_indexes)
    schemas = {s.name: s for s in summary.schemas.values()}
    assert set(schemas) == {t for _, t, _ in _messages()}
    js = schemas['sensor_msgs/msg/JointState']
    assert js.encoding == 'ros2msg'
    text = js.data.decode()
    assert text.startswith((SHARE / 'sensor_msgs/msg/JointState.msg').read_text())
    assert text.count(DELIMITER) == 2
    assert '\n' + DELIMITER + 'MSG: std_msgs/Header\n' in text
    assert '\n' + DELIMITER + 'MSG: builtin_interfaces/Time\n' in text
    for channel in summary.channels.values():
        assert channel.message_encoding == 'cdr'
        type_name = summary.schemas[channel.schema_id].name
        assert channel.metadata['topic_type_hash'] == type_hash(type_name)
        assert yaml.safe_load(channel.metadata['offered_qos_profiles'])[0]['depth'] == 100
    stored = yaml.safe_load(metadata['rosbag2']['serialized_metadata'])
    assert stored['message_count'] == 7 * N and stored['version'] == 9
    assert metadata['ecat_arm.run']['git_revision'] == '0123abc'


def test_type_hashes_and_definitions_come_from_the_interface_files():
    desc = json.loads((SHARE / 'geometry_msgs/msg/WrenchStamped.json').read_text())
    assert type_hash('geometry_msgs/msg/WrenchStamped') == desc['type_hashes'][0]['hash_string']
    text = message_definition('geometry_msgs/msg/WrenchStamped')
    # each dependency once, depth first in sorted order, as rosbag2's definition source does
    order = [line[5:] for line in text.splitlines() if line.startswith('MSG: ')]
    assert order == ['geometry_msgs/Wrench', 'geometry_msgs/Vector3', 'std_msgs/Header',
                     'builtin_interfaces/Time']
    with pytest.raises(ValueError, match='not of the form pkg/msg/Type'):
        type_hash('sensor_msgs/JointState')
    with pytest.raises(ValueError, match='no interface file'):
        message_definition('sensor_msgs/msg/NoSuchType')


def test_rosbags_and_mcap_ros2_read_identical_counts_types_and_content(bag):
    store = get_typestore(Stores.ROS2_JAZZY)
    via_rosbags: dict[str, list] = {}
    with Reader(bag) as rb:
        assert rb.message_count == 7 * N
        types = {c.topic: c.msgtype for c in rb.connections}
        for conn, _, raw in rb.messages():
            via_rosbags.setdefault(conn.topic, []).append(store.deserialize_cdr(raw, conn.msgtype))
    reader = BagReader(bag)
    via_mcap: dict[str, list] = {}
    for m in reader.messages(raw=False):
        via_mcap.setdefault(m.topic, []).append(m.data)
    assert types == {t: i.type for t, i in reader.topics.items()}
    assert {t: len(v) for t, v in via_rosbags.items()} == {t: len(v) for t, v in via_mcap.items()}
    assert all(len(v) == N for v in via_mcap.values())
    k = 7
    a, b = via_rosbags['/joint_states'][k], via_mcap['/joint_states'][k]
    assert list(a.name) == list(b.name) == ['joint4', 'joint6']
    np.testing.assert_array_equal(a.position, b.position)
    np.testing.assert_array_equal(a.effort, [12.0, -1.0])
    np.testing.assert_array_equal(b.effort, [12.0, -1.0])
    assert len(via_rosbags['/joint_states'][9].velocity) == 0  # trimmed JointState still reads
    for topic in via_mcap:
        for x, y in zip(via_rosbags[topic], via_mcap[topic]):
            stamp_a = getattr(x, 'header', x).stamp if topic not in ('/clock',) else x.clock
            stamp_b = getattr(y, 'header', y).stamp if topic not in ('/clock',) else y.clock
            assert (stamp_a.sec, stamp_a.nanosec) == (stamp_b.sec, stamp_b.nanosec)
    assert via_rosbags['/ft_sensor/wrench'][k].wrench.force.z == pytest.approx(-19.93)
    assert via_mcap['/ft_sensor/wrench'][k].wrench.force.z == pytest.approx(-19.93)
    assert via_rosbags['/diagnostics'][k].status[0].values[0].value == str(0x27 + k)
    assert via_mcap['/diagnostics'][k].status[0].values[0].value == str(0x27 + k)
    assert via_rosbags['/parameter_events'][k].changed_parameters[0].value.double_value == 407.0
    assert via_mcap['/parameter_events'][k].changed_parameters[0].value.double_value == 407.0
    assert via_rosbags['/rosout'][k].msg == via_mcap['/rosout'][k].msg == 'cycle 7'


def test_mcap_ros2_decoder_accepts_every_schema_the_writer_stores(bag):
    factory = DecoderFactory()
    with (bag / 'compat_run_0.mcap').open('rb') as f:
        summary = make_reader(f).get_summary()
    for channel in summary.channels.values():
        assert factory.decoder_for('cdr', summary.schemas[channel.schema_id]) is not None


def test_writer_refuses_bad_input(tmp_path):
    (tmp_path / 'full').mkdir()
    (tmp_path / 'full' / 'x').write_text('x')
    with pytest.raises(ValueError, match='already exists and is not empty'):
        Rosbag2McapWriter(tmp_path / 'full')
    with Rosbag2McapWriter(tmp_path / 'ok') as w:
        with pytest.raises(ValueError, match='absolute name'):
            w.add_topic('joint_states', 'sensor_msgs/msg/JointState')
        ch = w.add_topic('/a', 'sensor_msgs/msg/JointState')
        with pytest.raises(ValueError, match='already in the bag'):
            w.add_topic('/a', 'sensor_msgs/msg/JointState')
        with pytest.raises(ValueError, match='QoS reliability'):
            w.add_topic('/b', 'sensor_msgs/msg/JointState', {'reliability': 'sometimes'})
        with pytest.raises(ValueError, match='no topic registered'):
            w.write(ch + 10, b'', 0, 0)
        with pytest.raises(ValueError, match='not a serialized sensor_msgs/msg/JointState'):
            w.write(ch, b'\x00\x01\x00\x00', 0, 0)
        with pytest.raises(ValueError, match='experiment is not valid YAML'):
            w.add_run_info(experiment='{name: [')
    with pytest.raises(ValueError, match='is closed'):
        w.write(ch, b'', 0, 0)
