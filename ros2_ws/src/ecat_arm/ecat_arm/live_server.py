"""The live view: a Foxglove WebSocket server (foxglove-sdk, subprotocol ``foxglove.sdk.v1``).

What ``foxglove_bridge`` offers a ROS graph, for the pip-installed one (docs/design.md §10):

- every topic advertised with its ``ros2msg`` schema (:func:`~ecat_arm.bag.interfaces.
  message_definition`, the text a bag holds) and ``cdr`` encoding; a message is forwarded as
  the CDR bytes it was published as, never re-serialized, logged at its own stamp (sim time);
- the robot: ``/robot_description`` (std_msgs/String: the URDF with the tool, mesh files as
  ``file://`` URIs served through the assets capability) and :data:`TRANSFORMS`, the links'
  foxglove.FrameTransforms (:class:`~ecat_arm_core.link_frames.LinkFrames`);
- the Time capability (the graph's sim time), Parameters (``/node_name.param``, foxglove_bridge's
  convention) and Services, through the callbacks a :class:`ParameterStore` and
  :class:`ServiceSpec` give.

The SDK calls the listener from its own thread. The channels are made at start and never change
after, and that thread only looks them up; what it must wait for (a node's answer to
a parameter change, a service) the store's and the specs' callables wait for themselves. Only
channels with a subscribed client cost anything: :meth:`LiveServer.subscribed` (the channels with
a sink) tells which, and a message of another channel is dropped before it is copied.
No rclpy here.
"""
from __future__ import annotations

import struct
import xml.etree.ElementTree as ET
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol, cast

import foxglove
from foxglove import Channel, Schema
from foxglove.channels import FrameTransformsChannel
from foxglove.messages import FrameTransform, FrameTransforms, Quaternion, Timestamp, Vector3
from foxglove.websocket import (
    Capability,
    MessageSchema,
    Parameter,
    ParameterType,
    ServerListener,
    Service,
    ServiceRequest,
    ServiceSchema,
    StatusLevel,
)

from ecat_arm.bag.interfaces import message_definition, service_definitions
from ecat_arm_core.link_frames import LinkTransform

DEFAULT_HOST = '127.0.0.1'
DEFAULT_PORT = 8765
ROBOT_DESCRIPTION = '/robot_description'
TRANSFORMS = '/transforms'
_STRING = 'std_msgs/msg/String'

ParameterValue = bool | int | float | str | list[Any]


class ParameterStore(Protocol):
    """The graph's parameters, named ``/node_name.param``."""

    def get(self, names: Sequence[str]) -> list[tuple[str, ParameterValue]]:
        """The values of these parameters (every parameter when ``names`` is empty)."""
        ...

    def set(self, name: str, value: ParameterValue) -> str | None:
        """Ask the parameter's node to take the value: None when it did, else its reason."""
        ...


@dataclass(frozen=True)
class ServiceSpec:
    """A service clients may call: ``call`` takes the CDR request and returns the CDR reply
    (raises to fail the call, with the exception's text)."""

    name: str
    type_name: str        # pkg/srv/Type
    call: Callable[[bytes], bytes]


def parse_address(text: str) -> tuple[str, int]:
    """``[HOST:]PORT`` → (host, port); host defaults to 127.0.0.1. ValueError if malformed."""
    host, _, port_text = text.rpartition(':')
    host = host.strip('[]') or DEFAULT_HOST
    try:
        port = int(port_text)
    except ValueError:
        raise ValueError(f'--foxglove wants [HOST:]PORT, got {text!r}') from None
    if not 0 <= port <= 65535:
        raise ValueError(f'--foxglove port must be in 0..65535, got {port}')
    return host, port


def string_cdr(text: str) -> bytes:
    """std_msgs/String as CDR (little endian): the encapsulation header, then the string."""
    data = text.encode()
    body = struct.pack('<I', len(data) + 1) + data + b'\0'
    return b'\x00\x01\x00\x00' + body + b'\0' * (-len(body) % 4)


def with_mesh_uris(urdf: str) -> tuple[str, dict[str, Path]]:
    """The URDF with every mesh file given as a ``file://`` URI, and the files by URI (the only
    ones the server hands out)."""
    root = ET.fromstring(urdf)
    files: dict[str, Path] = {}
    for mesh in root.iter('mesh'):
        filename = mesh.get('filename', '')
        if filename.startswith('/'):
            uri = Path(filename).as_uri()
            mesh.set('filename', uri)
            files[uri] = Path(filename)
    return ET.tostring(root, encoding='unicode'), files


def _parameter(name: str, value: ParameterValue) -> Parameter:
    # A whole-valued double (400.0) would come back as an integer without the type hint.
    if isinstance(value, float):
        return Parameter(name, value=value, type=ParameterType.Float64)
    if isinstance(value, list) and value and all(isinstance(v, float) for v in value):
        return Parameter(name, value=value, type=ParameterType.Float64Array)
    return Parameter(name, value=value)


class LiveServer:
    """The server of the module docstring, listening on ``host:port`` (0: any free port)."""

    def __init__(self, host: str = DEFAULT_HOST, port: int = DEFAULT_PORT, *,
                 parameters: ParameterStore | None = None,
                 services: Sequence[ServiceSpec] = (), name: str = 'ecat_arm') -> None:
        self._context = foxglove.Context()
        self._channels: dict[str, Any] = {}
        self._description: bytes | None = None
        self._assets: dict[str, Path] = {}
        self._store = parameters
        capabilities = [Capability.Time]
        if parameters is not None:
            capabilities.append(Capability.Parameters)
        if services:
            capabilities.append(Capability.Services)
        self._server = foxglove.start_server(
            name=name, host=host, port=port, capabilities=capabilities,
            server_listener=_Listener(self), supported_encodings=['cdr'],
            services=[self._service(s) for s in services], asset_handler=self._asset,
            context=self._context)
        self.port = self._server.port

    # -- channels ------------------------------------------------------------------------------
    def advertise(self, topic: str, type_name: str) -> None:
        """Offer a topic of the graph to clients (pkg/msg/Type, forwarded as CDR)."""
        schema = Schema(name=type_name, encoding='ros2msg',
                        data=message_definition(type_name).encode())
        self._channels[topic] = Channel(topic, schema=schema, message_encoding='cdr',
                                        context=self._context)

    def subscribed(self) -> set[str]:
        """The topics a client is subscribed to now (the channels with a sink)."""
        return {topic for topic, channel in list(self._channels.items()) if channel.has_sinks()}

    def forward(self, topic: str, data: bytes, log_ns: int) -> None:
        """One message of a topic, as its CDR bytes, at its log time (ns)."""
        channel = self._channels.get(topic)
        if channel is not None and channel.has_sinks():
            channel.log(data, log_time=log_ns)

    def time(self, t_ns: int) -> None:
        """The graph's time now (Time capability)."""
        self._server.broadcast_time(t_ns)

    # -- the robot -----------------------------------------------------------------------------
    def robot(self, urdf: str) -> None:
        """Offer the robot description (sent to every client that subscribes to it) and the
        transforms channel."""
        text, files = with_mesh_uris(urdf)
        self._assets = files
        self._description = string_cdr(text)
        self.advertise(ROBOT_DESCRIPTION, _STRING)
        self._channels[TRANSFORMS] = FrameTransformsChannel(TRANSFORMS, context=self._context)

    def wants_transforms(self) -> bool:
        channel = self._channels.get(TRANSFORMS)
        return channel is not None and channel.has_sinks()

    def transforms(self, t_ns: int, links: Sequence[LinkTransform]) -> None:
        """The links' transforms at t (ns)."""
        channel = self._channels.get(TRANSFORMS)
        if channel is None or not channel.has_sinks():
            return
        stamp = Timestamp(*divmod(t_ns, 1_000_000_000))
        channel.log(FrameTransforms(transforms=[
            FrameTransform(timestamp=stamp, parent_frame_id=link.parent,
                           child_frame_id=link.child,
                           translation=Vector3(x=link.translation[0], y=link.translation[1],
                                               z=link.translation[2]),
                           rotation=Quaternion(x=link.rotation[0], y=link.rotation[1],
                                               z=link.rotation[2], w=link.rotation[3]))
            for link in links]), log_time=t_ns)

    def _send_description(self) -> None:
        if self._description is not None:
            self.forward(ROBOT_DESCRIPTION, self._description, 0)

    def _asset(self, uri: str) -> bytes | None:
        path = self._assets.get(uri)
        return path.read_bytes() if path is not None and path.is_file() else None

    # -- parameters and services ---------------------------------------------------------------
    def parameters_changed(self, values: Sequence[tuple[str, ParameterValue]]) -> None:
        """Push changed values to the clients subscribed to them."""
        if values:
            self._server.publish_parameter_values([_parameter(n, v) for n, v in values])

    def _get_parameters(self, names: Sequence[str]) -> list[Parameter]:
        assert self._store is not None
        return [_parameter(n, v) for n, v in self._store.get(names)]

    def _set_parameters(self, parameters: Sequence[Parameter]) -> list[Parameter]:
        assert self._store is not None
        for p in parameters:
            value = p.get_value()
            reason = ('no value given' if value is None
                      else self._store.set(p.name, cast(ParameterValue, value)))
            if reason is not None:
                self._server.publish_status(f'{p.name} not set: {reason}', StatusLevel.Error)
        return self._get_parameters([p.name for p in parameters])

    @staticmethod
    def _service(spec: ServiceSpec) -> Service:
        request, response = service_definitions(spec.type_name)
        package, _, name = spec.type_name.split('/')

        def schema(suffix: str, text: str) -> MessageSchema:
            return MessageSchema(encoding='cdr', schema=Schema(
                name=f'{package}/srv/{name}{suffix}', encoding='ros2msg', data=text.encode()))

        def handle(call: ServiceRequest) -> bytes:
            return spec.call(call.payload)

        return Service(spec.name, schema=ServiceSchema(
            spec.type_name, request=schema('_Request', request),
            response=schema('_Response', response)), handler=handle)

    def status(self, message: str, error: bool = False) -> None:
        self._server.publish_status(message, StatusLevel.Error if error else StatusLevel.Info)

    def close(self) -> None:
        self._server.stop()


class _Listener(ServerListener):
    """The SDK's callbacks (its thread)."""

    def __init__(self, live: LiveServer) -> None:
        self._live = live

    def on_subscribe(self, client: Any, channel: Any) -> None:
        if channel.topic == ROBOT_DESCRIPTION:  # latched, as transient local is in ROS
            self._live._send_description()

    def on_get_parameters(self, client: Any, param_names: list[str],
                          request_id: str | None = None) -> list[Parameter]:
        return self._live._get_parameters(param_names)

    def on_set_parameters(self, client: Any, parameters: list[Parameter],
                          request_id: str | None = None) -> list[Parameter]:
        return self._live._set_parameters(parameters)

    def on_parameters_subscribe(self, param_names: list[str]) -> None:
        return None

    def on_parameters_unsubscribe(self, param_names: list[str]) -> None:
        return None
