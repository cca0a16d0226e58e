"""``ecat-arm replay``: the recorded bytes again, paced by log time / rate, with /clock."""
from __future__ import annotations

import subprocess
import sys
import time

import pytest
from rclpy.serialization import serialize_message
from synthetic_bags import joint_state

from ecat_arm.bag import BagReader, Rosbag2McapWriter
from ecat_arm.cli import main

N = 200
SPAN_S = 1.0  # bag time from first to last message


@pytest.fixture
def bag(tmp_path):
    from geometry_msgs.msg import WrenchStamped
    path = tmp_path / 'to_replay'
    with Rosbag2McapWriter(path) as w:
        js = w.add_topic('/joint_states', 'sensor_msgs/msg/JointState',
                         {'depth': 100, 'reliability': 'reliable'})
        ft = w.add_topic('/ft_sensor/wrench', 'geometry_msgs/msg/WrenchStamped')
        for k in range(N):
            log = 5 * 10**9 + int(k * SPAN_S / (N - 1) * 1e9)
            w.write(js, serialize_message(joint_state(log, ['joint4'], [k], [], [k * 0.5])),
                    log, log)
            if k % 2 == 0:
                m = WrenchStamped()
                m.wrench.force.z = -float(k)
                w.write(ft, serialize_message(m), log, log)
    return path


@pytest.mark.ros
def test_replay_republishes_the_recorded_bytes_paced_by_rate_with_clock(
        bag, ros_env, rclpy_context, processes):
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState

    node = rclpy.create_node('listener', context=rclpy_context)
    got: dict[str, list] = {'/joint_states': [], '/clock': []}
    # The replay's own publication times (the source timestamp DDS carries), not when this
    # process got round to taking each message: a pause of the test process (its garbage
    # collector, a loaded machine) must not count as the replay's pacing.
    node.create_subscription(
        JointState, '/joint_states',
        lambda b, info: got['/joint_states'].append((info['source_timestamp'] * 1e-9, b)),
        QoSProfile(depth=1000), raw=True)
    node.create_subscription(Clock, '/clock', lambda m: got['/clock'].append(m), 100)
    executor = SingleThreadedExecutor(context=rclpy_context)
    executor.add_node(node)
    proc = subprocess.Popen([sys.executable, '-m', 'ecat_arm.cli', 'replay', str(bag),
                             '--rate', '2', '--wait', '20', '--topics', '/joint_states'],
                            env=ros_env, stderr=subprocess.PIPE, start_new_session=True)
    processes.append(proc)
    deadline = time.monotonic() + 40
    while proc.poll() is None and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.01)
    _, _, recorded = BagReader(bag).raw('/joint_states')
    # The last messages may still be on their way: drain until they are all in (or fail).
    end = time.monotonic() + 10.0
    while len(got['/joint_states']) < len(recorded) and time.monotonic() < end:
        executor.spin_once(timeout_sec=0.01)
    executor.shutdown()
    node.destroy_node()
    assert proc.returncode == 0, proc.stderr.read().decode()
    assert [b for _, b in got['/joint_states']] == recorded
    arrival = [t for t, _ in got['/joint_states']]
    # Published on its own schedule at rate 2: never ahead of it (a loaded machine only delays
    # the last message), and not at rate 1 (a span of SPAN_S).
    assert SPAN_S / 2 - 0.05 <= arrival[-1] - arrival[0] <= SPAN_S / 2 + 0.3
    clock_ns = [m.clock.sec * 10**9 + m.clock.nanosec for m in got['/clock']]
    assert clock_ns == sorted(clock_ns) and len(clock_ns) >= 90  # 100 Hz of 1 s of bag time
    assert clock_ns[0] == 5 * 10**9 and clock_ns[-1] <= 5 * 10**9 + int(SPAN_S * 1e9)


@pytest.mark.parametrize('argv, message', [
    (['--topics', '/nope'], 'no topic /nope in the bag'),
    (['--rate', '0'], '--rate must be positive'),
])
def test_replay_bad_arguments_exit_2(bag, argv, message, capsys):
    assert main(['replay', str(bag), *argv]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count('\n') == 1


def test_replay_of_a_missing_bag_exits_2(tmp_path, capsys):
    assert main(['replay', str(tmp_path / 'nope')]) == 2
    assert 'no such file or directory' in capsys.readouterr().err
