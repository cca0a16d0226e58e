"""Recorder faults. SIGKILL mid-run leaves every message up to the last flush readable:
tests/bag/test_recorder_process.py and tests/bag/test_reader.py. Here: a full disk under a
running recorder process (a file-size limit: writes past it fail) stops the recording with an
error and exit code 1, the bag written so far
stays readable and holds a gap-free prefix of what was published; and a recorder stopped with
SIGINT finalises its bag (metadata.yaml, summary) also when a listed topic never got a message.
"""
from __future__ import annotations

import resource
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import rclpy
import yaml
from rclpy.duration import Duration
from rclpy.executors import SingleThreadedExecutor
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from ecat_arm.bag.reader import BagReader
from ecat_arm.topics import RECORDER_PROGRESS

pytestmark = pytest.mark.ros


ROOM = 200_000  # bytes the bag file may grow to before writes fail like a full disk


def _limited_file_size() -> None:
    """In the recorder process (and its writer child): files stop at ROOM bytes, and a write
    beyond fails (EFBIG) instead of killing the process (SIGXFSZ ignored)."""
    resource.setrlimit(resource.RLIMIT_FSIZE, (ROOM, ROOM))
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)


def _wait_for_progress(context, proc: subprocess.Popen, timeout: float = 60.0) -> None:
    """Until the recorder's first /recorder/progress: it reports only once every subscription
    has matched every publisher the graph knows on its topic, so nothing sent from now on is
    missed for want of a match."""
    probe = rclpy.create_node('progress_probe', context=context)
    got: list[Clock] = []
    probe.create_subscription(Clock, RECORDER_PROGRESS, got.append, 10)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(probe)
    deadline = time.monotonic() + timeout
    try:
        while not got:
            assert proc.poll() is None, 'the recorder exited'
            assert time.monotonic() < deadline, 'the recorder did not report its progress'
            executor.spin_once(timeout_sec=0.05)
    finally:
        executor.shutdown()
        probe.destroy_node()


def test_a_full_disk_stops_the_recorder_with_exit_1_and_a_readable_prefix(
        rclpy_context, tmp_path, ros_env, processes) -> None:
    bag = tmp_path / 'full'
    params = tmp_path / 'recorder.yaml'
    params.write_text(yaml.safe_dump({'recorder': {'ros__parameters': {
        'bag_dir': str(bag), 'topics': ['/joint_states'], 'flush_period': 0.05}}}))
    env = dict(ros_env, ROS_LOG_DIR=str(tmp_path / 'log'))
    proc = subprocess.Popen([sys.executable, '-m', 'ecat_arm.nodes.recorder', '--ros-args',
                             '--params-file', str(params)], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, start_new_session=True,
                            preexec_fn=_limited_file_size)
    processes.append(proc)
    probe = rclpy.create_node('probe', context=rclpy_context)
    pub = probe.create_publisher(JointState, '/joint_states', 1000)
    deadline = time.monotonic() + 60
    while pub.get_subscription_count() < 1:
        assert time.monotonic() < deadline, 'the recorder did not subscribe'
        time.sleep(0.01)
    _wait_for_progress(rclpy_context, proc)
    sent = 0
    names = [f'joint{i}' for i in range(1, 8)]
    deadline = time.monotonic() + 120
    while proc.poll() is None:
        assert time.monotonic() < deadline, 'the recorder did not stop on the full disk'
        msg = JointState(name=names, position=[0.0] * 7, velocity=[0.0] * 7,
                         effort=[float(sent)] + [0.0] * 6)
        msg.header.stamp.sec, msg.header.stamp.nanosec = 1, sent
        pub.publish(msg)
        sent += 1
        if sent % 100 == 0:
            # Flow control, not pacing: the queue (1000) never overwrites a message the
            # recorder has not acknowledged, however slow the machine.
            pub.wait_for_all_acked(Duration(seconds=1.0))
    out = proc.stdout.read()
    probe.destroy_node()
    assert proc.returncode == 1, out
    assert 'Traceback' not in out and 'File too large' in out
    reader = BagReader(bag)
    count = reader.topics['/joint_states'].count
    assert 100 < count < sent
    np.testing.assert_array_equal(reader.series('/joint_states')['effort'][:, 0],
                                  np.arange(count))


def test_sigint_finalises_the_bag_also_when_a_listed_topic_got_no_message(
        rclpy_context, tmp_path, ros_env, processes) -> None:
    params = tmp_path / 'recorder.yaml'
    params.write_text(yaml.safe_dump({'recorder': {'ros__parameters': {
        'bag_dir': str(tmp_path / 'bag'), 'topics': ['/joint_states', '/never_published'
                                                     ':sensor_msgs/msg/JointState']}}}))
    proc = subprocess.Popen([sys.executable, '-m', 'ecat_arm.nodes.recorder', '--ros-args',
                             '--params-file', str(params)], env=ros_env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            start_new_session=True)
    processes.append(proc)
    _wait_for_progress(rclpy_context, proc)  # recording: subscribed, spinning
    proc.send_signal(signal.SIGINT)
    out, _ = proc.communicate(timeout=60)
    assert 'Traceback' not in out
    assert proc.returncode == 0
    assert (tmp_path / 'bag' / 'metadata.yaml').exists()
    assert set(BagReader(tmp_path / 'bag').topics) == {'/joint_states', '/never_published'}
