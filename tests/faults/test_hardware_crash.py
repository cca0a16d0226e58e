"""Hardware crash, servo side: when the state stream stops (the hardware died), a servo answers
nothing more and says so once after ``state_timeout``; it commands again when states come back.
(The launcher side — exit 1 naming the hardware, no process left — is
tests/ros/test_launcher.py::test_killed_hardware_ends_the_run_with_its_name.)

``state_timeout`` is wall clock: it is 30 s while states come (so a stall of a loaded machine
does not read as a dead hardware), and is set to 0.2 s live once the stream has stopped. What the
servo has logged so far is known once a marker it logs after it has come back on /rosout."""
from __future__ import annotations

import time

import pytest
from rcl_interfaces.msg import Log
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState

from ecat_arm.nodes.torque_servo import TorqueServoNode
from ecat_arm.runtime.lean_executor import LeanExecutor
from ecat_arm.topics import STATE_QOS

pytestmark = pytest.mark.ros

JOINTS = [f'joint{i}' for i in range(1, 8)]
PATIENT = 30.0
STATE_TIMEOUT = 0.2
COMMANDS = '/joint4/motor_torque_command'


def _matched(writer: Node, reader: Node, topic: str) -> bool:
    """Both ends of ``topic`` have matched (a message sent before both have is lost)."""
    pubs = [p for p in writer.publishers if p.topic_name == topic]
    subs = [s for s in reader.subscriptions if s.topic_name == topic]
    return bool(pubs and subs) and all(p.get_subscription_count() >= 1 for p in pubs) and all(
        s.get_publisher_count() >= 1 for s in subs)


def test_servo_stops_commanding_and_reports_when_the_state_stream_dies(rclpy_context) -> None:
    servo = TorqueServoNode('joint4_torque_servo', context=rclpy_context, parameter_overrides=[
        Parameter('joint', value='joint4'), Parameter('state_timeout', value=PATIENT)])
    hw = Node('hardware', context=rclpy_context)
    pubs = [hw.create_publisher(JointState, t, STATE_QOS) for t in ('/joint_states',
                                                                    '/motor_states')]
    commands: list[JointState] = []
    logs: list[tuple[int, str]] = []
    hw.create_subscription(JointState, COMMANDS, commands.append, STATE_QOS)
    hw.create_subscription(Log, '/rosout', lambda m: logs.append((m.level, m.msg))
                           if m.name == 'joint4_torque_servo' else None, 100)
    executor = LeanExecutor(context=rclpy_context)
    executor.add_node(servo)
    executor.add_node(hw)

    def spin_until(condition, what: str, timeout: float = 60.0) -> None:
        deadline = time.monotonic() + timeout
        while not condition():
            assert time.monotonic() < deadline, f'timed out waiting for {what}'
            executor.spin_once(timeout_sec=0.005)

    markers = iter(range(1, 100))

    def logged() -> list[tuple[int, str]]:
        """What the servo has logged so far, once all of it has arrived."""
        marker = f'test marker {next(markers)}'
        servo.get_logger().info(marker)
        spin_until(lambda: (Log.INFO, marker) in logs, f'{marker} on /rosout')
        return [entry for entry in logs[:logs.index((Log.INFO, marker))]
                if not entry[1].startswith('test marker')]

    def set_state_timeout(seconds: float) -> None:
        result = servo.set_parameters([Parameter('state_timeout', value=seconds)])[0]
        assert result.successful, result.reason

    spin_until(lambda: all(_matched(hw, servo, t) for t in ('/joint_states', '/motor_states'))
               and _matched(servo, hw, COMMANDS), 'the servo and the stand-in to match')

    def publish_cycles(first: int, n: int) -> None:
        """One state per cycle, each answered before the next (as the lock-step hardware)."""
        for k in range(first, first + n):
            msg = JointState(name=JOINTS, position=[0.0] * 7, velocity=[0.0] * 7,
                             effort=[0.0, 0.0, 0.0, 20.0, 0.0, 0.0, 0.0])
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(k * 1_000_000, 10**9)
            for p in pubs:
                p.publish(msg)
            spin_until(lambda n_k=k + 1: len(commands) >= n_k, f'the answer to cycle {k}')

    publish_cycles(0, 50)
    assert len(commands) == 50  # every state answered once, stamped with it
    assert [c.header.stamp.nanosec for c in commands] == [k * 1_000_000 for k in range(50)]

    # The hardware died: nothing more comes; after state_timeout the servo says so, once.
    set_state_timeout(STATE_TIMEOUT)
    spin_until(lambda: any(level == Log.ERROR for level, _ in logs), 'the stale-state error')
    errors = [text for level, text in logged() if level == Log.ERROR]
    assert errors == [f'no /joint_states for {STATE_TIMEOUT} s: the hardware has stopped or '
                      'died; not commanding until the state stream is back']
    assert len(commands) == 50

    set_state_timeout(PATIENT)
    publish_cycles(50, 10)  # it is back
    assert len(commands) == 60
    assert [c.header.stamp.nanosec for c in commands[50:]] == [
        k * 1_000_000 for k in range(50, 60)]
    after = logged()
    assert [text for level, text in after if level == Log.ERROR] == errors  # still the one
    assert (Log.INFO, 'state stream is back: commanding again') in after
    executor.shutdown()
    servo.destroy_node()
    hw.destroy_node()
