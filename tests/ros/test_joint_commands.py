"""ros2_control's topic bridge: the hardware in real time driven by a plain rclpy node that speaks
exactly the JointStateTopicSystem convention (one sensor_msgs/JointState command topic, effort
by name, reliable, depth 1), answering each /joint_states it hears.

The run (``external_controller``: hardware and recorder, real time) has joint 4 pressing the
tool on the rigid fixture, the other joints braked. While the node commands, the drive applies
exactly its effort (torque actual on /motor_states); a message naming an unknown joint is dropped
and counted; when the node goes silent the drive's command timeout stops it safely, as on the
per-joint path.
"""
from __future__ import annotations

import subprocess
import sys
import threading

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState

from ecat_arm.bag.reader import BagReader

pytestmark = [pytest.mark.ros, pytest.mark.slow]
ECAT_ARM = [sys.executable, '-m', 'ecat_arm.cli']
EFFORT = 12.5          # N m, joint 4's motor torque command
SILENT_AFTER = 1.5     # s of the run's time: the node stops commanding
BRAKED = '[joint1,joint2,joint3,joint5,joint6,joint7]'
COMMAND_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.VOLATILE)


class TopicController:
    """What JointStateTopicSystem does each update: read /joint_states, publish the commands on
    /joint_commands stamped with the state it read (its clock is the graph's)."""

    def __init__(self, context) -> None:
        import rclpy
        self.node = rclpy.create_node('topic_controller', context=context)
        self.pub = self.node.create_publisher(JointState, '/joint_commands', COMMAND_QOS)
        self.node.create_subscription(JointState, '/joint_states', self._on_state, 10)
        self.sent = 0
        self.bad_sent = False
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        while not self._stop.is_set():
            self.executor.spin_once(timeout_sec=0.05)

    def _on_state(self, state: JointState) -> None:
        t = state.header.stamp.sec + state.header.stamp.nanosec * 1e-9
        if t >= SILENT_AFTER:
            return
        if not self.bad_sent and t > 0.5:  # once: a joint the arm does not have
            self.bad_sent = True
            self.pub.publish(JointState(header=state.header, name=['joint9'], effort=[1.0]))
            return
        self.pub.publish(JointState(header=state.header, name=['joint4'], effort=[EFFORT]))
        self.sent += 1

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=10)
        self.executor.shutdown()
        self.node.destroy_node()


def _joint4(status_array: DiagnosticArray) -> dict[str, str] | None:
    for status in status_array.status:
        values = {kv.key: kv.value for kv in status.values}
        if values.get('name') == 'joint4':
            return values
    return None


def test_a_topic_controller_drives_the_real_time_arm(tmp_path, ros_env, rclpy_context,
                                                     processes):
    controller = TopicController(rclpy_context)
    bag = tmp_path / 'bag'
    try:
        # The hardware waits for the controller as for a node of its graph: up, and its
        # reader of /joint_states matched, before cycle 0.
        run = subprocess.Popen(
            [*ECAT_ARM, 'run', 'external_controller', '--duration', '3', '--bag', str(bag),
             '--set', 'hardware.environment.type=rigid', '--set',
             f'hardware.braked_joints={BRAKED}', '--set',
             'hardware.wait_for_nodes=[recorder,topic_controller]'],
            env=ros_env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
            start_new_session=True)
        processes.append(run)
        output, _ = run.communicate(timeout=300)
    finally:
        controller.close()
    assert run.returncode == 0, output
    assert controller.sent > 100 and controller.bad_sent

    reader = BagReader(bag)
    motors = reader.series('/motor_states')
    j = motors['names'].index('joint4')
    t, applied = motors['t'], motors['effort'][:, j]
    # While the commands flow the drive applies the commanded effort, as its PDO carries it
    # (per mille of the rated torque: 12.496 N m), every cycle (a real-time command that misses
    # its frame leaves the same value in the drive).
    flowing = (t > 0.3) & (t < SILENT_AFTER - 0.05)
    assert flowing.sum() > 500
    assert np.unique(applied[flowing]).size == 1
    assert abs(applied[flowing][0] - EFFORT) < 0.01
    # Silent since SILENT_AFTER: the command timeout stops the drive; nothing is applied then.
    assert (applied[t > SILENT_AFTER + 0.5] == 0.0).all()

    last = None
    dropped = 0
    for m in reader.messages(['/diagnostics']):
        msg = deserialize_message(m.data, DiagnosticArray)
        values = _joint4(msg)
        if values is not None:
            last = values
        for status in msg.status:
            for kv in status.values:
                if kv.key == 'dropped_commands':
                    dropped = max(dropped, int(kv.value))
    assert last is not None
    assert int(last['command_timeouts']) >= 1
    assert last['state'] != 'operation enabled'
    assert dropped >= 1
