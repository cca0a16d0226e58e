"""Recorder faults. SIGKILL mid-run leaves every message up to the last flush readable:
tests/bag/test_recorder_process.py and tests/bag/test_reader.py. Here: a full disk under a
running recorder node stops the recording with an error and exit code 1, the bag written so far
stays readable and holds a gap-free prefix of what was published; and a recorder stopped with
SIGINT finalises its bag (metadata.yaml, summary) also when a listed topic never got a message.
"""
from __future__ import annotations

import errno
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import rclpy
import yaml
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState

from ecat_arm.bag import writer as writer_module
from ecat_arm.bag.reader import BagReader
from ecat_arm.lean_executor import LeanExecutor
from ecat_arm.recorder_node import RecorderNode

pytestmark = pytest.mark.ros


class _FullDisk:
    """A file that takes ``room`` bytes and then fails like a full disk."""

    def __init__(self, path, room: int) -> None:
        self._file = path.open('xb')
        self._room = room

    def write(self, data) -> int:
        if len(data) > self._room:
            self._file.write(bytes(data[:self._room]))
            self._room = 0
            raise OSError(errno.ENOSPC, 'No space left on device')
        self._room -= len(data)
        return self._file.write(data)

    def tell(self) -> int:
        return self._file.tell()

    def flush(self) -> None:
        self._file.flush()

    def close(self) -> None:
        self._file.close()


def test_disk_full_stops_the_recorder_node_with_exit_1_and_a_readable_prefix(
        rclpy_context, tmp_path, monkeypatch) -> None:
    monkeypatch.setattr(writer_module, '_open_output', lambda path: _FullDisk(path, 200_000))
    recorder = RecorderNode(context=rclpy_context, parameter_overrides=[
        Parameter('bag_dir', value=str(tmp_path / 'full')),
        Parameter('topics', value=['/joint_states']),
        Parameter('flush_period', value=0.05)])
    probe = rclpy.create_node('probe', context=rclpy_context)
    pub = probe.create_publisher(JointState, '/joint_states', 1000)
    executor = LeanExecutor(context=rclpy_context)
    executor.add_node(recorder)
    executor.add_node(probe)
    deadline = time.monotonic() + 20
    while pub.get_subscription_count() < 1:
        assert time.monotonic() < deadline
        executor.spin_once(timeout_sec=0.01)
    sent = 0
    names = [f'joint{i}' for i in range(1, 8)]
    while not recorder.finished.done():
        assert time.monotonic() < deadline, 'the recorder did not stop on the full disk'
        msg = JointState(name=names, position=[0.0] * 7, velocity=[0.0] * 7,
                         effort=[float(sent)] + [0.0] * 6)
        msg.header.stamp.sec, msg.header.stamp.nanosec = 1, sent
        pub.publish(msg)
        sent += 1
        executor.spin_once(timeout_sec=0.001)
        time.sleep(0.001)  # a 1 kHz stream: the writer flushes a chunk every flush period
    assert recorder.finished.result() == 1
    recorder.close()  # no exception: the error was reported once, the file is left as it is
    executor.shutdown()
    recorder.destroy_node()
    probe.destroy_node()
    reader = BagReader(tmp_path / 'full')
    count = reader.topics['/joint_states'].count
    assert 100 < count < sent
    np.testing.assert_array_equal(reader.series('/joint_states')['effort'][:, 0],
                                  np.arange(count))


def test_sigint_finalises_the_bag_also_when_a_listed_topic_got_no_message(
        tmp_path, ros_env, processes) -> None:
    params = tmp_path / 'recorder.yaml'
    params.write_text(yaml.safe_dump({'recorder': {'ros__parameters': {
        'bag_dir': str(tmp_path / 'bag'), 'topics': ['/joint_states', '/never_published'
                                                     ':sensor_msgs/msg/JointState']}}}))
    proc = subprocess.Popen([sys.executable, '-m', 'ecat_arm.recorder_node', '--ros-args',
                             '--params-file', str(params)], env=ros_env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            start_new_session=True)
    processes.append(proc)
    deadline = time.monotonic() + 30
    while not list((tmp_path / 'bag').glob('*.mcap')):
        assert time.monotonic() < deadline, 'the recorder did not start'
        time.sleep(0.1)
    time.sleep(1.0)
    proc.send_signal(signal.SIGINT)
    out, _ = proc.communicate(timeout=30)
    assert 'Traceback' not in out
    assert proc.returncode == 0
    assert (tmp_path / 'bag' / 'metadata.yaml').exists()
    assert set(BagReader(tmp_path / 'bag').topics) == {'/joint_states', '/never_published'}
