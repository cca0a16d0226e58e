"""A recorder that falls behind holds the lock-step bus instead of losing messages.

The hardware node here waits for a node named ``recorder`` (a stand-in that publishes
``/recorder/progress`` when the test says so); every drive is braked, so the bus free-runs and
only the recorder's progress can hold it. With ``recorder_max_lag`` = 0.5 s:

- no cycle starts before the recorder has reported once (its readers are matched): the start-up
  gate waits for that report alone;
- with progress 0 the bus runs to t = 501 ms (the first cycle more than 0.5 s ahead) and holds;
- progress 400 ms lets it run to 901 ms, and holds again, with nothing logged (lockstep_timeout
  is 30 s here, so no stall of a loaded machine reads as a silent recorder);
- then, lockstep_timeout set to 0.25 s live, the hold is longer than lockstep_timeout: one
  warning with both times; and longer than lockstep_max_misses x lockstep_timeout: the recorder
  is no longer waited for, one error naming it, and the run goes to its end.

Nothing here waits a fixed time: what has been logged so far is known once a marker the
hardware logs after it has come back on /rosout (one publisher, in order).
"""
from __future__ import annotations

import time

import pytest
from rcl_interfaces.msg import Log
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock

from ecat_arm.nodes.hardware import HardwareNode
from ecat_arm.runtime.lean_executor import LeanExecutor
from ecat_arm.topics import RECORDER_PROGRESS, STATE_QOS
from ecat_arm_core.parameters import joint_names

pytestmark = pytest.mark.ros

PATIENT = 30.0  # s: lockstep_timeout while the recorder is expected to answer
SHORT = 0.25    # s: lockstep_timeout once it is meant to fall silent
MISSES = 2


class Graph:
    def __init__(self, context) -> None:
        self.hardware = HardwareNode(context=context, parameter_overrides=[
            Parameter('braked_joints', value=list(joint_names())),
            Parameter('wait_for_nodes', value=['recorder']),
            Parameter('startup_settle', value=0.0),
            Parameter('startup_timeout', value=600.0),
            Parameter('recorder_max_lag', value=0.5),
            Parameter('lockstep_timeout', value=PATIENT),
            Parameter('lockstep_max_misses', value=MISSES),
            Parameter('duration', value=1.2),
            Parameter('environment.type', value='free')])
        self.recorder = Node('recorder', context=context)
        self.progress = self.recorder.create_publisher(Clock, RECORDER_PROGRESS, 10)
        self.clock_ns = -1
        self.log: list[tuple[int, str]] = []  # (level, text) of the hardware's lines, in order
        self.recorder.create_subscription(Clock, '/clock', self._on_clock, STATE_QOS)
        self.recorder.create_subscription(Log, '/rosout', self._on_log, 100)
        self.executor = LeanExecutor(context=context)
        self.executor.add_node(self.hardware)
        self.executor.add_node(self.recorder)
        self._markers = 0

    def _on_clock(self, msg: Clock) -> None:
        self.clock_ns = msg.clock.sec * 1_000_000_000 + msg.clock.nanosec

    def _on_log(self, msg: Log) -> None:
        if msg.name == 'hardware':
            self.log.append((msg.level, msg.msg))

    def report(self, t_ns: int) -> None:
        msg = Clock()
        msg.clock.sec, msg.clock.nanosec = divmod(t_ns, 1_000_000_000)
        self.progress.publish(msg)

    def spin_until(self, condition, what: str, timeout: float = 120.0) -> None:
        deadline = time.monotonic() + timeout
        while not condition():
            assert time.monotonic() < deadline, f'timed out waiting for {what}'
            self.executor.spin_once(timeout_sec=0.01)

    def logged(self) -> list[tuple[int, str]]:
        """What the hardware has logged up to now (its warnings and errors), once all of it has
        arrived: a marker logged now comes after it on /rosout."""
        self._markers += 1
        marker = f'test marker {self._markers}'
        self.hardware.get_logger().info(marker)
        self.spin_until(lambda: (Log.INFO, marker) in self.log, f'{marker} on /rosout')
        before = self.log[:self.log.index((Log.INFO, marker))]
        return [(level, text) for level, text in before if level >= Log.WARN]

    def held_at(self, t_ns: int) -> bool:
        hold = self.hardware.recorder_hold
        return self.clock_ns == t_ns and hold is not None and hold.held_since is not None


def test_the_bus_runs_only_as_far_ahead_of_the_recorder_as_the_lag_allows(rclpy_context):
    g = Graph(rclpy_context)
    try:
        g.spin_until(lambda: g.hardware._gate.missing().startswith('recorder:'),
                     'the gate to wait for nothing but the recorder')
        assert g.clock_ns == -1, 'cycle 0 started before the recorder was ready'
        g.report(0)
        g.spin_until(lambda: g.held_at(501_000_000), 'the hold at 501 ms')
        assert g.logged() == [] and g.clock_ns == 501_000_000  # still held
        g.report(400_000_000)
        g.spin_until(lambda: g.held_at(901_000_000), 'the hold at 901 ms')
        assert g.logged() == [] and g.clock_ns == 901_000_000
        # Silent from now on, with lockstep_timeout short: warned, then given up; the run ends.
        result = g.hardware.set_parameters([Parameter('lockstep_timeout', value=SHORT)])
        assert result[0].successful, result[0].reason
        g.spin_until(lambda: g.hardware.finished.done(), 'the recorder to be given up')
        g.spin_until(lambda: g.clock_ns == 1_200_000_000, 'the last state')
        assert g.logged() == [
            (Log.WARN, 'holding the bus at t=0.901 s: the recorder has written up to '
                       't=0.400 s only'),
            (Log.ERROR, f'the recorder has reported no progress for {MISSES * SHORT:g} s: no '
                        'longer waiting for it (its bag may miss messages)')]
    finally:
        g.executor.shutdown()
        g.hardware.destroy_node()
        g.recorder.destroy_node()
