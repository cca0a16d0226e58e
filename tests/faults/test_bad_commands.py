"""Bad commands into a running hardware node (in-process, lock-step): a command beyond the
drive's rated torque is clamped to it and counted; a command with the wrong joint name or array
length is dropped with one throttled warning and does not count as the cycle's answer; a NaN or
inf command faults that drive only (or, with fault.stop_all_on_fault, quick-stops the others)."""
from __future__ import annotations

import math
import time

import pytest
from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import Log
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState

from ecat_arm.nodes.hardware import HardwareNode
from ecat_arm.runtime.lean_executor import LeanExecutor
from ecat_arm.topics import STATE_QOS

pytestmark = pytest.mark.ros

COMMANDED = ('joint2', 'joint4')
BRAKED = ['joint1', 'joint3', 'joint5', 'joint6', 'joint7']
TAU_MAX_J4 = 176.0


class FakeServos:
    """Answers each state of the hardware with one command per commanded joint, stamped with
    the state, and keeps what the hardware reports (states, /diagnostics, /rosout)."""

    def __init__(self, context, stop_all: bool) -> None:
        self.hardware = HardwareNode(context=context, parameter_overrides=[
            Parameter('braked_joints', value=BRAKED),
            Parameter('lockstep_timeout', value=20.0),
            Parameter('diagnostics_period', value=0.001),  # every cycle
            Parameter('fault.stop_all_on_fault', value=stop_all),
            Parameter('environment.type', value='free')])
        self.probe = Node('probe', context=context)
        self.states: list[JointState] = []
        self.motor: list[JointState] = []
        self.drives: dict[str, dict[str, str]] = {}
        self.warnings: list[str] = []
        self.answered: int | None = None  # stamp of the last state answered
        self.probe.create_subscription(JointState, '/joint_states', self.states.append,
                                       STATE_QOS)
        self.probe.create_subscription(JointState, '/motor_states', self.motor.append, STATE_QOS)
        self.probe.create_subscription(DiagnosticArray, '/diagnostics', self._on_diagnostics,
                                       STATE_QOS)
        self.probe.create_subscription(Log, '/rosout', self._on_log, 100)
        self.pubs = {j: self.probe.create_publisher(JointState, f'/{j}/motor_torque_command',
                                                    STATE_QOS) for j in COMMANDED}
        self.executor = LeanExecutor(context=context)
        self.executor.add_node(self.hardware)
        self.executor.add_node(self.probe)

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            self.drives[status.hardware_id] = {kv.key: kv.value for kv in status.values}

    def _on_log(self, msg: Log) -> None:
        if msg.name == 'hardware' and msg.level == Log.WARN:
            self.warnings.append(msg.msg)

    def spin_until(self, condition, timeout: float = 20.0, fail: bool = True) -> None:
        deadline = time.monotonic() + timeout
        while not condition():
            if time.monotonic() >= deadline:
                assert not fail, 'timed out'
                return
            self.executor.spin_once(timeout_sec=0.01)

    def answer(self, efforts: dict[str, float] | None = None, before=()) -> JointState:
        """Wait for the next state, publish ``before`` (topic joint, message) and then a command
        per commanded joint (its sensed torque unless ``efforts`` says otherwise)."""
        self.spin_until(lambda: self.states and _stamp(self.states[-1]) != self.answered)
        state = self.states[-1]
        self.answered = _stamp(state)
        for joint, msg in before:
            self.pubs[joint].publish(msg)
        for joint in COMMANDED:
            tau = (efforts or {}).get(joint, state.effort[int(joint[5:]) - 1])
            self.pubs[joint].publish(command(state, joint, tau))
        return state

    def close(self) -> None:
        self.executor.shutdown()
        self.hardware.close()
        self.hardware.destroy_node()
        self.probe.destroy_node()


def _stamp(msg: JointState) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def command(state: JointState, joint: str, effort: float, names=None, efforts=None) -> JointState:
    msg = JointState(name=names or [joint], effort=efforts or [effort])
    msg.header.stamp = state.header.stamp
    return msg


@pytest.fixture(params=[False, True], ids=['own_fault_only', 'stop_all'])
def servos(request, rclpy_context):
    fake = FakeServos(rclpy_context, stop_all=request.param)
    fake.stop_all = request.param
    # The drives enable within a few cycles (the hardware free-runs until then).
    fake.spin_until(lambda: all(fake.drives.get(j, {}).get('state') == 'Operation enabled'
                                for j in COMMANDED))
    time.sleep(0.05)  # the hardware now waits for the answer to its newest state
    fake.executor.spin_once(timeout_sec=0.01)
    yield fake
    fake.close()


@pytest.mark.parametrize('bad', [math.nan, math.inf], ids=['nan', 'inf'])
def test_bad_commands_are_clamped_dropped_or_fault_the_drive(servos, bad) -> None:
    for _ in range(3):
        servos.answer()
    # Beyond the rated torque: clamped to it, counted, no fault.
    for _ in range(3):
        servos.answer({'joint4': 500.0})
    servos.answer()
    assert servos.motor[-1].effort[3] == TAU_MAX_J4
    servos.answer()
    j4 = servos.drives['joint4']
    assert j4['clamped_commands'] == '3' and j4['state'] == 'Operation enabled'

    # Wrong joint name and wrong length: dropped (the valid command after them is the answer),
    # one warning for 40 bad messages (throttled to one a second).
    cycles_before = len(servos.states)
    for _ in range(20):
        servos.answer({'joint4': 7.0}, before=[
            ('joint4', command(servos.states[-1], 'joint4', 0, names=['joint5'])),
            ('joint4', command(servos.states[-1], 'joint4', 0, efforts=[1.0, 2.0]))])
    servos.answer()
    assert len(servos.states) == cycles_before + 21  # no cycle lost or doubled
    assert servos.motor[-1].effort[3] == pytest.approx(7.0, abs=TAU_MAX_J4 / 1000)
    assert servos.hardware.dropped_commands == 40
    assert servos.hardware.dropped_warnings == 1  # throttled to one a second
    assert servos.drives['ethercat']['dropped_commands'] == '40'
    # The warning itself, as /rosout carries it (a node of the same name from an earlier test
    # in this process may hold the rosout publisher: then the log is not forwarded).
    servos.spin_until(lambda: servos.warnings, timeout=3.0, fail=False)
    for text in servos.warnings:
        assert 'dropped a command on /joint4/motor_torque_command' in text
        assert "['joint4']" in text
    assert len(servos.warnings) <= 1
    assert servos.drives['joint4']['state'] == 'Operation enabled'

    # Non-finite: that drive faults, the others go on or quick-stop (stop_all_on_fault).
    servos.answer({'joint4': bad})
    for _ in range(3):
        servos.answer()
    j4, j2 = servos.drives['joint4'], servos.drives['joint2']
    assert j4['state'] == 'Fault' and j4['fault_cause'] == 'non-finite target torque'
    assert j4['rejected_commands'] == '1' and j4['brake_engaged'] == 'True'
    assert servos.motor[-1].effort[3] == 0.0
    if servos.stop_all:
        assert j2['state'] == 'Quick stop active' and j2['cause'] == 'quick stop: joint4 faulted'
        assert servos.motor[-1].effort[1] == 0.0
    else:
        assert j2['state'] == 'Operation enabled' and j2['rejected_commands'] == '0'
        # still applying the command that answered the previous state (1 per mille quantum)
        assert servos.motor[-1].effort[1] == pytest.approx(servos.states[-2].effort[1],
                                                           abs=0.33)
