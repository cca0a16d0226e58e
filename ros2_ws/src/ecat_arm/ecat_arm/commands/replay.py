"""``ecat-arm replay BAG [--rate R] [--loop] [--topics T ...]``: republish a bag.

What ``ros2 bag play --clock`` does: every message is published again as the serialized bytes
that were recorded, on a publisher with the QoS its original publishers offered (the recorded
``offered_qos_profiles``; several different offers fall back to reliable/volatile), paced by the
recorded log times divided by ``--rate``. ``/clock`` carries the bag's time: the recorded
``/clock`` messages when the bag has them, else a rosgraph_msgs/Clock of the current log time
every ``1/--clock-rate`` s of bag time, so nodes with ``use_sim_time`` follow the replay.

``--foxglove [HOST:]PORT`` serves the replay to Foxglove as a run's live view (the ``foxglove``
node in this process, on the replay's clock), with the robot the bag's hardware parameters
describe.
"""
from __future__ import annotations

import argparse
import time
from typing import Any

from ecat_arm.cli import UsageError

CLOCK_TOPIC = '/clock'
REPLAY_DEPTH = 100
_MATCH_SETTLE = 0.25  # s after the readers are matched, before the first message


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument('bag', help='bag directory or .mcap file')
    p.add_argument('--rate', type=float, default=1.0, help='playback speed factor (default 1)')
    p.add_argument('--loop', action='store_true', help='start again at the end, until Ctrl-C')
    p.add_argument('--topics', nargs='+', metavar='T', help='replay only these topics')
    p.add_argument('--clock-rate', type=float, default=100.0,
                   help='Hz of bag time at which /clock is published when the bag has none')
    p.add_argument('--wait', type=float, default=0.5,
                   help='seconds to wait for discovery: playing starts as soon as every topic '
                        'has a subscriber, or when they are over (default 0.5)')
    from ecat_arm.commands.run import add_foxglove_argument
    add_foxglove_argument(p)


def qos_from_offers(offers: list[dict[str, Any]]) -> Any:
    """The QoS to publish with: the recorded offer when all publishers offered the same
    compatibility policies, else reliable/volatile (what rosbag2 falls back to). History is
    always keep-last ``REPLAY_DEPTH``: discovery does not carry history and depth, so bags
    record them as unknown/0."""
    from rclpy.duration import Duration
    from rclpy.qos import (
        DurabilityPolicy,
        HistoryPolicy,
        LivelinessPolicy,
        QoSProfile,
        ReliabilityPolicy,
    )

    keys = ('reliability', 'durability', 'deadline', 'liveliness', 'liveliness_lease_duration')
    if not offers or any(tuple(o.get(k) for k in keys) != tuple(offers[0].get(k) for k in keys)
                         for o in offers):
        return QoSProfile(depth=REPLAY_DEPTH)
    o = offers[0]

    def duration(d: Any) -> Duration:
        return Duration(seconds=int(d['sec']), nanoseconds=int(d['nsec']))

    def policy(enum: Any, name: str) -> Any:
        for member in enum:
            if member.short_key == name:
                return member
        raise UsageError(f'recorded QoS policy {name!r} is unknown')

    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=max(REPLAY_DEPTH, int(o['depth'])),
        reliability=policy(ReliabilityPolicy, o['reliability']),
        durability=policy(DurabilityPolicy, o['durability']),
        deadline=duration(o['deadline']), lifespan=duration(o['lifespan']),
        liveliness=policy(LivelinessPolicy, o['liveliness']),
        liveliness_lease_duration=duration(o['liveliness_lease_duration']),
        avoid_ros_namespace_conventions=bool(o['avoid_ros_namespace_conventions']))


def run(args: argparse.Namespace) -> int:
    if not args.rate > 0:
        raise UsageError(f'--rate must be positive, got {args.rate}')
    if not args.clock_rate > 0:
        raise UsageError(f'--clock-rate must be positive, got {args.clock_rate}')
    if args.wait < 0:
        raise UsageError(f'--wait must not be negative, got {args.wait}')
    from ecat_arm.bag import BagReader
    from ecat_arm.commands.run import foxglove_address
    live = foxglove_address(args)
    try:
        reader = BagReader(args.bag)
        robot = _robot(reader) if live is not None else None
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    topics = reader.topics
    selected = list(args.topics) if args.topics else [t for t in topics if topics[t].count]
    missing = [t for t in selected if t not in topics]
    if missing:
        raise UsageError(f'{args.bag}: no topic {", ".join(missing)} in the bag '
                         f'(topics: {", ".join(topics)})')
    messages = list(reader.messages(selected))
    if not messages:
        raise UsageError(f'{args.bag}: no messages on {", ".join(selected)}')

    import rclpy
    from rclpy.duration import Duration
    from rosgraph_msgs.msg import Clock

    from ecat_arm.nodes.recorder import message_class

    rclpy.init()  # Jazzy's rclpy.init is no context manager
    node = rclpy.create_node('replay')
    viewer = None
    try:
        if live is not None and robot is not None:
            viewer = _LiveView(live, robot)
        publishers = {t: node.create_publisher(message_class(topics[t].type), t,
                                               qos_from_offers(topics[t].offered_qos))
                      for t in selected}
        own_clock = None
        if CLOCK_TOPIC not in selected:
            own_clock = node.create_publisher(Clock, CLOCK_TOPIC, 10)
        waiting = [*publishers.values(), *([own_clock] if own_clock is not None else [])]
        deadline = time.monotonic() + args.wait
        while (time.monotonic() < deadline
               and not all(p.get_subscription_count() for p in waiting)):
            time.sleep(0.02)
        if all(p.get_subscription_count() for p in waiting):
            # Matching is asynchronous on both sides: a reader that our writer has matched may
            # not have matched the writer yet, and would drop the first messages.
            time.sleep(_MATCH_SETTLE)
        clock_step = int(1e9 / args.clock_rate)
        while True:
            _play(messages, publishers, own_clock, args.rate, clock_step)
            if not args.loop:
                break
        for publisher in publishers.values():  # let reliable readers get the tail before exit
            publisher.wait_for_all_acked(Duration(seconds=2))
    except ValueError as exc:  # the live view could not start
        raise UsageError(str(exc)) from None
    finally:
        if viewer is not None:
            viewer.close()
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


def _robot(reader: Any) -> tuple[str, list[str]]:
    """The URDF and joints of the recorded run: the live view's own when it had one, else the
    hardware parameters' (the default arm for a bag without them)."""
    from ecat_arm_core.hardware import robot_description
    params = reader.run_info().run_parameters

    def section(name: str) -> dict[str, Any]:
        return (params.get(name) or {}).get('ros__parameters') or {}

    live = section('foxglove')
    if live.get('robot_description'):
        return str(live['robot_description']), [str(j) for j in live.get('urdf_joints') or []]
    urdf, joints = robot_description(section('hardware'))
    return urdf, list(joints)


class _LiveView:
    """The ``foxglove`` node of the replay, spun in a thread of its own."""

    def __init__(self, address: tuple[str, int], robot: tuple[str, list[str]]) -> None:
        import threading

        from rclpy.executors import SingleThreadedExecutor
        from rclpy.parameter import Parameter

        from ecat_arm.nodes.foxglove import FoxgloveNode
        host, port = address
        self.node = FoxgloveNode(parameter_overrides=[
            Parameter('host', value=host), Parameter('port', value=port),
            Parameter('robot_description', value=robot[0]),
            Parameter('urdf_joints', value=robot[1] or ['']),
            Parameter('nodes', value=['replay']), Parameter('use_sim_time', value=True)])
        self._executor = SingleThreadedExecutor()
        self._executor.add_node(self.node)
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        from rclpy.executors import ExternalShutdownException
        try:
            self._executor.spin()
        except ExternalShutdownException:
            pass

    def close(self) -> None:
        self._executor.shutdown()
        self._thread.join(timeout=5.0)
        self.node.destroy_node()


def _play(messages: list[Any], publishers: dict[str, Any], own_clock: Any, rate: float,
          clock_step: int) -> None:
    from rosgraph_msgs.msg import Clock

    start_ns = messages[0].log_time_ns
    wall0 = time.monotonic()
    next_clock = start_ns
    for m in messages:
        delay = wall0 + (m.log_time_ns - start_ns) * 1e-9 / rate - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        if own_clock is not None and m.log_time_ns >= next_clock:
            stamp = Clock()
            stamp.clock.sec, stamp.clock.nanosec = divmod(m.log_time_ns, 1_000_000_000)
            own_clock.publish(stamp)
            next_clock = m.log_time_ns + clock_step
        publishers[m.topic].publish(m.data)
