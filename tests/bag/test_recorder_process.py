"""The recorder as its own process: SIGKILL of the recorder and its writer process together
leaves a bag readable up to the last flush (by BagReader and ecat-arm report); SIGKILL of the
recorder alone leaves a complete bag (its writer process finalises what it was handed);
SIGINT leaves a complete bag."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import yaml

from conftest import descendants

pytestmark = pytest.mark.ros

FLUSH_PERIOD = 0.2
EXPERIMENT = {'name': 'torque_step_rigid', 'kind': 'torque_step', 'joint': 'joint4',
              'controller': 'pd_adrc', 'static_friction': 22.0}
TOPICS = ['/desired_joint_torques', '/joint_states']


def _start_recorder(tmp_path, ros_env, processes, name):
    params = tmp_path / f'{name}.yaml'
    params.write_text(yaml.safe_dump({'recorder': {'ros__parameters': {
        'bag_dir': str(tmp_path / name), 'topics': TOPICS, 'flush_period': FLUSH_PERIOD,
        'experiment': yaml.safe_dump(EXPERIMENT), 'git_revision': 'abc123'}}}))
    proc = subprocess.Popen([sys.executable, '-m', 'ecat_arm.nodes.recorder', '--ros-args',
                             '--params-file', str(params)], env=ros_env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            start_new_session=True)
    processes.append(proc)
    return proc, tmp_path / name


def _publish_steps(context, n):
    """n cycles of a 5 <-> 25 Nm square wave (period 0.4 s of stamps) and a first-order
    response on joint4; returns the publishers' node (to destroy) and the count sent."""
    import rclpy
    from rclpy.qos import QoSProfile
    from sensor_msgs.msg import JointState

    node = rclpy.create_node('steps', context=context)
    qos = QoSProfile(depth=1000)
    pubs = [node.create_publisher(JointState, t, qos) for t in TOPICS]
    deadline = time.monotonic() + 30
    while not all(p.get_subscription_count() for p in pubs):
        assert time.monotonic() < deadline, 'recorder did not subscribe'
        time.sleep(0.05)
    time.sleep(0.3)
    names = [f'joint{i}' for i in range(1, 8)]
    y = 5.0
    for k in range(n):
        t_ns = 10**9 + k * 1_000_000
        r = 5.0 if (k % 400) < 200 else 25.0
        y += (r - y) * (1 - np.exp(-1e-3 / 0.02))
        ref = JointState(name=names, effort=[0.0, 0.0, 0.0, r, 0.0, 0.0, 0.0])
        js = JointState(name=names, position=[0.0] * 7, velocity=[0.0] * 7,
                        effort=[0.0, 0.0, 0.0, y, 0.0, 0.0, 0.0])
        for msg, pub in zip((ref, js), pubs):
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(t_ns, 10**9)
            pub.publish(msg)
        if k % 5 == 4:
            time.sleep(0.002)
    return node


def _wait_written(bag, n):
    """Until the bag file on disk holds ``n`` messages of every topic (the recorder took them
    all and a flush wrote them out), or fail after a generous timeout."""
    from ecat_arm.bag import BagReader

    deadline = time.monotonic() + 30
    counts: dict[str, int] = {}
    while counts != {t: n for t in TOPICS}:
        assert time.monotonic() < deadline, f'not written in time: {counts}'
        time.sleep(0.05)
        try:
            counts = {t: i.count for t, i in BagReader(bag).topics.items()}
        except Exception:  # not created yet, or read in the middle of a record
            counts = {}


def test_sigkill_leaves_every_message_up_to_the_last_flush_readable(
        tmp_path, ros_env, rclpy_context, processes, capsys):
    from ecat_arm.bag import BagReader
    from ecat_arm.cli import main

    proc, bag = _start_recorder(tmp_path, ros_env, processes, 'killed')
    n = 1200
    node = _publish_steps(rclpy_context, n)
    _wait_written(bag, n)
    for pid in [*descendants(proc.pid), proc.pid]:  # its writer process (own session), then it
        os.kill(pid, signal.SIGKILL)
    proc.wait(timeout=10)
    node.destroy_node()
    assert not (bag / 'metadata.yaml').exists()
    reader = BagReader(bag)
    assert not reader.complete
    assert {t: i.count for t, i in reader.topics.items()} == {t: n for t in TOPICS}
    assert reader.run_info().git_revision == 'abc123'
    out = tmp_path / 'report'
    assert main(['report', str(bag), '--out', str(out)]) == 0
    assert 'was cut short' in capsys.readouterr().err
    step = json.loads((out / 'metrics.json').read_text())['runs'][0]['step']
    assert step['n_steps'] == 5
    assert step['rise_time_ms'] == pytest.approx(1e3 * 0.02 * np.log(9), abs=1.5)


def test_sigkill_of_the_recorder_alone_leaves_a_complete_bag(tmp_path, ros_env, rclpy_context,
                                                             processes):
    from ecat_arm.bag import BagReader

    proc, bag = _start_recorder(tmp_path, ros_env, processes, 'node_killed')
    n = 600
    node = _publish_steps(rclpy_context, n)
    _wait_written(bag, n)  # taken and handed over to the writer process
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=10)
    node.destroy_node()
    deadline = time.monotonic() + 20
    while not (bag / 'metadata.yaml').exists():
        assert time.monotonic() < deadline, 'the writer process did not finalise the bag'
        time.sleep(0.05)
    reader = BagReader(bag)
    assert reader.complete
    assert {t: i.count for t, i in reader.topics.items()} == {t: n for t in TOPICS}


def test_sigint_leaves_a_complete_bag(tmp_path, ros_env, rclpy_context, processes):
    from rosbags.rosbag2 import Reader

    from ecat_arm.bag import BagReader

    proc, bag = _start_recorder(tmp_path, ros_env, processes, 'stopped')
    n = 400
    node = _publish_steps(rclpy_context, n)
    _wait_written(bag, n)
    proc.send_signal(signal.SIGINT)
    assert proc.wait(timeout=20) == 0, proc.stdout.read().decode()
    node.destroy_node()
    reader = BagReader(bag)
    assert reader.complete
    with Reader(bag) as rb:
        assert {c.topic: c.msgcount for c in rb.connections} == {t: n for t in TOPICS}
        assert rb.message_count == 2 * n
