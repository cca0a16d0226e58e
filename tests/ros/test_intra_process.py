"""Intra-process delivery (ecat_arm/runtime/intra_process.py): between the nodes of one
LeanExecutor a bytes message goes through memory, once, in order; an outside reader (another
context: another DDS participant), a subscription the routes do not know yet and a publish
from another thread all fall back to DDS, and nothing is delivered twice or lost."""
from __future__ import annotations

import threading
import time
from collections.abc import Callable

import pytest
import rclpy
from rclpy.context import Context
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import serialize_message
from std_msgs.msg import Int64

from ecat_arm.runtime.lean_executor import LeanExecutor
from ecat_arm.topics import STATE_QOS

N = 300


def _data(i: int) -> bytes:
    return serialize_message(Int64(data=i))


def _spin_until(executor: LeanExecutor, done: Callable[[], bool], timeout: float = 10.0) -> None:
    deadline = time.monotonic() + timeout
    while not done():
        assert time.monotonic() < deadline, 'timed out'
        executor.spin_once(0.01)


class Graph:
    """A source and a sink node on one LeanExecutor; the sink records what it got, raw."""

    def __init__(self, context: Context, qos: QoSProfile = STATE_QOS, **executor) -> None:
        self.source = Node('source', context=context)
        self.sink = Node('sink', context=context)
        self.pub = self.source.create_publisher(Int64, '/numbers', qos)
        self.got: list[int] = []
        self.sink.create_subscription(
            Int64, '/numbers', lambda b: self.got.append(int.from_bytes(b[4:12], 'little')),
            qos, raw=True)
        self.executor = LeanExecutor(context=context, **executor)
        self.executor.add_node(self.source)
        self.executor.add_node(self.sink)
        self.executor.spin_once(0.0)  # routes built

    @property
    def delivered(self) -> int:
        intra = self.executor._intra
        return 0 if intra is None else intra.delivered

    def close(self) -> None:
        self.executor.shutdown()
        self.source.destroy_node()
        self.sink.destroy_node()


@pytest.fixture
def graph(rclpy_context):
    g = Graph(rclpy_context)
    yield g
    g.close()


@pytest.fixture
def outside(ros_env):
    """Another context on the same domain: another DDS participant, as another process is."""
    context = Context()
    rclpy.init(context=context, domain_id=int(ros_env['ROS_DOMAIN_ID']))
    yield context
    rclpy.shutdown(context=context)


def test_messages_between_nodes_go_through_memory_once_and_in_order(graph):
    for i in range(N):
        graph.pub.publish(_data(i))
        if i % 7 == 0:
            graph.executor.spin_once(0.0)
    _spin_until(graph.executor, lambda: len(graph.got) >= N)
    for _ in range(20):  # nothing more arrives: no DDS copy of what memory delivered
        graph.executor.spin_once(0.01)
    assert graph.got == list(range(N))
    assert graph.delivered == N


def test_a_chain_of_publishes_from_callbacks_is_delivered_in_one_spin(rclpy_context):
    g = Graph(rclpy_context)
    try:
        echo = g.sink.create_publisher(Int64, '/echo', STATE_QOS)
        back: list[int] = []
        g.sink.create_subscription(Int64, '/numbers',
                                   lambda b: echo.publish(bytes(b)), STATE_QOS, raw=True)
        g.source.create_subscription(
            Int64, '/echo', lambda b: back.append(int.from_bytes(b[4:12], 'little')),
            STATE_QOS, raw=True)
        _spin_until(g.executor, lambda: g.pub.get_subscription_count() == 2)
        g.executor.spin_once(0.0)
        g.pub.publish(_data(5))
        g.executor.spin_once(0.0)  # 5 to both sinks, then the echo: a second pass
        assert g.got == [5] and back == [5]
    finally:
        g.close()


def test_a_callback_that_publishes_to_itself_cannot_hold_the_executor(rclpy_context):
    """Passes are bounded in number and in time: a message loop leaves each spin_once."""
    g = Graph(rclpy_context)
    try:
        loop = g.sink.create_publisher(Int64, '/loop', STATE_QOS)
        seen: list[int] = []

        def again(data: bytes) -> None:
            k = int.from_bytes(data[4:12], 'little')
            seen.append(k)
            loop.publish(_data(k + 1))

        g.sink.create_subscription(Int64, '/loop', again, STATE_QOS, raw=True)
        _spin_until(g.executor, lambda: loop.get_subscription_count() == 1)
        g.executor.spin_once(0.0)
        g.executor.intra_passes, g.executor.intra_budget = 8, 60.0  # the count bounds it
        loop.publish(_data(0))
        g.executor.spin_once(0.0)
        assert seen == list(range(8))
        g.executor.intra_budget = 0.0  # no pass begins after the first
        g.executor.spin_once(0.0)
        assert seen == list(range(9))
    finally:
        g.close()


def test_an_outside_reader_gets_every_message_and_the_local_one_no_duplicate(graph, outside):
    reader = Node('outside', context=outside)
    heard: list[int] = []
    reader.create_subscription(
        Int64, '/numbers', lambda b: heard.append(int.from_bytes(b[4:12], 'little')),
        STATE_QOS, raw=True)
    other = LeanExecutor(context=outside)
    other.add_node(reader)
    deadline = time.monotonic() + 10
    while graph.pub.get_subscription_count() < 2:
        assert time.monotonic() < deadline, 'the outside reader was never matched'
        graph.executor.spin_once(0.01)
        other.spin_once(0.01)
    before = graph.delivered
    for i in range(N):
        graph.pub.publish(_data(i))
        graph.executor.spin_once(0.0)
        other.spin_once(0.0)
    deadline = time.monotonic() + 10
    while len(heard) < N or len(graph.got) < N:
        assert time.monotonic() < deadline, (len(heard), len(graph.got))
        graph.executor.spin_once(0.01)
        other.spin_once(0.01)
    for _ in range(20):
        graph.executor.spin_once(0.01)
    assert heard == list(range(N)) and graph.got == list(range(N))
    assert graph.delivered == before  # all through DDS while someone outside reads
    other.shutdown()
    reader.destroy_node()


def test_a_subscription_made_after_the_routes_gets_every_later_message(graph):
    late: list[int] = []
    graph.source.create_subscription(
        Int64, '/numbers', lambda b: late.append(int.from_bytes(b[4:12], 'little')),
        STATE_QOS, raw=True)
    for i in range(N):  # the first publish finds a reader the routes do not know: DDS
        graph.pub.publish(_data(i))
        graph.executor.spin_once(0.0)
    _spin_until(graph.executor, lambda: len(late) >= N and len(graph.got) >= N)
    for _ in range(20):
        graph.executor.spin_once(0.01)
    assert late == list(range(N)) and graph.got == list(range(N))
    assert 0 < graph.delivered < 2 * N  # rerouted on the way, then memory again


def test_a_destroyed_subscription_gets_nothing_more(graph):
    other: list[int] = []
    sub = graph.source.create_subscription(
        Int64, '/numbers', lambda b: other.append(int.from_bytes(b[4:12], 'little')),
        STATE_QOS, raw=True)
    graph.executor.spin_once(0.0)
    graph.executor.spin_once(0.0)  # rerouted
    graph.pub.publish(_data(1))
    graph.executor.spin_once(0.0)
    assert other == [1] and graph.got == [1]
    graph.source.destroy_subscription(sub)
    graph.executor.spin_once(0.0)  # sees the wake-up (as with DDS only, a message published
    graph.executor.spin_once(0.0)  # before it would still reach the held subscription)
    for i in range(2, 50):
        graph.pub.publish(_data(i))
        graph.executor.spin_once(0.0)
    _spin_until(graph.executor, lambda: len(graph.got) >= 49)
    assert other == [1] and graph.got == list(range(1, 50))


def test_a_publish_from_another_thread_goes_through_dds_and_arrives_once(graph):
    worker = threading.Thread(target=lambda: [graph.pub.publish(_data(i)) for i in range(N)])
    worker.start()
    worker.join()
    _spin_until(graph.executor, lambda: len(graph.got) >= N)
    for _ in range(20):
        graph.executor.spin_once(0.01)
    assert graph.got == list(range(N)) and graph.delivered == 0


def test_keep_last_depth_and_message_objects_as_dds_would(rclpy_context):
    qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=3,
                     reliability=ReliabilityPolicy.RELIABLE)
    g = Graph(rclpy_context, qos)
    try:
        objects: list[int] = []
        g.sink.create_subscription(Int64, '/numbers', lambda m: objects.append(m.data), qos)
        _spin_until(g.executor, lambda: g.pub.get_subscription_count() == 2)
        g.executor.spin_once(0.0)
        for i in range(10):
            g.pub.publish(_data(i))
        g.executor.spin_once(0.0)
        assert g.got == [7, 8, 9] and objects == [7, 8, 9]  # the newest 3, deserialized
        g.pub.publish(Int64(data=42))  # a message object: DDS
        _spin_until(g.executor, lambda: len(objects) == 4)
        assert objects[-1] == 42 and g.got[-1] == 42
    finally:
        g.close()


def test_switched_off_everything_goes_through_dds(rclpy_context):
    g = Graph(rclpy_context, intra_process=False)
    try:
        for i in range(N):
            g.pub.publish(_data(i))
            g.executor.spin_once(0.0)
        _spin_until(g.executor, lambda: len(g.got) >= N)
        assert g.got == list(range(N)) and g.delivered == 0
        assert 'publish' not in g.pub.__dict__
    finally:
        g.close()


def test_an_outside_publisher_reaches_the_local_reader(graph, outside):
    writer = Node('outside', context=outside)
    pub = writer.create_publisher(Int64, '/numbers', STATE_QOS)
    _spin_until(graph.executor, lambda: pub.get_subscription_count() == 1)
    for i in range(N):
        pub.publish(_data(i))
    _spin_until(graph.executor, lambda: len(graph.got) >= N)
    for _ in range(20):
        graph.executor.spin_once(0.01)
    assert graph.got == list(range(N)) and graph.delivered == 0
    writer.destroy_node()


def test_a_callback_that_raises_leaves_the_rest_for_the_next_spin(graph):
    graph.executor.spin_once(0.0)
    fail = [True]
    subscription = next(iter(graph.sink.subscriptions))
    sink = subscription.callback

    def fails_once(data):
        if fail:
            fail.clear()
            raise RuntimeError('one failure')
        sink(data)
    subscription.callback = fails_once
    graph.executor._dirty = True  # the executor looks callbacks up when it builds its routes
    graph.executor.spin_once(0.0)
    for i in range(3):
        graph.pub.publish(_data(i))
    with pytest.raises(RuntimeError, match='one failure'):
        graph.executor.spin_once(0.0)
    graph.executor.spin_once(0.0)
    assert graph.got == [1, 2] and graph.delivered == 2


def _waited(graph, sub) -> bool:
    intra = graph.executor.intra_process
    entries = intra.wait_entries([sub])
    return sub.handle in list(intra.subscriptions_to_wait(entries))


def test_only_the_subscriptions_dds_can_feed_are_in_the_wait_set(graph, outside):
    """Fed by memory only, a subscription stays out of the executor's DDS wait set (each
    entity costs every poll); an outside publisher it has matched puts it back for good."""
    intra = graph.executor.intra_process
    assert intra is not None
    sub = next(iter(graph.sink.subscriptions))
    assert not _waited(graph, sub)
    writer = Node('outside', context=outside)
    pub = writer.create_publisher(Int64, '/numbers', STATE_QOS)
    _spin_until(graph.executor, lambda: pub.get_subscription_count() == 1)
    _spin_until(graph.executor, lambda: _waited(graph, sub))  # once the reader matched it
    pub.publish(_data(0))
    _spin_until(graph.executor, lambda: graph.got == [0])
    writer.destroy_node()
    assert _waited(graph, sub)  # still: what it sent may be queued after it left
    graph.executor._dirty = True                  # routes built again: still waited on
    graph.executor.spin_once(0.0)
    assert _waited(graph, sub)


def test_a_local_publish_through_dds_keeps_its_readers_in_the_wait_set(graph):
    intra = graph.executor.intra_process
    assert intra is not None
    sub = next(iter(graph.sink.subscriptions))
    assert not _waited(graph, sub)
    threading.Thread(target=graph.pub.publish, args=(_data(1),)).start()  # through DDS
    _spin_until(graph.executor, lambda: graph.got == [1])  # so it was waited on
    assert _waited(graph, sub)
