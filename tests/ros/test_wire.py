"""``hardware.bus: wire``: the hardware is a real EtherCAT master (SOEM through pysoem) of the
emulated segment on a veth pair, and a lock-step run gives the same joint data as the in-memory
bus, in a steady run and with frames lost and a drive dropping off the bus (docs/design.md §11)."""
from __future__ import annotations

import pytest

from conftest import messages_by_stamp, run_experiment
from ecat_arm.bag.reader import BagReader

pytestmark = [pytest.mark.ros, pytest.mark.slow]
JOINT_TOPICS = ['/joint_states', '/motor_states', '/hardware/true_friction', '/ft_sensor/wrench',
                '/joint4/motor_torque_command']


def _compare(memory: BagReader, wire: BagReader, cycles: int) -> None:
    for topic in JOINT_TOPICS:
        a, b = messages_by_stamp(memory, topic), messages_by_stamp(wire, topic)
        assert len(a) == len(b) == cycles, topic
        assert a == b, f'{topic}: first difference at cycle ' + str(
            next(i for i, (x, y) in enumerate(zip(a, b)) if x != y))


def _drives(reader: BagReader) -> dict[str, dict[str, str]]:
    """The last /diagnostics message's drive entries: {name: {key: value}}."""
    _log, _publish, data = reader.raw('/diagnostics')
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.serialization import deserialize_message
    last = deserialize_message(data[-1], DiagnosticArray)
    return {status.hardware_id: {kv.key: kv.value for kv in status.values}
            for status in last.status}


def test_wire_torque_step_gives_the_memory_bus_joint_data(ros_env, tmp_path) -> None:
    common = ['torque_step_rigid', '--inprocess', '--duration', '2.2']
    run_experiment([*common, '--bag', 'bags/memory'], ros_env, tmp_path)
    run_experiment([*common, '--bag', 'bags/wire', '--set', 'hardware.bus=wire'], ros_env, tmp_path)
    memory = BagReader(tmp_path / 'bags' / 'memory')
    wire = BagReader(tmp_path / 'bags' / 'wire')
    assert wire.run_info().run_parameters['hardware']['ros__parameters']['bus'] == 'wire'
    _compare(memory, wire, 2201)
    # The steps really acted: joint 4's sensed torque held the high level, the low, the high.
    tau = wire.series('/joint_states')['effort'][:, 3]
    assert abs(tau[500:900] - 25.0).max() < 0.5
    assert abs(tau[1500:1900] - 5.0).max() < 0.5
    assert abs(tau[2100:2200] - 25.0).max() < 1.5
    drives = _drives(wire)
    assert drives['joint4']['state'] == 'Operation enabled'
    assert drives['joint4']['al_state'] == 'OP'
    assert drives['joint4']['working_counter'] == '3'


def test_wire_frame_loss_and_dropout_give_the_memory_bus_joint_data(ros_env, tmp_path) -> None:
    faults = ['--set', 'hardware.fault.frame_loss=0.01', '--set',
              'hardware.fault.dropout_joint=joint4', '--set', 'hardware.fault.dropout_time=0.6']
    common = ['torque_step_rigid', '--inprocess', '--duration', '0.8', *faults]
    run_experiment([*common, '--bag', 'bags/memory'], ros_env, tmp_path)
    run_experiment([*common, '--bag', 'bags/wire', '--set', 'hardware.bus=wire', '--set',
          'hardware.wire.frame_timeout=0.001'], ros_env, tmp_path)
    memory = BagReader(tmp_path / 'bags' / 'memory')
    wire = BagReader(tmp_path / 'bags' / 'wire')
    _compare(memory, wire, 801)
    drives = _drives(wire)
    # The master saw the frames it lost and the drive that left the bus.
    assert int(drives['joint4']['lost_frames']) > 0
    assert drives['joint4']['on_bus'] == 'False'
    assert drives['joint1']['state'] != 'Operation enabled'
