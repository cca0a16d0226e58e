"""A small synchronous client of the Foxglove WebSocket protocol, for tests of a live server.

Written from the protocol's published specification, `docs/spec.md` of the repository
github.com/foxglove/ws-protocol (last revision before its removal, commit 305d217e), not with
the foxglove-sdk package, so that tests check the server's wire output independently of the SDK
that produces it. One background thread reads every frame: JSON text frames dispatch on `op`,
binary frames on their first (opcode) byte, little-endian fields after it. Waiters block on a
`threading.Condition`; a wait that runs out raises `TimeoutError` naming what was awaited, and
one that sees the connection end raises `ConnectionError`.
"""
from __future__ import annotations

import itertools
import json
import struct
import threading
from collections import deque
from collections.abc import Callable
from typing import Any

from websockets.exceptions import ConnectionClosed
from websockets.sync.client import ClientConnection, connect
from websockets.typing import Subprotocol

SUBPROTOCOLS = (Subprotocol('foxglove.sdk.v1'), Subprotocol('foxglove.websocket.v1'))
MAX_QUEUED = 100_000  # messageData kept per subscription; the oldest are dropped beyond it

# Binary opcodes sent by the server (spec, "Binary messages").
MESSAGE_DATA = 0x01
TIME = 0x02
SERVICE_CALL_RESPONSE = 0x03
FETCH_ASSET_RESPONSE = 0x04
# Binary opcode sent by the client.
SERVICE_CALL_REQUEST = 0x02

Json = dict[str, Any]


class FoxgloveClient:
    """A connection to a Foxglove WebSocket server, with everything it has sent stored."""

    def __init__(self, url: str, timeout: float = 10.0) -> None:
        """Connect to `url` (ws://host:port), offering the SDK's and the spec's subprotocols,
        and wait for the server's serverInfo."""
        self.timeout = timeout
        self.server_info: Json = {}
        self.channels: dict[int, Json] = {}
        self.services: dict[int, Json] = {}
        self.statuses: list[Json] = []
        self.removed_status_ids: list[str] = []
        self.other: list[Json | bytes] = []  # frames of any op or opcode not handled here
        self._cond = threading.Condition()
        self._messages: dict[int, deque[tuple[int, bytes]]] = {}
        self._time: int | None = None
        self._param_replies: dict[str, Json] = {}
        self._param_updates: list[list[Json]] = []
        self._service_replies: dict[int, bytes] = {}
        self._service_failures: dict[int, str] = {}
        self._asset_replies: dict[int, tuple[int, str, bytes]] = {}
        self._ids = itertools.count(1)
        self._ended: BaseException | None = None
        self._ws: ClientConnection = connect(url, subprotocols=SUBPROTOCOLS, open_timeout=timeout,
                                             proxy=None, max_size=None, legacy=True)
        self.subprotocol: str = self._ws.subprotocol or ''
        self._reader = threading.Thread(target=self._read, name='foxglove-client', daemon=True)
        self._reader.start()
        try:
            self.wait_until(lambda: bool(self.server_info), 'serverInfo')
        except BaseException:
            self.close()
            raise

    def close(self) -> None:
        """Close the connection and stop the reader."""
        self._ws.close()
        self._reader.join(self.timeout)

    def __enter__(self) -> FoxgloveClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # Reading.

    def _read(self) -> None:
        try:
            for frame in self._ws:
                with self._cond:
                    if isinstance(frame, str):
                        self._on_json(json.loads(frame))
                    else:
                        self._on_binary(frame)
                    self._cond.notify_all()
        except ConnectionClosed as error:
            self._end(error)
        except Exception as error:  # a malformed frame: waiters must not wait for nothing
            self._end(error)
            raise
        else:
            self._end(ConnectionError('connection closed'))

    def _end(self, error: BaseException) -> None:
        with self._cond:
            self._ended = error
            self._cond.notify_all()

    def _on_json(self, msg: Json) -> None:
        op = msg.get('op')
        if op == 'serverInfo':
            self.server_info = msg
        elif op == 'status':
            self.statuses.append(msg)
        elif op == 'removeStatus':
            self.removed_status_ids.extend(msg['statusIds'])
        elif op == 'advertise':
            self.channels.update((c['id'], c) for c in msg['channels'])
        elif op == 'unadvertise':
            for channel_id in msg['channelIds']:
                self.channels.pop(channel_id, None)
        elif op == 'advertiseServices':
            self.services.update((s['id'], s) for s in msg['services'])
        elif op == 'unadvertiseServices':
            for service_id in msg['serviceIds']:
                self.services.pop(service_id, None)
        elif op == 'parameterValues':
            if msg.get('id') is None:
                self._param_updates.append(msg['parameters'])
            else:
                self._param_replies[msg['id']] = msg
        elif op == 'serviceCallFailure':
            self._service_failures[msg['callId']] = msg['message']
        else:
            self.other.append(msg)

    def _on_binary(self, frame: bytes) -> None:
        opcode = frame[0]
        if opcode == MESSAGE_DATA:
            subscription_id, log_time = struct.unpack_from('<IQ', frame, 1)
            queue = self._messages.setdefault(subscription_id, deque(maxlen=MAX_QUEUED))
            queue.append((log_time, frame[13:]))
        elif opcode == TIME:
            (self._time,) = struct.unpack_from('<Q', frame, 1)
        elif opcode == SERVICE_CALL_RESPONSE:
            _service_id, call_id, encoding_length = struct.unpack_from('<III', frame, 1)
            self._service_replies[call_id] = frame[13 + encoding_length:]
        elif opcode == FETCH_ASSET_RESPONSE:
            request_id, status, error_length = struct.unpack_from('<IBI', frame, 1)
            error = frame[10:10 + error_length].decode()
            self._asset_replies[request_id] = (status, error, frame[10 + error_length:])
        else:
            self.other.append(frame)

    # Waiting.

    def wait_until(self, predicate: Callable[[], bool], what: str,
                   timeout: float | None = None) -> None:
        """Block until `predicate()` (evaluated under the client's lock after every frame) holds.

        Raises TimeoutError naming `what` after `timeout` (the client's default if None), or
        ConnectionError if the connection ends first."""
        limit = self.timeout if timeout is None else timeout
        with self._cond:
            if not self._cond.wait_for(lambda: predicate() or self._ended is not None, limit):
                raise TimeoutError(f'no {what} from the Foxglove server within {limit} s')
            if not predicate():
                message = f'connection ended while waiting for {what}'
                raise ConnectionError(message) from self._ended

    def _send(self, msg: Json) -> None:
        self._ws.send(json.dumps(msg))

    # Channels and messages.

    def wait_for_channel(self, topic: str, timeout: float | None = None) -> Json:
        """The advertised channel of `topic`, waiting for its advertisement."""
        found: list[Json] = []

        def advertised() -> bool:
            found[:] = [c for c in self.channels.values() if c['topic'] == topic]
            return bool(found)
        self.wait_until(advertised, f'advertised channel of {topic!r}', timeout)
        return found[0]

    def subscribe(self, channel_id: int) -> int:
        """Subscribe to a channel; returns the subscription id chosen."""
        subscription_id = next(self._ids)
        with self._cond:
            self._messages[subscription_id] = deque(maxlen=MAX_QUEUED)
        self._send({'op': 'subscribe',
                    'subscriptions': [{'id': subscription_id, 'channelId': channel_id}]})
        return subscription_id

    def unsubscribe(self, subscription_id: int) -> None:
        """End a subscription (messages already received stay readable)."""
        self._send({'op': 'unsubscribe', 'subscriptionIds': [subscription_id]})

    def messages(self, subscription_id: int, count: int,
                 timeout: float | None = None) -> list[tuple[int, bytes]]:
        """The next `count` messageData of a subscription, as (log_time_ns, payload), in the order
        received; they are consumed."""
        def queued() -> bool:
            return len(self._messages.get(subscription_id, ())) >= count
        self.wait_until(queued, f'{count} messages on subscription {subscription_id}', timeout)
        with self._cond:
            queue = self._messages[subscription_id]
            return [queue.popleft() for _ in range(count)]

    def time(self) -> int | None:
        """The timestamp (ns) of the last binary time message, None before any."""
        with self._cond:
            return self._time

    # Parameters.

    def _parameter_request(self, msg: Json, timeout: float | None) -> Json:
        request_id = f'request-{next(self._ids)}'
        self._send({**msg, 'id': request_id})
        self.wait_until(lambda: request_id in self._param_replies,
                        f'parameterValues reply to {msg["op"]} {request_id}', timeout)
        with self._cond:
            return self._param_replies.pop(request_id)

    def get_parameters(self, names: list[str], timeout: float | None = None) -> list[Json]:
        """getParameters (all parameters if `names` is empty); the reply's parameters."""
        reply = self._parameter_request({'op': 'getParameters', 'parameterNames': names},
                                        timeout)
        parameters: list[Json] = reply['parameters']
        return parameters

    def set_parameters(self, params: list[Json], timeout: float | None = None) -> Json:
        """setParameters of {'name', 'value'[, 'type']} items; the whole parameterValues reply."""
        return self._parameter_request({'op': 'setParameters', 'parameters': params}, timeout)

    def subscribe_parameter_updates(self, names: list[str]) -> None:
        """subscribeParameterUpdates (all known parameters if `names` is empty)."""
        self._send({'op': 'subscribeParameterUpdates', 'parameterNames': names})

    def parameter_updates(self) -> list[list[Json]]:
        """The parameters of every parameterValues received without an id (pushed updates)."""
        with self._cond:
            return list(self._param_updates)

    # Statuses.

    def wait_for_status(self, predicate: Callable[[Json], bool],
                        timeout: float | None = None) -> Json:
        """The first status message (received so far or next) that satisfies `predicate`."""
        found: list[Json] = []

        def received() -> bool:
            found[:] = [s for s in self.statuses if predicate(s)]
            return bool(found)
        self.wait_until(received, 'status message matching the predicate', timeout)
        return found[0]

    # Services.

    def wait_for_service(self, name: str, timeout: float | None = None) -> Json:
        """The advertised service of `name`, waiting for its advertisement."""
        found: list[Json] = []

        def advertised() -> bool:
            found[:] = [s for s in self.services.values() if s['name'] == name]
            return bool(found)
        self.wait_until(advertised, f'advertised service {name!r}', timeout)
        return found[0]

    def call_service(self, service_id: int, payload: bytes, encoding: str = 'cdr',
                     timeout: float | None = None) -> bytes:
        """Call a service with a binary serviceCallRequest; the response's payload.

        Raises RuntimeError with the server's message on a serviceCallFailure."""
        call_id = next(self._ids)
        encoded = encoding.encode()
        self._ws.send(struct.pack('<BIII', SERVICE_CALL_REQUEST, service_id, call_id,
                                  len(encoded)) + encoded + payload)
        self.wait_until(lambda: call_id in self._service_replies
                        or call_id in self._service_failures,
                        f'response to service call {call_id} (service {service_id})', timeout)
        with self._cond:
            if call_id in self._service_failures:
                raise RuntimeError(self._service_failures.pop(call_id))
            return self._service_replies.pop(call_id)

    # Assets.

    def fetch_asset(self, uri: str, timeout: float | None = None) -> bytes:
        """fetchAsset `uri`; the asset's bytes. Raises RuntimeError with the server's error
        message if the response's status is not success."""
        request_id = next(self._ids)
        self._send({'op': 'fetchAsset', 'uri': uri, 'requestId': request_id})
        self.wait_until(lambda: request_id in self._asset_replies,
                        f'fetchAssetResponse to {uri!r}', timeout)
        with self._cond:
            status, error, data = self._asset_replies.pop(request_id)
        if status != 0:
            raise RuntimeError(f'fetchAsset {uri!r} failed (status {status}): {error}')
        return data
