"""The recorder in-process: lossless at a high rate, offered QoS and stamps recorded, the bag
read back identically by rosbags and mcap_ros2."""
from __future__ import annotations

import threading
import time

import numpy as np
import pytest

pytestmark = pytest.mark.ros

N_MESSAGES = 1500


def _spin_in_thread(executor):
    stop = threading.Event()

    def loop():
        while not stop.is_set():
            executor.spin_once(timeout_sec=0.05)

    thread = threading.Thread(target=loop, daemon=True)
    thread.start()
    return stop, thread


def _wait(predicate, timeout=10.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.02)
    return False


def test_recorder_loses_no_message_of_three_topics_at_high_rate(rclpy_context, tmp_path):
    from geometry_msgs.msg import PoseStamped, WrenchStamped
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore
    from sensor_msgs.msg import JointState

    from ecat_arm.bag import BagReader
    from ecat_arm.nodes.recorder import RecorderNode

    topics = {'/joint_states': JointState, '/ft_sensor/wrench': WrenchStamped,
              '/impedance/pose': PoseStamped}
    bag = tmp_path / 'lossless'
    recorder = RecorderNode(context=rclpy_context, parameter_overrides=[
        Parameter('bag_dir', value=str(bag)), Parameter('topics', value=list(topics)),
        Parameter('flush_period', value=0.2)])
    import rclpy
    source = rclpy.create_node('source', context=rclpy_context)
    qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)  # as STATE_QOS
    pubs = {t: source.create_publisher(cls, t, qos) for t, cls in topics.items()}
    executor = SingleThreadedExecutor(context=rclpy_context)
    executor.add_node(recorder)
    stop, thread = _spin_in_thread(executor)
    try:
        assert _wait(lambda: all(p.get_subscription_count() == 1 for p in pubs.values()))
        sent = {t: [] for t in topics}
        start = time.monotonic()
        for k in range(N_MESSAGES):
            stamp_ns = 1_000_000_000 + k * 1_000_000
            js = JointState(name=['joint4'], position=[k * 1e-3], velocity=[0.5], effort=[k * 0.1])
            wrench = WrenchStamped()
            wrench.wrench.force.z = -20.0 - k * 1e-3
            pose = PoseStamped()
            pose.pose.position.x = k * 1e-4
            for msg in (js, wrench, pose):
                msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 10**9)
            for t, msg in zip(topics, (js, wrench, pose)):
                pubs[t].publish(msg)
                sent[t].append(stamp_ns)
            if k % 5 == 4:
                # bursts of 15 messages, like 5 bus cycles of the graph; back-to-back bursts of
                # hundreds overflow Fast DDS's shared-memory queues before any reader runs
                time.sleep(0.002)
        rate = 3 * N_MESSAGES / (time.monotonic() - start)
        assert _wait(lambda: recorder._writer.message_count == 3 * N_MESSAGES, timeout=20)
    finally:
        stop.set()
        thread.join()
        executor.shutdown()
        recorder.destroy_node()
        source.destroy_node()
    assert rate > 2000

    reader = BagReader(bag)
    assert reader.complete
    assert {t: i.count for t, i in reader.topics.items()} == {t: N_MESSAGES for t in topics}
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
    np.testing.assert_allclose(js['effort'][:, 0], np.arange(N_MESSAGES) * 0.1)
    np.testing.assert_allclose(js['t'], np.array(sent['/joint_states']) * 1e-9)
    # the same content through rosbags (independent reader and deserialiser)
    store = get_typestore(Stores.ROS2_JAZZY)
    with Reader(bag) as rb:
        counts = {c.topic: c.msgcount for c in rb.connections}
        fz = [store.deserialize_cdr(raw, c.msgtype).wrench.force.z
              for c, _, raw in rb.messages() if c.topic == '/ft_sensor/wrench']
    assert counts == {t: N_MESSAGES for t in topics}
    np.testing.assert_allclose(sorted(fz, reverse=True), -20.0 - np.arange(N_MESSAGES) * 1e-3)
