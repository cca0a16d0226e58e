"""``foxglove``: the live view of a running graph, as a Foxglove WebSocket server.

The node serves :class:`~ecat_arm.live_server.LiveServer` on ``host:port`` (docs/design.md §10):

- **Topics.** Every topic of ``topics`` is advertised from the start. A raw subscription of a
  topic exists only while a client is subscribed to it (checked every ``_WATCH_PERIOD`` of wall
  time), so an unwatched topic costs the graph nothing; its messages go to the server as the
  bytes they were published as, logged at their header stamp (the receive time on the node's
  clock when they have none). A subscription is reliable and ``queue_depth`` deep: a client
  falling behind never slows the graph (the publishers keep the last ``depth`` only).
- **Robot.** ``/robot_description``: ``robot_description`` (the hardware's URDF with the tool,
  built by the launcher from the hardware parameters; empty: the default arm's). The links'
  transforms (:mod:`ecat_arm_core.link_frames`) of ``/joint_states`` positions, every
  ``transforms_period`` of the stamps, while a client watches them.
- **Time.** The node clock (sim time in a graph), 20 times a second.
- **Parameters.** Every parameter of the nodes of ``nodes`` (empty: every other node the graph
  shows), as ``/node_name.param``: read at start through each node's parameter services, kept
  current from ``/parameter_events`` (and pushed to the clients that subscribed to them). A set
  goes to the node's own ``set_parameters`` service, so the node validates it; a refusal comes
  back as an error status with the node's reason, and the parameter keeps its value.
- **Services.** ``/hardware/enable``, ``/hardware/disable``, ``/hardware/reset_faults``
  (std_srvs/Trigger), called on the hardware.

The server's callbacks wait (at most ``_CALL_TIMEOUT``) for the node's answers in the server's
thread; the node's executor keeps spinning meanwhile. Port in use or an invalid address: exit 2.
"""
from __future__ import annotations

import threading
import time
from collections.abc import Callable, Sequence
from typing import Any

from rcl_interfaces.msg import ParameterEvent
from rcl_interfaces.msg import ParameterType as RosType
from rclpy.clock import Clock as RosClock
from rclpy.clock_type import ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter, parameter_value_to_python
from rclpy.parameter_client import AsyncParameterClient
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message, serialize_message
from rclpy.task import Future
from std_msgs.msg import String
from std_srvs.srv import Trigger

from ecat_arm.bag.interfaces import header_stamp_ns, starts_with_stamp
from ecat_arm.joint_state_codec import JointStateCodec
from ecat_arm.live_server import (
    DEFAULT_HOST,
    DEFAULT_PORT,
    ROBOT_DESCRIPTION,
    TRANSFORMS,
    LiveServer,
    ParameterValue,
    ServiceSpec,
)
from ecat_arm.nodes.recorder import message_class, parse_topic_entry
from ecat_arm.runtime.node_runtime import run_node
from ecat_arm.runtime.parameter_binding import ParameterBinding
from ecat_arm.topics import GRAPH_TOPICS, JOINT_STATES, PARAMETER_EVENTS
from ecat_arm_core.hardware import robot_description
from ecat_arm_core.link_frames import LinkFrames
from ecat_arm_core.parameters import ParamSpec, joint_names

PARAMETERS: tuple[ParamSpec, ...] = (
    ParamSpec('host', DEFAULT_HOST, 'address the server listens on', read_only=True),
    ParamSpec('port', DEFAULT_PORT, 'TCP port of the server (0: any free port)', low=0,
              high=65535, read_only=True),
    ParamSpec('topics', [t for t in GRAPH_TOPICS if t != PARAMETER_EVENTS],
              'topics offered to clients ("name:pkg/msg/Type" or a graph topic name)',
              read_only=True, item_type=str),
    ParamSpec('nodes', [], 'nodes whose parameters are offered (empty: every other node)',
              read_only=True, item_type=str),
    ParamSpec('robot_description', '', 'URDF text of the robot (empty: the default arm with '
              'its tool)', read_only=True),
    ParamSpec('urdf_joints', [], 'URDF joints of joint1 … joint7 (empty: the revolute joints '
              'in URDF order)', read_only=True, item_type=str),
    ParamSpec('transforms_period', 0.02, 'time between link transforms (s, message stamps)',
              low=0.001, high=10.0),
    ParamSpec('queue_depth', 100, 'depth of each subscription', low=1, high=10000,
              read_only=True),
)
_WATCH_PERIOD = 0.1   # s (wall clock) between looks at what clients subscribe to
_TIME_PERIOD = 0.05   # s (wall clock) between time messages
_CALL_TIMEOUT = 5.0   # s a client's parameter set or service call waits for the node
_HARDWARE_SERVICES = ('enable', 'disable', 'reset_faults')


def _python(value: Any) -> ParameterValue:
    out = parameter_value_to_python(value)
    return list(out) if isinstance(out, (tuple, list)) or hasattr(out, 'tolist') else out


def _coerce(value: ParameterValue, type_id: int) -> ParameterValue:
    """A client's JSON value as the parameter's declared type (400 for a double: 400.0)."""
    if type_id == RosType.PARAMETER_DOUBLE and isinstance(value, int) \
            and not isinstance(value, bool):
        return float(value)
    if type_id == RosType.PARAMETER_DOUBLE_ARRAY and isinstance(value, list):
        return [float(v) if isinstance(v, int) and not isinstance(v, bool) else v
                for v in value]
    return value


def _wait(future: Future, what: str) -> Any:
    """The result of a future the executor completes (polled: a done callback would run as a
    task of the executor, which the lean executor does not run)."""
    deadline = time.monotonic() + _CALL_TIMEOUT
    while not future.done():
        if time.monotonic() > deadline:
            raise TimeoutError(f'{what} did not answer within {_CALL_TIMEOUT:g} s')
        time.sleep(0.001)
    return future.result()


class GraphParameters:
    """The graph's parameters as ``/node.param`` (the ParameterStore of the live server),
    mirrored from the nodes' parameter services and ``/parameter_events``."""

    def __init__(self, node: Node, nodes: Sequence[str]) -> None:
        self._node = node
        self._fixed = [n for n in nodes if n]
        self._lock = threading.Lock()
        self._values: dict[str, tuple[ParameterValue, int]] = {}
        self._clients: dict[str, AsyncParameterClient] = {}
        self._pending: dict[str, tuple[Future, list[str] | None]] = {}  # listing, then values
        self._read: set[str] = set()
        self.on_change: Any = None   # callable([(name, value)]) for values that changed

    def watch(self) -> None:
        """Go on reading the nodes not read yet: list a node's parameters, then get them
        (executor thread; each step when the previous one's answer is in)."""
        names = self._fixed or [n for n, ns in self._node.get_node_names_and_namespaces()
                                if ns == '/' and n != self._node.get_name()]
        for name in names:
            if name in self._read:
                continue
            client = self._clients.get(name)
            if client is None:  # kept: rclpy's parameter client cannot be destroyed
                client = self._clients[name] = AsyncParameterClient(self._node, name)
            pending = self._pending.get(name)
            if pending is None:
                if client.services_are_ready():
                    self._pending[name] = (client.list_parameters(), None)
            elif pending[0].done():
                future, listed = pending
                if listed is None:
                    listed = sorted(future.result().result.names)
                    self._pending[name] = (client.get_parameters(listed), listed)
                else:
                    self._got(name, listed, list(future.result().values))

    def _got(self, node: str, names: list[str], values: list[Any]) -> None:
        with self._lock:
            for name, value in zip(names, values):
                if value.type != RosType.PARAMETER_NOT_SET:
                    self._values[f'/{node}.{name}'] = (_python(value), value.type)
        del self._pending[node]
        self._read.add(node)

    def event(self, event: ParameterEvent) -> None:
        """Take a /parameter_events message of a node read here."""
        node = event.node.lstrip('/')
        if node not in self._read:
            return
        changed = []
        with self._lock:
            for p in (*event.new_parameters, *event.changed_parameters):
                key = f'/{node}.{p.name}'
                value = _python(p.value)
                self._values[key] = (value, p.value.type)
                changed.append((key, value))
            for p in event.deleted_parameters:
                self._values.pop(f'/{node}.{p.name}', None)
        if changed and self.on_change is not None:
            self.on_change(changed)

    def get(self, names: Sequence[str]) -> list[tuple[str, ParameterValue]]:
        with self._lock:
            if not names:
                return [(k, v[0]) for k, v in sorted(self._values.items())]
            return [(k, self._values[k][0]) for k in names if k in self._values]

    def set(self, name: str, value: ParameterValue) -> str | None:
        node, _, param = name.lstrip('/').partition('.')
        with self._lock:
            known = self._values.get(name)
        client = self._clients.get(node)
        if known is None or client is None or node not in self._read:
            return f'no parameter {name} (names are /node_name.parameter)'
        try:
            parameter = Parameter(param, value=_coerce(value, known[1]))
        except TypeError as exc:
            return f'unsupported value {value!r}: {exc}'
        try:
            result = _wait(client.set_parameters([parameter]), node).results[0]
        except TimeoutError as exc:
            return str(exc)
        if not result.successful:
            return str(result.reason)
        with self._lock:  # taken: the reply holds it before /parameter_events says so
            self._values[name] = (parameter.value, known[1])
        return None


class FoxgloveNode(Node):
    """The ``foxglove`` node (see module docstring)."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('foxglove', **kwargs)
        self._period_ns = 0
        self._next_transforms = 0
        self.params = ParameterBinding(self, PARAMETERS, on_change=self._on_params)
        values = self.params.values
        self.finished: Future = Future()  # never set: the node runs until the graph stops
        self._topics: dict[str, str] = {}
        for entry in values['topics']:
            name, type_name = parse_topic_entry(str(entry))  # the recorder's form
            if type_name is None:
                raise ValueError(f'foxglove: the type of topic {name} is unknown '
                                 '(give it as name:pkg/msg/Type)')
            self._topics[name] = type_name
        self._depth = int(values['queue_depth'])
        self._graph_params = GraphParameters(self, [str(n) for n in values['nodes']])
        self._hardware_clients = {s: self.create_client(Trigger, f'/hardware/{s}')
                                  for s in _HARDWARE_SERVICES}
        try:
            self.live = LiveServer(
                str(values['host']), int(values['port']), parameters=self._graph_params,
                services=[ServiceSpec(f'/hardware/{s}', 'std_srvs/srv/Trigger',
                                      self._trigger(s)) for s in _HARDWARE_SERVICES])
        except RuntimeError as exc:  # the SDK's bind error
            raise ValueError(f'foxglove: cannot serve on {values["host"]}:{values["port"]}: '
                             f'{exc}') from None
        self._graph_params.on_change = self.live.parameters_changed
        for topic, type_name in self._topics.items():
            self.live.advertise(topic, type_name)
        urdf = str(values['robot_description'])
        joints = [str(j) for j in values['urdf_joints'] if j]
        if not urdf:
            urdf, default_joints = robot_description({})
            joints = joints or list(default_joints)
        self._frames = LinkFrames(urdf, joints)
        if self._frames.n != len(joint_names()):
            raise ValueError(f'foxglove: the robot description has {self._frames.n} movable '
                             f'joints, /joint_states names {len(joint_names())}')
        self._transforms_failed = 0.0
        self.live.robot(urdf)
        latched = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                             reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self._description = self.create_publisher(String, ROBOT_DESCRIPTION, latched)
        self._description.publish(String(data=urdf))
        self._codec = JointStateCodec(joint_names())
        self._watched: dict[str, Any] = {}
        self._now = self.get_clock().handle.get_now
        self.create_subscription(ParameterEvent, PARAMETER_EVENTS, self._graph_params.event, 100)
        wall = RosClock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(_WATCH_PERIOD, self._watch, clock=wall)
        self.create_timer(_TIME_PERIOD, self._tick_time, clock=wall)
        self.get_logger().info(f'live view on ws://{values["host"]}:{self.live.port} '
                               f'({len(self._topics)} topics)')

    def _on_params(self, changed: dict[str, Any]) -> None:
        if 'transforms_period' in changed:
            self._period_ns = int(round(float(changed['transforms_period']) * 1e9))

    # -- topics --------------------------------------------------------------------------------
    def _watch(self) -> None:
        """Subscribe to what clients watch, unsubscribe from what they left; read parameters
        of nodes that appeared."""
        watched = self.live.subscribed()
        wanted = watched & set(self._topics)
        if TRANSFORMS in watched:  # computed from the positions
            wanted.add(JOINT_STATES)
        for topic in set(self._watched) - wanted:
            self.destroy_subscription(self._watched.pop(topic))
        for topic in wanted - set(self._watched):
            self._subscribe(topic)
        self._graph_params.watch()

    def _subscribe(self, topic: str) -> None:
        type_name = self._topics.get(topic) or GRAPH_TOPICS[topic]  # /joint_states: transforms
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=self._depth,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.VOLATILE)
        stamped = starts_with_stamp(type_name)
        forward, now = self.live.forward, self._now
        transforms = self._transforms if topic == JOINT_STATES else None

        def on_message(data: bytes) -> None:
            stamp = header_stamp_ns(data) if stamped else None
            log_ns = now().nanoseconds if stamp is None else stamp
            forward(topic, data, log_ns)
            if transforms is not None:
                transforms(data, log_ns)

        self._watched[topic] = self.create_subscription(
            message_class(type_name), topic, on_message, qos, raw=True)

    def _transforms(self, data: bytes, t_ns: int) -> None:
        if t_ns < self._next_transforms and t_ns >= self._next_transforms - self._period_ns:
            return  # not due (a stamp before the last one: a replay started again)
        self._next_transforms = t_ns + self._period_ns
        if not self.live.wants_transforms():
            return
        try:
            position = self._codec.decode(data)[2]
            self.live.transforms(t_ns, self._frames.transforms(list(position or ())))
        except ValueError as exc:  # a /joint_states of another layout: the view only skips it
            now = time.monotonic()
            if now - self._transforms_failed > 1.0:
                self._transforms_failed = now
                self.get_logger().warning(f'no link transforms for this /joint_states: {exc}')

    def _tick_time(self) -> None:
        self.live.time(self._now().nanoseconds)

    # -- services ------------------------------------------------------------------------------
    def _trigger(self, service: str) -> Callable[[bytes], bytes]:
        """A client's call of a hardware service: CDR request in, the hardware's reply out."""
        def call(payload: bytes) -> bytes:
            client = self._hardware_clients[service]
            if not client.service_is_ready():
                raise RuntimeError(f'/hardware/{service} is not available')
            request = deserialize_message(payload, Trigger.Request)
            return serialize_message(_wait(client.call_async(request), f'/hardware/{service}'))
        return call

    def destroy_node(self) -> None:
        self.live.close()
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    return run_node(FoxgloveNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
