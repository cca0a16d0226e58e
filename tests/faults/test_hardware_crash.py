"""Hardware crash, servo side: when the state stream stops (the hardware died), a servo answers
nothing more and says so once after ``state_timeout``; it commands again when states come back.
(The launcher side — exit 1 naming the hardware, no process left — is
tests/ros/test_launcher.py::test_killed_hardware_ends_the_run_with_its_name.)"""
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
STATE_TIMEOUT = 0.2


def test_servo_stops_commanding_and_reports_when_the_state_stream_dies(rclpy_context) -> None:
    servo = TorqueServoNode('joint4_torque_servo', context=rclpy_context, parameter_overrides=[
        Parameter('joint', value='joint4'), Parameter('state_timeout', value=STATE_TIMEOUT)])
    hw = Node('hardware', context=rclpy_context)
    pubs = [hw.create_publisher(JointState, t, STATE_QOS) for t in ('/joint_states',
                                                                    '/motor_states')]
    commands: list[JointState] = []
    logs: list[Log] = []
    hw.create_subscription(JointState, '/joint4/motor_torque_command', commands.append,
                           STATE_QOS)
    hw.create_subscription(Log, '/rosout', lambda m: logs.append(m)
                           if m.name == 'joint4_torque_servo' else None, 100)
    executor = LeanExecutor(context=rclpy_context)
    executor.add_node(servo)
    executor.add_node(hw)

    def spin(seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=0.005)

    deadline = time.monotonic() + 20
    while not all(p.get_subscription_count() for p in pubs) or not hw.count_publishers(
            '/joint4/motor_torque_command'):
        assert time.monotonic() < deadline
        spin(0.02)
    spin(0.2)

    def publish_cycles(first: int, n: int) -> None:
        for k in range(first, first + n):
            msg = JointState(name=JOINTS, position=[0.0] * 7, velocity=[0.0] * 7,
                             effort=[0.0, 0.0, 0.0, 20.0, 0.0, 0.0, 0.0])
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(k * 1_000_000, 10**9)
            for p in pubs:
                p.publish(msg)
            spin(0.003)

    publish_cycles(0, 50)
    spin(0.1)
    assert len(commands) == 50  # every state answered, stamped with it
    assert commands[-1].header.stamp.nanosec == 49 * 1_000_000

    spin(4 * STATE_TIMEOUT)  # the hardware died: nothing more comes
    assert len(commands) == 50
    errors = [m.msg for m in logs if m.level == Log.ERROR]
    assert len(errors) == 1 and f'no /joint_states for {STATE_TIMEOUT} s' in errors[0]

    publish_cycles(50, 10)  # it is back
    spin(0.1)
    assert len(commands) == 60
    assert any('state stream is back' in m.msg for m in logs if m.level == Log.INFO)
    executor.shutdown()
    servo.destroy_node()
    hw.destroy_node()
