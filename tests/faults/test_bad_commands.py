"""Bad commands into a running hardware node (in-process, lock-step): a command beyond the
drive's max torque (0x6072, per mille of the rated torque) is clamped to it and counted; a
command with the wrong joint name or array length is dropped with one throttled warning and
does not count as the cycle's answer; a NaN or inf command faults that drive only (or, with
fault.stop_all_on_fault, quick-stops the others).

The warning's throttle is one a second of wall clock: the test holds the hardware's wall clock
still while it sends the bad commands, then moves it on by a second, so the count of warnings
is the throttle's, not the machine's speed."""
from __future__ import annotations

import math
import time

import pytest
from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import Log
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState

from ecat_arm.nodes import hardware as hardware_module
from ecat_arm.nodes.hardware import HardwareNode
from ecat_arm.runtime.lean_executor import LeanExecutor
from ecat_arm.topics import STATE_QOS

pytestmark = pytest.mark.ros

COMMANDED = ('joint2', 'joint4')
BRAKED = ['joint1', 'joint3', 'joint5', 'joint6', 'joint7']
TAU_RATED_J4 = 176.0  # joint4.torque_limit: the PDO's 1000 per mille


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
        self.log: list[tuple[int, str]] = []  # (level, text) of the hardware's lines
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
        if msg.name == 'hardware':
            self.log.append((msg.level, msg.msg))

    def logged_warnings(self) -> list[str]:
        """The hardware's warnings so far, once every one has arrived: a marker the hardware
        logs now comes after them on /rosout (one publisher, in order)."""
        marker = f'test marker {len(self.log)}'
        self.hardware.get_logger().info(marker)
        self.spin_until(lambda: (Log.INFO, marker) in self.log)
        before = self.log[:self.log.index((Log.INFO, marker))]
        return [text for level, text in before if level == Log.WARN]

    def spin_until(self, condition, timeout: float = 60.0) -> None:
        deadline = time.monotonic() + timeout
        while not condition():
            assert time.monotonic() < deadline, 'timed out'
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


class HeldClock:
    """Stands in for the ``time`` module of the hardware node: the wall clock, which the test
    can hold still and move on by hand; released, it goes on from where it was held."""

    def __init__(self) -> None:
        self._offset = 0.0
        self._held: float | None = None

    def monotonic(self) -> float:
        return self._held if self._held is not None else time.monotonic() - self._offset

    def hold(self) -> None:
        self._held = self.monotonic()

    def advance(self, seconds: float) -> None:
        assert self._held is not None
        self._held += seconds

    def release(self) -> None:
        assert self._held is not None
        self._offset = time.monotonic() - self._held
        self._held = None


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
    # The drives enable within a few cycles (the hardware free-runs until then); then the
    # hardware waits for the answer to its newest state, which the probe has.
    fake.spin_until(lambda: all(fake.drives.get(j, {}).get('state') == 'Operation enabled'
                                for j in COMMANDED))
    fake.spin_until(lambda: not fake.hardware.lockstep.idle and fake.states and _stamp(
        fake.states[-1]) == fake.hardware._cycle.t_ns)
    yield fake
    fake.close()


@pytest.mark.parametrize('bad', [math.nan, math.inf], ids=['nan', 'inf'])
def test_bad_commands_are_clamped_dropped_or_fault_the_drive(servos, bad, monkeypatch) -> None:
    for _ in range(3):
        servos.answer()
    # Beyond the max torque: clamped to it, counted, no fault.
    params = servos.hardware.params.values
    assert params['joint4.torque_limit'] == TAU_RATED_J4
    tau_max = TAU_RATED_J4 * params['joint4.max_torque'] / 1000
    for _ in range(3):
        servos.answer({'joint4': tau_max + 100.0})
    servos.answer()
    assert servos.motor[-1].effort[3] == tau_max
    servos.answer()
    j4 = servos.drives['joint4']
    assert j4['clamped_commands'] == '3' and j4['state'] == 'Operation enabled'

    # Wrong joint name and wrong length: dropped (the valid command after them is the answer),
    # one warning for 40 bad messages while the wall clock stands still (throttled to one a
    # second), a second one once it has moved on by a second.
    wall = HeldClock()
    monkeypatch.setattr(hardware_module, 'time', wall)
    wall.hold()
    cycles_before = len(servos.states)
    for _ in range(20):
        servos.answer({'joint4': 7.0}, before=[
            ('joint4', command(servos.states[-1], 'joint4', 0, names=['joint5'])),
            ('joint4', command(servos.states[-1], 'joint4', 0, efforts=[1.0, 2.0]))])
    servos.answer()
    assert len(servos.states) == cycles_before + 21  # no cycle lost or doubled
    assert servos.motor[-1].effort[3] == pytest.approx(7.0, abs=TAU_RATED_J4 / 1000)
    assert servos.hardware.dropped_commands == 40
    assert servos.hardware.dropped_warnings == 1
    wall.advance(1.001)
    servos.answer(before=[('joint4', command(servos.states[-1], 'joint4', 0,
                                             names=['joint5']))])
    servos.answer()
    wall.release()
    assert servos.hardware.dropped_commands == 41 and servos.hardware.dropped_warnings == 2
    assert servos.drives['ethercat']['dropped_commands'] == '41'
    # The warnings themselves, as /rosout carries them.
    warnings = servos.logged_warnings()
    assert len(warnings) == 2, warnings
    assert all('dropped a command on /joint4/motor_torque_command' in text for text in warnings)
    assert "['joint4']" in warnings[0] and "['joint4']" in warnings[1]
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
        # still applying its commands: over the last cycle, the one that answered the state
        # io_delay_cycles + 1 before the last (1 per mille quantum)
        answered = servos.states[-2 - servos.hardware.params.values['io_delay_cycles']]
        assert servos.motor[-1].effort[1] == pytest.approx(answered.effort[1], abs=0.33)
