"""A recorder that falls behind holds the lock-step bus instead of losing messages.

The hardware node here waits for a node named ``recorder`` (a stand-in that publishes
``/recorder/progress`` when the test says so); every drive is braked, so the bus free-runs and
only the recorder's progress can hold it. With ``recorder_max_lag`` = 0.5 s:

- no cycle starts before the recorder has reported once (its readers are matched);
- with progress 0 the bus runs to t = 501 ms (the first cycle more than 0.5 s ahead) and holds;
- progress 400 ms lets it run to 901 ms, and holds again;
- a hold longer than lockstep_timeout is reported once (a warning with both times);
- a recorder silent for lockstep_max_misses x lockstep_timeout is no longer waited for: the run
  goes to its end, with one error naming the recorder.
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


class Graph:
    def __init__(self, context) -> None:
        self.hardware = HardwareNode(context=context, parameter_overrides=[
            Parameter('braked_joints', value=list(joint_names())),
            Parameter('wait_for_nodes', value=['recorder']),
            Parameter('startup_settle', value=0.0),
            Parameter('recorder_max_lag', value=0.5),
            Parameter('lockstep_timeout', value=0.25),
            Parameter('lockstep_max_misses', value=2),
            Parameter('duration', value=1.2),
            Parameter('environment.type', value='free')])
        self.recorder = Node('recorder', context=context)
        self.progress = self.recorder.create_publisher(Clock, RECORDER_PROGRESS, 10)
        self.clock_ns = -1
        self.errors: list[str] = []
        self.warnings: list[str] = []
        self.recorder.create_subscription(Clock, '/clock', self._on_clock, STATE_QOS)
        self.recorder.create_subscription(Log, '/rosout', self._on_log, 100)
        self.executor = LeanExecutor(context=context)
        self.executor.add_node(self.hardware)
        self.executor.add_node(self.recorder)

    def _on_clock(self, msg: Clock) -> None:
        self.clock_ns = msg.clock.sec * 1_000_000_000 + msg.clock.nanosec

    def _on_log(self, msg: Log) -> None:
        if msg.name == 'hardware' and msg.level >= Log.ERROR:
            self.errors.append(msg.msg)
        elif msg.name == 'hardware' and msg.level == Log.WARN:
            self.warnings.append(msg.msg)

    def report(self, t_ns: int) -> None:
        msg = Clock()
        msg.clock.sec, msg.clock.nanosec = divmod(t_ns, 1_000_000_000)
        self.progress.publish(msg)

    def spin(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.01)

    def spin_until(self, condition, timeout: float = 20.0) -> None:
        deadline = time.monotonic() + timeout
        while not condition():
            assert time.monotonic() < deadline, 'timed out'
            self.executor.spin_once(timeout_sec=0.01)


def test_the_bus_runs_only_as_far_ahead_of_the_recorder_as_the_lag_allows(rclpy_context):
    g = Graph(rclpy_context)
    try:
        g.spin_until(lambda: g.progress.get_subscription_count() > 0)
        g.spin(0.5)
        assert g.clock_ns == -1, 'cycle 0 started before the recorder was ready'
        g.report(0)
        g.spin_until(lambda: g.clock_ns == 501_000_000)
        g.spin(0.15)  # held: well within the give-up time
        assert g.clock_ns == 501_000_000
        g.report(400_000_000)
        g.spin_until(lambda: g.clock_ns == 901_000_000)
        g.spin(0.15)
        assert g.clock_ns == 901_000_000 and not g.errors and not g.warnings
        # Silent from now on: after 2 x 0.25 s the recorder is given up and the run ends.
        started = time.monotonic()
        g.spin_until(lambda: g.hardware.finished.done())
        assert time.monotonic() - started >= 0.45
        g.spin(0.2)  # the last states and the log still in flight
        assert g.clock_ns == 1_200_000_000
        assert len(g.errors) == 1 and 'recorder' in g.errors[0]
        # Held longer than lockstep_timeout first: one warning saying why the bus stands still.
        assert g.warnings == ['holding the bus at t=0.901 s: the recorder has written up to '
                              't=0.400 s only']
    finally:
        g.executor.shutdown()
        g.hardware.destroy_node()
        g.recorder.destroy_node()
