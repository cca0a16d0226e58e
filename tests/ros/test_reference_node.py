"""The reference node answers each /clock with one tau_d sample stamped with that clock."""
from __future__ import annotations

import time

import pytest
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from ecat_arm.nodes.reference import ReferenceNode
from ecat_arm.topics import STATE_QOS

pytestmark = pytest.mark.ros


def _spin_until(executor, condition, timeout=60.0):
    deadline = time.monotonic() + timeout
    while not condition() and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.02)
    return condition()


def _matched(writer: Node, reader: Node, topic: str) -> bool:
    """Both ends of ``topic`` have matched: every publisher of ``writer`` has a reader and
    every subscription of ``reader`` a writer (a message sent before both have is lost)."""
    pubs = [p for p in writer.publishers if p.topic_name == topic]
    subs = [s for s in reader.subscriptions if s.topic_name == topic]
    return bool(pubs and subs) and all(p.get_subscription_count() >= 1 for p in pubs) and all(
        s.get_publisher_count() >= 1 for s in subs)


@pytest.fixture
def graph(rclpy_context):
    node = ReferenceNode(context=rclpy_context)
    probe = Node('probe', context=rclpy_context)
    received: list[JointState] = []
    clock = probe.create_publisher(Clock, '/clock', STATE_QOS)
    probe.create_subscription(JointState, '/desired_joint_torques', received.append, STATE_QOS)
    executor = SingleThreadedExecutor(context=rclpy_context)
    executor.add_node(node)
    executor.add_node(probe)
    assert _spin_until(executor, lambda: _matched(probe, node, '/clock') and _matched(
        node, probe, '/desired_joint_torques')), 'the reference node and the probe did not match'
    yield node, clock, received, executor
    executor.shutdown()
    probe.destroy_node()
    node.destroy_node()


def _publish(clock, t_ns):
    msg = Clock()
    msg.clock.sec, msg.clock.nanosec = divmod(t_ns, 1_000_000_000)
    clock.publish(msg)


def test_square_wave_sample_per_clock_stamped_with_it(graph):
    _node, clock, received, executor = graph
    for t_ns in (500_000_000, 1_500_000_000, 1_500_000_000, 2_250_000_000):
        _publish(clock, t_ns)
    # The answers come in order from one publisher: once the last stamp's is in, a second
    # answer to the repeated stamp would be too.
    assert _spin_until(executor, lambda: received and received[-1].header.stamp.sec == 2)
    assert len(received) == 3  # the repeated stamp is not answered twice
    stamps = [(m.header.stamp.sec, m.header.stamp.nanosec) for m in received]
    assert stamps == [(0, 500_000_000), (1, 500_000_000), (2, 250_000_000)]
    assert [list(m.effort) for m in received] == [[25.0], [5.0], [25.0]]
    assert all(list(m.name) == ['joint4'] and len(m.velocity) == 0 for m in received)


def test_live_change_to_sine_applies_next_cycle_and_bad_value_is_refused(graph):
    node, clock, received, executor = graph
    result = node.set_parameters([Parameter('waveform', value='sine'),
                                  Parameter('frequency', value=1.0),
                                  Parameter('joint', value='joint2')])
    assert all(r.successful for r in result)
    refused = node.set_parameters([Parameter('period', value=-1.0)])[0]
    assert not refused.successful and 'period' in refused.reason
    _publish(clock, 250_000_000)
    assert _spin_until(executor, lambda: len(received) >= 1)
    assert received[0].effort[0] == pytest.approx(45.0) and list(received[0].name) == ['joint2']
