"""``recorder``: every topic of the graph into a rosbag2 MCAP bag, as ``ros2 bag record -s mcap``.

Subscriptions are raw (serialized bytes, never deserialized), reliable and ``queue_depth`` deep,
so nothing is lost at 1 kHz; a topic whose publishers all offer best effort is re-subscribed best
effort (a reliable request would not match them). The callback creates the topic's channel on
its first message, with the QoS its publishers offer (``get_publishers_info_by_topic``), and
hands each message to a :class:`~ecat_arm.bag.writer_process.WriterProcess`: the MCAP writing
runs in a child process, off the core of a composed graph's 1 kHz loop, and the hand-off is a
few microseconds of the callback, with no thread of the recorder's own competing with the
cycle for the interpreter:

- log time = receive time on the node's clock (simulated time under ``use_sim_time``, like
  ``ros2 bag record --use-sim-time``),
- publish time = the message's own stamp (the first 8 bytes after the 4-byte CDR header for
  types that start with a Header or a Time), else the log time.

Every ``progress_period`` of simulated time the recorder publishes ``/recorder/progress``
(rosgraph_msgs/Clock): the stamp of the last message it has handed over (its log time if it has
no stamp or a later one, e.g. /rosout's wall-clock stamps). Not the log time alone: that is the
clock when the callback took the message, and a recorder whose executor fell behind takes old
messages under a new clock (its time source keeps only the newest /clock), which would report
it further than it is. The lock-step hardware holds the bus while that lags too far behind
(``recorder_max_lag``), so a recorder in a process of its own that falls behind (a loaded
machine) makes the run slower, never lossy.

The experiment definition, every node's resolved parameters and the git revision go into the
bag at start (metadata record and attachments, see
:meth:`~ecat_arm.bag.writer.Rosbag2McapWriter.add_run_info`).
Chunks are flushed every ``flush_period`` s, and a killed recorder's writer process finalises
what it was handed, so a killed recorder loses at most its last batch of messages. On
Ctrl-C, SIGTERM or external shutdown the bag is finalised (:meth:`RecorderNode.close`). A write
error (disk full), during the run or when the bag is finalised, stops the recording with an
error log and exit code 1 (a composed graph's process ends 1 too); the bag written so far stays
readable.
"""
from __future__ import annotations

import importlib
import sys
import time
from typing import Any

from rclpy.clock import Clock as RosClock
from rclpy.clock_type import ClockType
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.task import Future
from rosgraph_msgs.msg import Clock

from ecat_arm.bag.interfaces import header_stamp_ns, split_type_name, starts_with_stamp
from ecat_arm.bag.writer import BagWriteError
from ecat_arm.bag.writer_process import WriterProcess
from ecat_arm.nodes.hardware_cycle import clock_message
from ecat_arm.runtime.node_runtime import run_node
from ecat_arm.runtime.parameter_binding import ParameterBinding
from ecat_arm.topics import GRAPH_TOPICS, RECORDER_PROGRESS
from ecat_arm_core.parameters import ParamSpec

PARAMETERS: tuple[ParamSpec, ...] = (
    ParamSpec('bag_dir', '', 'output bag directory (must not exist or be empty); the run is '
              'named after its last component; empty: bags/recording_<date-time>',
              read_only=True),
    ParamSpec('topics', list(GRAPH_TOPICS), 'topics to record: "name" (type known or '
              'discovered from the graph) or "name:pkg/msg/Type"', read_only=True, item_type=str),
    ParamSpec('flush_period', 1.0, 'longest time [s, wall clock] a received message stays '
              'unwritten (what a killed recorder can lose)', low=0.05, high=60.0, read_only=True),
    ParamSpec('queue_depth', 1000, 'subscription history depth (keep last)', low=1, high=100000,
              read_only=True),
    ParamSpec('progress_period', 0.05, 'simulated time (s) between /recorder/progress messages '
              '(how far the bag is written; the lock-step hardware waits on it); 0: none',
              low=0.0, high=10.0, read_only=True),
    ParamSpec('experiment', '', 'experiment definition (YAML text) stored in the bag',
              read_only=True),
    ParamSpec('run_parameters', '', "every node's resolved parameters (YAML text) stored in "
              'the bag', read_only=True),
    ParamSpec('git_revision', '', 'source revision stored in the bag', read_only=True),
)
_DISCOVERY_PERIOD = 0.5  # s between looks at the graph for new publishers and their QoS
_HAND_OFF_PERIOD = 0.02  # s (wall clock) a partial batch may wait for the writer process


def parse_topic_entry(entry: str) -> tuple[str, str | None]:
    """``'/x'`` → ``('/x', known type or None)``; ``'/x:pkg/msg/T'`` → ``('/x', 'pkg/msg/T')``."""
    name, _, type_name = entry.partition(':')
    if not name.startswith('/'):
        raise ValueError(f'topics: {entry!r} must start with / (absolute topic name)')
    if type_name:
        split_type_name(type_name)
        return name, type_name
    return name, GRAPH_TOPICS.get(name)


def qos_to_dict(profile: QoSProfile) -> dict[str, object]:
    """An rclpy QoS profile in rosbag2's version-9 metadata form."""
    def duration(d: Any) -> dict[str, int]:
        sec, nsec = divmod(int(d.nanoseconds), 1_000_000_000)
        return {'sec': sec, 'nsec': nsec}

    return {
        'history': profile.history.short_key, 'depth': int(profile.depth),
        'reliability': profile.reliability.short_key,
        'durability': profile.durability.short_key,
        'deadline': duration(profile.deadline), 'lifespan': duration(profile.lifespan),
        'liveliness': profile.liveliness.short_key,
        'liveliness_lease_duration': duration(profile.liveliness_lease_duration),
        'avoid_ros_namespace_conventions': bool(profile.avoid_ros_namespace_conventions),
    }


def message_class(type_name: str) -> Any:
    package, name = split_type_name(type_name)
    try:
        return getattr(importlib.import_module(f'{package}.msg'), name)
    except (ImportError, AttributeError):
        raise ValueError(f'message type {type_name} is not installed') from None


class _Topic:
    __slots__ = ('name', 'type_name', 'stamped', 'channel', 'subscription', 'best_effort')

    def __init__(self, name: str, type_name: str) -> None:
        self.name = name
        self.type_name = type_name
        self.stamped = starts_with_stamp(type_name)
        self.channel: int | None = None
        self.subscription: Any = None
        self.best_effort = False


class RecorderNode(Node):
    """The recorder; ``**kwargs`` go to :class:`rclpy.node.Node` (context, overrides, ...)."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('recorder', **kwargs)
        self.params = ParameterBinding(self, PARAMETERS)
        values = self.params.values
        self.finished: Future = Future()
        wanted = [parse_topic_entry(str(e)) for e in values['topics']]
        if len({name for name, _ in wanted}) != len(wanted):
            raise ValueError('recorder: topics lists a topic twice')
        bag_dir = str(values['bag_dir']) or time.strftime('bags/recording_%Y%m%d-%H%M%S')
        self._writer = WriterProcess(bag_dir, flush_period=float(values['flush_period']))
        self._writer.add_run_info(experiment=str(values['experiment']),
                                  run_parameters=str(values['run_parameters']),
                                  git_revision=str(values['git_revision']))
        self._depth = int(values['queue_depth'])
        self._topics: dict[str, _Topic] = {}
        self._untyped = [name for name, type_name in wanted if type_name is None]
        # The clock's own time point, not Clock.now(): that builds a Time per message, ~5 us
        # each, at ~15 messages per 1 ms cycle (the clock lives as long as the node).
        self._now = self.get_clock().handle.get_now
        self._running = True
        self._closed = False
        self._progress_ns = int(round(float(values['progress_period']) * 1e9))
        self._next_progress = 0
        self._progress = self.create_publisher(Clock, RECORDER_PROGRESS, 10)
        self._matched = False
        self._written_ns = -1  # stamp (or log time) of the last message handed over
        for name, type_name in wanted:
            if type_name is not None:
                self._subscribe(_Topic(name, type_name))
        self.create_timer(_DISCOVERY_PERIOD, self._discover)
        wall = RosClock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(_HAND_OFF_PERIOD, self._hand_off, clock=wall)
        if self._progress_ns:
            self.create_timer(0.05, self._tick_progress, clock=wall)
        self.get_logger().info(f'recording {len(wanted)} topics to {self._writer.bag_dir}')

    @property
    def bag_dir(self) -> Any:
        return self._writer.bag_dir

    @property
    def write_error(self) -> BagWriteError | None:
        """The write error that stopped the recording (during the run or when the bag was
        finalised), if any: the bag is then cut short."""
        return self._writer.error

    # -- subscriptions -------------------------------------------------------------------------

    def _subscribe(self, topic: _Topic, best_effort: bool = False) -> None:
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=self._depth,
                         reliability=(ReliabilityPolicy.BEST_EFFORT if best_effort
                                      else ReliabilityPolicy.RELIABLE),
                         durability=DurabilityPolicy.VOLATILE)
        now = self._now
        record = self._record

        def on_message(data: bytes) -> None:
            record(topic, data, now().nanoseconds)

        if topic.subscription is not None:
            self.destroy_subscription(topic.subscription)
        topic.subscription = self.create_subscription(
            message_class(topic.type_name), topic.name, on_message, qos, raw=True)
        topic.best_effort = best_effort
        self._topics[topic.name] = topic

    def _discover(self) -> None:
        """Subscribe to topics whose type the graph now tells; match best-effort publishers."""
        if self._untyped:
            types = dict(self.get_topic_names_and_types())
            for name in list(self._untyped):
                if types.get(name):
                    self._untyped.remove(name)
                    self._subscribe(_Topic(name, types[name][0]))
        for topic in list(self._topics.values()):
            # A matched publisher offers reliable (or the topic is best effort already): the
            # graph need not be asked, which costs milliseconds per look at a full graph.
            if topic.best_effort or topic.subscription.get_publisher_count() > 0 \
                    or self.count_publishers(topic.name) == 0:
                continue
            offers = self.get_publishers_info_by_topic(topic.name)
            if offers and all(o.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT
                              for o in offers):
                self.get_logger().warning(f'{topic.name}: publishers offer best effort only; '
                                          'recording it best effort (messages may be lost)')
                self._subscribe(topic, best_effort=True)

    # -- writing -------------------------------------------------------------------------------

    def _offered_qos(self, topic: str) -> list[dict[str, object]]:
        """The publishers' offered QoS; none known once the context is shut down (SIGINT
        shuts it down before close() adds the topics that never got a message)."""
        try:
            infos = self.get_publishers_info_by_topic(topic)
        except Exception:  # rclpy's RCLError: the graph can no longer be asked
            return []
        return [qos_to_dict(o.qos_profile) for o in infos]

    def _record(self, topic: _Topic, data: bytes, log_ns: int) -> None:
        """Hand one message to the writer process (its channel created on the first)."""
        if not self._running:
            return
        writer = self._writer
        try:
            if topic.channel is None:
                topic.channel = writer.add_topic(topic.name, topic.type_name,
                                                 self._offered_qos(topic.name))
            stamp = header_stamp_ns(data) if topic.stamped else None
            publish_ns = log_ns if stamp is None else stamp
            writer.write(topic.channel, data, log_ns, publish_ns, exact=True)  # from DDS
        except BagWriteError as exc:
            self._fail(exc)
            return
        except ValueError as exc:  # a malformed message: keep recording the others
            self.get_logger().error(f'{topic.name}: message not recorded: {exc}')
            return
        written = writer.handed_over_ns
        self._written_ns = written
        if self._progress_ns and written >= self._next_progress and self._matched:
            self._next_progress = written + self._progress_ns
            self._report_progress(written)

    def _hand_off(self) -> None:
        """Send the partial batch: a message waits at most ``_HAND_OFF_PERIOD`` (wall clock)
        for the writer process, also when the graph is idle."""
        if not self._running:
            return
        try:
            self._writer.flush_if_due()
        except BagWriteError as exc:
            self._fail(exc)
            return
        self._written_ns = self._writer.handed_over_ns

    def _tick_progress(self) -> None:
        """Progress on the wall clock, 20 times a second: none until every subscription has
        matched every publisher the graph knows on its topic (the hardware starts cycle 0 only
        then, so no reader that has not matched its writer yet misses a message), then what
        is written so far (also when nothing new arrives, e.g. while the bus is held)."""
        if not self._matched:
            if self._untyped:
                return
            for topic in self._topics.values():
                sub = topic.subscription
                if sub is not None and sub.get_publisher_count() < self.count_publishers(
                        topic.name):
                    return
            self._matched = True
            self._add_channels()
        self._report_progress(max(self._written_ns, 0))

    def _add_channels(self) -> None:
        """The channels of every topic with publishers, before its first message: a topic's
        first message would otherwise wait for the writer process and the graph's QoS in the
        middle of a cycle (milliseconds for each topic, at cycle 0)."""
        try:
            for topic in self._topics.values():
                sub = topic.subscription
                if topic.channel is None and sub is not None and sub.get_publisher_count():
                    topic.channel = self._writer.add_topic(topic.name, topic.type_name,
                                                           self._offered_qos(topic.name))
        except BagWriteError as exc:
            self._fail(exc)

    def _report_progress(self, log_ns: int) -> None:
        try:
            self._progress.publish(clock_message(log_ns))
        except Exception:  # rclpy's RCLError: the context is shutting down, nobody waits now
            pass

    def _fail(self, exc: BagWriteError) -> None:
        self.get_logger().error(str(exc))
        self._running = False
        if not self.finished.done():
            self.finished.set_result(1)  # the spin loop looks at it at least every 50 ms

    # -- closing -------------------------------------------------------------------------------

    def close(self) -> None:
        """Write what is queued, add the topics that never got a message, finalise the bag."""
        if self._closed:
            return
        self._closed = True
        for topic in self._topics.values():
            if topic.subscription is not None:
                self.destroy_subscription(topic.subscription)
                topic.subscription = None
        self._running = False
        failed_before = self._writer.error is not None
        try:
            for topic in self._topics.values():
                if topic.channel is None and self._writer.error is None:
                    topic.channel = self._writer.add_topic(topic.name, topic.type_name,
                                                           self._offered_qos(topic.name))
            self._writer.close()
        except BagWriteError as exc:
            if not failed_before:
                self._say(str(exc), error=True)
            return
        counts = self._writer.topic_counts
        self._say(f'bag {self._writer.bag_dir}: {sum(counts.values())} messages '
                  f'on {sum(1 for c in counts.values() if c)} topics')

    def _say(self, text: str, error: bool = False) -> None:
        """Log, also after a shutdown of the context (when /rosout can no longer be used)."""
        if self.context.ok():
            (self.get_logger().error if error else self.get_logger().info)(text)
        else:
            print(f'[recorder] {text}', file=sys.stderr)

    def destroy_node(self) -> None:
        self.close()
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    nodes: list[RecorderNode] = []

    def create() -> RecorderNode:
        nodes.append(RecorderNode())
        return nodes[0]

    code = run_node(create, args)
    # A write error when the bag is finalised (after a stop) fails the process too.
    return 1 if code == 0 and nodes and nodes[0].write_error is not None else code


if __name__ == '__main__':
    raise SystemExit(main())
