"""The recorder in-process: lossless under backpressure, offered QoS and stamps recorded, the bag
read back identically by rosbags and mcap_ros2.

The source publishes as fast as it can, the way the lock-step hardware does: /clock, then three
topics stamped with it, every cycle; it holds (the hardware's RecorderHold) while the
recorder's /recorder/progress is more than LAG behind. The bag writer is slowed by the
ECAT_ARM_WRITER_DELAY test hook, so the recorder does fall behind and the source is held."""
from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from ecat_arm.bag.writer_process import DELAY_ENV

pytestmark = pytest.mark.ros

N_CYCLES = 1500
H_NS = 1_000_000
LAG_NS = 100 * H_NS       # the source runs at most 100 cycles ahead of what is written
DELAY = 0.0005            # s per message written: at most ~670 cycles/s of three messages


def _spin_in_thread(executor):
    stop = threading.Event()

    def loop():
        while not stop.is_set():
            executor.spin_once(timeout_sec=0.05)

    thread = threading.Thread(target=loop, daemon=True)
    thread.start()
    return stop, thread


def _wait(predicate, what, timeout: float = 60.0) -> None:
    """Until ``predicate()``; fails after ``timeout`` s saying ``what`` (or ``what()``)."""
    deadline = time.monotonic() + timeout
    while not predicate():
        assert time.monotonic() < deadline, \
            f'no {what() if callable(what) else what} within {timeout} s'
        time.sleep(0.01)


def test_recorder_loses_no_message_of_three_topics_under_backpressure(
        rclpy_context, tmp_path, monkeypatch):
    from geometry_msgs.msg import PoseStamped, WrenchStamped
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState

    from ecat_arm.bag import BagReader
    from ecat_arm.nodes.hardware_cycle import clock_stamp_ns
    from ecat_arm.nodes.hardware_pacing import RecorderHold
    from ecat_arm.nodes.recorder import RecorderNode
    from ecat_arm.topics import RECORDER_PROGRESS, STATE_QOS

    monkeypatch.setenv(DELAY_ENV, str(DELAY))  # read by the writer child the recorder starts
    topics = {'/joint_states': JointState, '/ft_sensor/wrench': WrenchStamped,
              '/impedance/pose': PoseStamped}
    bag = tmp_path / 'lossless'
    recorder = RecorderNode(context=rclpy_context, parameter_overrides=[
        Parameter('bag_dir', value=str(bag)), Parameter('topics', value=list(topics)),
        Parameter('flush_period', value=0.2), Parameter('use_sim_time', value=True)])
    import rclpy
    source = rclpy.create_node('source', context=rclpy_context)
    clock = source.create_publisher(Clock, '/clock', STATE_QOS)
    pubs = {t: source.create_publisher(cls, t, STATE_QOS) for t, cls in topics.items()}
    hold = RecorderHold(LAG_NS)
    progressed = threading.Event()

    def on_progress(data: bytes) -> None:
        hold.written_t = clock_stamp_ns(data)
        progressed.set()

    source.create_subscription(Clock, RECORDER_PROGRESS, on_progress, STATE_QOS, raw=True)
    executor = SingleThreadedExecutor(context=rclpy_context)
    executor.add_node(recorder)
    executor.add_node(source)
    stop, thread = _spin_in_thread(executor)
    try:
        # Matched both ways (as the hardware's start-up gate waits): the source's writers see
        # the recorder's readers, and the recorder reports progress once its readers have
        # matched every publisher.
        _wait(lambda: all(p.get_subscription_count() == 1 for p in pubs.values()),
              'recorder subscriptions')
        _wait(lambda: hold.written_t >= 0, 'first /recorder/progress')
        sent = {t: [] for t in topics}
        for k in range(N_CYCLES):
            stamp_ns = k * H_NS
            if hold.behind(stamp_ns):
                hold.hold(time.monotonic())
                while hold.behind(stamp_ns):  # held: resumed by the recorder's progress
                    progressed.clear()
                    assert progressed.wait(30), f'no progress at t={stamp_ns} ns'
                hold.held_since = None
            tick = Clock()
            tick.clock.sec, tick.clock.nanosec = divmod(stamp_ns, 10**9)
            clock.publish(tick)
            js = JointState(name=['joint4'], position=[k * 1e-3], velocity=[0.5], effort=[k * 0.1])
            wrench = WrenchStamped()
            wrench.wrench.force.z = -20.0 - k * 1e-3
            pose = PoseStamped()
            pose.pose.position.x = k * 1e-4
            for msg in (js, wrench, pose):
                msg.header.stamp = tick.clock
            for t, msg in zip(topics, (js, wrench, pose)):
                pubs[t].publish(msg)
                sent[t].append(stamp_ns)
        _wait(lambda: recorder._writer.message_count == 3 * N_CYCLES,
              lambda: f'every message handed over ({recorder._writer.message_count}, '
                      f'holds {hold.holds}, written {hold.written_t})',
              timeout=20)
    finally:
        stop.set()
        thread.join()
        executor.shutdown()
        recorder.destroy_node()
        source.destroy_node()
    assert hold.holds > 0  # the recorder fell behind and held the source

    reader = BagReader(bag)
    assert reader.complete
    assert {t: i.count for t, i in reader.topics.items()} == {t: N_CYCLES for t in topics}
    # publish time = header stamp, and the offered QoS of the publisher
    for t in topics:
        _, publish_ns, _ = reader.raw(t)
        np.testing.assert_array_equal(np.sort(publish_ns), sent[t])
        offer = reader.topics[t].offered_qos
        # discovery carries the compatibility policies, not history/depth (as in rosbag2 bags)
        assert len(offer) == 1
        assert (offer[0]['reliability'], offer[0]['durability']) == ('reliable', 'volatile')
        assert offer[0]['deadline'] == {'sec': 9223372036, 'nsec': 854775807}
    js = reader.series('/joint_states')
    np.testing.assert_allclose(js['effort'][:, 0], np.arange(N_CYCLES) * 0.1)
    np.testing.assert_allclose(js['t'], np.array(sent['/joint_states']) * 1e-9)
    # the same content through rosbags (independent reader and deserialiser)
    store = get_typestore(Stores.ROS2_JAZZY)
    with Reader(bag) as rb:
        counts = {c.topic: c.msgcount for c in rb.connections}
        fz = [store.deserialize_cdr(raw, c.msgtype).wrench.force.z
              for c, _, raw in rb.messages() if c.topic == '/ft_sensor/wrench']
    assert counts == {t: N_CYCLES for t in topics}
    np.testing.assert_allclose(sorted(fz, reverse=True), -20.0 - np.arange(N_CYCLES) * 1e-3)


def test_a_topic_offered_best_effort_only_is_recorded_best_effort(rclpy_context, tmp_path):
    """A reliable reader would never match a best-effort writer: the recorder sees the
    publisher on the graph, unmatched, and subscribes again best effort."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_msgs.msg import String

    from ecat_arm.bag import BagReader
    from ecat_arm.nodes.recorder import RecorderNode

    bag = tmp_path / 'best_effort'
    recorder = RecorderNode(context=rclpy_context, parameter_overrides=[
        Parameter('bag_dir', value=str(bag)),
        Parameter('topics', value=['/chatter:std_msgs/msg/String'])])
    source = rclpy.create_node('talker', context=rclpy_context)
    pub = source.create_publisher(String, '/chatter', QoSProfile(
        depth=100, reliability=ReliabilityPolicy.BEST_EFFORT))
    executor = SingleThreadedExecutor(context=rclpy_context)
    executor.add_node(recorder)
    stop, thread = _spin_in_thread(executor)
    try:
        _wait(lambda: pub.get_subscription_count() == 1, 'a best-effort match of the recorder')
        for k in range(50):
            pub.publish(String(data=f'hello {k}'))
            time.sleep(0.002)  # best effort on loopback: paced, not a burst into the history
        _wait(lambda: recorder._writer.message_count >= 40, 'messages handed over', 20)
    finally:
        stop.set()
        thread.join()
        executor.shutdown()
        recorder.destroy_node()
        source.destroy_node()
    reader = BagReader(bag)
    info = reader.topics['/chatter']
    assert info.count >= 40 and info.offered_qos[0]['reliability'] == 'best_effort'
