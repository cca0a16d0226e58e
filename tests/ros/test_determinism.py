"""One seed, one bag: lock-step graph runs of the same experiment and seed record the same
bytes on every data topic — composed twice, and composed against one process per node
(README: "two runs with the same seed give bit-identical data"). /diagnostics included: its CDR
is written with zero padding (rclpy's serializer leaves the padding uninitialised, so equal
diagnostics came out as different bytes run to run)."""
from __future__ import annotations

from pathlib import Path

import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.serialization import deserialize_message
from rosbags.typesys import Stores, get_typestore

from conftest import run_experiment
from ecat_arm.bag.reader import BagReader
from ecat_arm.nodes.hardware_cycle import HardwareCycle, diagnostics_message
from ecat_arm.runtime.launcher import plan_run
from ecat_arm.topics import DIAGNOSTICS, MIDDLEWARE_TOPICS

DIAGNOSTIC_ARRAY = 'diagnostic_msgs/msg/DiagnosticArray'


# -- /diagnostics: canonical CDR ------------------------------------------------------------

def _canonical(data: bytes) -> bytes:
    """The same message re-encoded by an independent CDR implementation (rosbags), which
    writes every alignment byte as zero, then zero-padded to a multiple of 4 bytes as Fast DDS
    delivers a payload to another process."""
    store = get_typestore(Stores.ROS2_JAZZY)
    cdr = bytes(store.serialize_cdr(store.deserialize_cdr(data, DIAGNOSTIC_ARRAY),
                                    DIAGNOSTIC_ARRAY))
    return cdr + bytes(-len(cdr) % 4)


def test_diagnostics_are_canonical_cdr_with_every_field() -> None:
    drives = [{'name': 'joint1', 'state': 'Operation enabled', 'statusword': '0x1237'},
              {'name': 'joint2', 'state': 'Fault', 'fault': 'over-current (0x2310)',
               'lost_frames': 3},
              {'name': 'joint3', 'state': 'Quick stop active', 'cause': 'quick stop: joint2'}]
    bus = {'mode': 'lock-step', 'cycle': 1234, 'lockstep_timeouts': 0}
    data = diagnostics_message(1_234_000_000, drives, bus)
    assert data == _canonical(data)  # zero padding, no stray bytes after the message
    assert len(data) % 4 == 0 and data[-4:] != bytes(4)  # the message ends where it must
    msg = deserialize_message(data, DiagnosticArray)
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec, msg.header.frame_id) == (
        1, 234_000_000, '')
    got = [(s.level, s.name, s.message, s.hardware_id, [(v.key, v.value) for v in s.values])
           for s in msg.status]
    assert got == [
        (DiagnosticStatus.OK, 'hardware: drive joint1', 'Operation enabled', 'joint1',
         [('name', 'joint1'), ('state', 'Operation enabled'), ('statusword', '0x1237')]),
        (DiagnosticStatus.ERROR, 'hardware: drive joint2', 'over-current (0x2310)', 'joint2',
         [('name', 'joint2'), ('state', 'Fault'), ('fault', 'over-current (0x2310)'),
          ('lost_frames', '3')]),
        (DiagnosticStatus.ERROR, 'hardware: drive joint3', 'quick stop: joint2', 'joint3',
         [('name', 'joint3'), ('state', 'Quick stop active'), ('cause', 'quick stop: joint2')]),
        (DiagnosticStatus.OK, 'hardware: bus', 'lock-step', 'ethercat',
         [('mode', 'lock-step'), ('cycle', '1234'), ('lockstep_timeouts', '0')])]


def test_the_cached_drive_statuses_give_the_same_bytes_as_encoding_everything() -> None:
    from ecat_arm.nodes.hardware_cycle import DiagnosticsEncoder
    encoder = DiagnosticsEncoder()
    drives = [{'name': 'joint1', 'state': 'Operation enabled'}, {'name': 'joint2', 'state': 'x'}]
    for t_ns, bus in ((0, {'mode': 'real-time', 'cycle': 0}),
                      (100_000_000, {'mode': 'real-time', 'cycle': 100, 'missed_commands': 7})):
        assert encoder.encode(t_ns, drives, bus) == diagnostics_message(t_ns, drives, bus)
    changed = [{'name': 'joint1', 'state': 'Fault', 'fault': 'over-current'}]  # a new object
    bus = {'mode': 'real-time', 'cycle': 200}
    assert encoder.encode(200_000_000, changed, bus) == diagnostics_message(200_000_000,
                                                                          changed, bus)


def test_the_hardwares_diagnostics_are_canonical_cdr(tmp_path) -> None:
    """Of the real plant (7 drives, every key of docs/design.md §2.2), first cycle."""
    plan = plan_run('polishing', bag=str(tmp_path / 'unused'))
    cycle = HardwareCycle(plan.params['hardware'], 'lock-step')
    try:
        messages = dict(cycle.messages())
    finally:
        cycle.close()
    data = messages[DIAGNOSTICS]
    assert data == _canonical(data)
    msg = deserialize_message(data, DiagnosticArray)
    assert [s.hardware_id for s in msg.status] == [f'joint{i}' for i in range(1, 8)] + [
        'ethercat']


# -- graph runs -----------------------------------------------------------------------------

def _payloads(bag: Path) -> dict[str, list[tuple[int, bytes]]]:
    """Every data topic's (stamp, bytes), in stamp order (topics the recorder listed but
    nobody published left out); the middleware's topics left out too: /rosout and
    /parameter_events carry what happened on the wall clock (start-up and shutdown lines,
    parameter declarations) and exist in graph runs only."""
    reader = BagReader(bag)
    assert reader.complete
    out = {}
    for topic, info in reader.topics.items():
        if topic not in MIDDLEWARE_TOPICS and info.count:
            _log, stamps, data = reader.raw(topic)
            out[topic] = sorted(zip(stamps.tolist(), data))
    return out


def _first_difference(a: list[tuple[int, bytes]], b: list[tuple[int, bytes]]) -> str:
    for i, (x, y) in enumerate(zip(a, b)):
        if x != y:
            return f'message {i} (stamp {x[0]} / {y[0]})'
    return f'lengths {len(a)} / {len(b)}'


@pytest.mark.ros
@pytest.mark.slow
def test_one_seed_gives_the_same_bytes_composed_twice_and_one_process_per_node(
        ros_env, tmp_path) -> None:
    # Polishing: three servos and the impedance node, whose answers reach the hardware in
    # any order; the generous lockstep_timeout keeps a loaded machine from losing a frame.
    common = ['polishing', '--duration', '0.4', '--seed', '7',
              '--set', 'hardware.lockstep_timeout=30']
    run_experiment([*common, '--bag', 'bags/a'], ros_env, tmp_path)
    run_experiment([*common, '--bag', 'bags/b'], ros_env, tmp_path)
    run_experiment([*common, '--bag', 'bags/p', '--processes'], ros_env, tmp_path)
    a, b, p = (_payloads(tmp_path / 'bags' / name) for name in ('a', 'b', 'p'))
    cycles = 401
    per_cycle = ['/clock', '/joint_states', '/motor_states', '/ft_sensor/wrench',
                 '/hardware/true_friction', '/joint2/motor_torque_command',
                 '/joint4/motor_torque_command', '/joint6/motor_torque_command',
                 '/desired_joint_torques', '/impedance/pose', '/impedance/reference_pose']
    assert set(a) == set(per_cycle) | {DIAGNOSTICS}
    for topic in per_cycle:
        assert len(a[topic]) == cycles, topic
    assert len(a[DIAGNOSTICS]) >= 4  # every 0.1 s and on drive state changes
    for name, other in (('composed again', b), ('one process per node', p)):
        assert set(other) == set(a), name
        for topic in a:
            assert other[topic] == a[topic], (
                f'{name}: {topic} differs at {_first_difference(a[topic], other[topic])}')
    # The comparison can fail: another seed (other sensor noise) gives other bytes.
    run_experiment([*common[:3], '--seed', '8', '--bag', 'bags/seed8', '--inprocess'], ros_env,
                   tmp_path)
    other_seed = _payloads(tmp_path / 'bags' / 'seed8')
    assert other_seed['/joint_states'][0][0] == a['/joint_states'][0][0]
    assert other_seed['/joint_states'] != a['/joint_states']
    assert other_seed['/joint4/motor_torque_command'] != a['/joint4/motor_torque_command']
