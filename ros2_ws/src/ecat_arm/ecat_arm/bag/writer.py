"""A rosbag2 bag (storage ``mcap``, metadata version 9) written from serialized messages.

The layout is what ``ros2 bag record -s mcap`` writes in Jazzy, so ``ros2 bag info/play``,
Foxglove, PlotJuggler and the ``rosbags`` library read it:

- ``<bag_dir>/<run>_0.mcap``: profile ``ros2``; one schema per type, named ``pkg/msg/Type``,
  encoding ``ros2msg``, data = the concatenated message definition
  (:func:`ecat_arm.bag.interfaces.message_definition`); one channel per topic, message encoding
  ``cdr``, channel metadata ``offered_qos_profiles`` (the YAML text of the publishers' QoS list,
  version-9 form with policy names) and ``topic_type_hash`` (RIHS01); chunks with message
  indexes, statistics, chunk/metadata/attachment indexes and summary offsets; before the
  summary, a metadata record ``rosbag2`` whose ``serialized_metadata`` is the bag information
  (what rosbag2's MCAP plugin writes in ``update_metadata``).
- ``<bag_dir>/metadata.yaml``: ``rosbag2_bagfile_information`` version 9.

Durability: the chunk in progress is written out and the file flushed at least every
``flush_period`` seconds of wall time, so a killed writer loses at most that much; the reader
(:mod:`ecat_arm.bag.reader`) reads such a file up to its last complete chunk. A write error
(disk full) stops the writer: the error is raised once as :class:`BagWriteError`, what was on
disk stays readable, and later calls raise the same error.

No rclpy needed: the in-process runner feeds it bytes from ``serialize_message``.
"""
from __future__ import annotations

import errno
import threading
import time
from collections.abc import Callable, Iterable, Mapping
from importlib.metadata import version
from pathlib import Path
from typing import BinaryIO, TypeVar

import yaml
from mcap.writer import CompressionType, Writer

from ecat_arm.bag.cdr import cdr_length
from ecat_arm.bag.interfaces import (
    has_wide_sequence,
    message_definition,
    split_type_name,
    type_hash,
)

METADATA_VERSION = 9
ROS_DISTRO = 'jazzy'
LIBRARY = f'ecat_arm rosbag2 writer; mcap-python/{version("mcap")}'
RUN_METADATA_NAME = 'ecat_arm.run'
EXPERIMENT_ATTACHMENT = 'experiment.yaml'
PARAMETERS_ATTACHMENT = 'run_parameters.yaml'
_INT64_MAX = 2**63 - 1
# rmw's RMW_DURATION_INFINITE as {sec, nsec}: what Fast DDS reports for unset deadlines.
INFINITE_DURATION = {'sec': 9223372036, 'nsec': 854775807}
DEFAULT_QOS: dict[str, object] = {
    'history': 'keep_last', 'depth': 10, 'reliability': 'reliable', 'durability': 'volatile',
    'deadline': dict(INFINITE_DURATION), 'lifespan': dict(INFINITE_DURATION),
    'liveliness': 'automatic', 'liveliness_lease_duration': dict(INFINITE_DURATION),
    'avoid_ros_namespace_conventions': False,
}
_POLICY_NAMES = {
    'history': ('system_default', 'keep_last', 'keep_all', 'unknown'),
    'reliability': ('system_default', 'reliable', 'best_effort', 'best_available', 'unknown'),
    'durability': ('system_default', 'transient_local', 'volatile', 'best_available', 'unknown'),
    'liveliness': ('system_default', 'automatic', 'manual_by_topic', 'best_available', 'unknown'),
}


_T = TypeVar('_T')


class BagWriteError(OSError):
    """Writing the bag failed (e.g. disk full); the part already on disk stays readable."""


def normalize_qos(profile: Mapping[str, object]) -> dict[str, object]:
    """One QoS profile in rosbag2's version-9 form; missing policies take :data:`DEFAULT_QOS`."""
    unknown = set(profile) - set(DEFAULT_QOS)
    if unknown:
        raise ValueError(f'unknown QoS policies {sorted(unknown)}')
    out = {**DEFAULT_QOS, **profile}
    for policy, names in _POLICY_NAMES.items():
        if out[policy] not in names:
            raise ValueError(f'QoS {policy} must be one of {", ".join(names)}, got {out[policy]!r}')
    depth = out['depth']
    if isinstance(depth, bool) or not isinstance(depth, int) or depth < 0:
        raise ValueError(f'QoS depth must be a non-negative integer, got {depth!r}')
    for key in ('deadline', 'lifespan', 'liveliness_lease_duration'):
        value = out[key]
        if not isinstance(value, Mapping) or set(value) != {'sec', 'nsec'}:
            raise ValueError(f'QoS {key} must be {{sec, nsec}}, got {value!r}')
        out[key] = {'sec': int(value['sec']), 'nsec': int(value['nsec'])}
    out['avoid_ros_namespace_conventions'] = bool(out['avoid_ros_namespace_conventions'])
    return out


def qos_yaml(profiles: Iterable[Mapping[str, object]]) -> str:
    """The ``offered_qos_profiles`` channel metadata: YAML text of the profile list."""
    return yaml.safe_dump([dict(p) for p in profiles], sort_keys=False, default_flow_style=False)


def _open_output(path: Path) -> BinaryIO:
    return path.open('xb')


class Rosbag2McapWriter:
    """Writes ``bag_dir`` (created; an existing non-empty directory is refused).

    Usage: :meth:`add_topic` per topic, :meth:`write` per message (serialized CDR bytes),
    optionally :meth:`add_run_info` / :meth:`add_metadata` / :meth:`add_attachment`, then
    :meth:`close` (also via ``with``). Thread-safe: the calls may come from several threads.
    """

    def __init__(self, bag_dir: Path | str, *, chunk_size: int = 768 * 1024,
                 flush_period: float = 1.0) -> None:
        if not flush_period > 0.0:
            raise ValueError(f'flush_period must be positive, got {flush_period}')
        if chunk_size <= 0:
            raise ValueError(f'chunk_size must be positive, got {chunk_size}')
        bag_dir = Path(bag_dir)
        if bag_dir.exists() and (not bag_dir.is_dir() or any(bag_dir.iterdir())):
            raise ValueError(f'bag directory {bag_dir} already exists and is not empty')
        if not bag_dir.name:
            raise ValueError(f'bag directory {bag_dir} has no name to call the run by')
        bag_dir.mkdir(parents=True, exist_ok=True)
        self.bag_dir = bag_dir
        self.run_name = bag_dir.name
        self.mcap_path = bag_dir / f'{self.run_name}_0.mcap'
        self.flush_period = float(flush_period)
        self._lock = threading.Lock()
        self._file = _open_output(self.mcap_path)
        self._mcap = Writer(self._file, chunk_size=chunk_size, compression=CompressionType.NONE)
        self._schemas: dict[str, int] = {}
        self._topics: dict[str, dict[str, object]] = {}  # topic -> topic_metadata
        self._channel_topic: dict[int, str] = {}
        self._trimmed_channels: dict[int, str] = {}  # channel -> type, see write()
        self._counts: dict[str, int] = {}
        self._custom_data: dict[str, str] = {}
        self._first_ns = _INT64_MAX
        self._last_ns = 0
        self._message_count = 0
        self._error: BagWriteError | None = None
        self._closed = False
        self._next_flush = time.monotonic() + self.flush_period
        self._guard(lambda: self._mcap.start(profile='ros2', library=LIBRARY))

    # -- topics and messages -------------------------------------------------------------------

    def add_topic(self, topic: str, type_name: str,
                  qos: Mapping[str, object] | Iterable[Mapping[str, object]] | None = None) -> int:
        """Register ``topic`` of ``type_name`` ('sensor_msgs/msg/JointState'); returns its channel
        id. ``qos`` is the offered QoS: one profile, a list (one per publisher) or None (none
        known)."""
        if not topic.startswith('/'):
            raise ValueError(f'topic {topic!r} must be an absolute name starting with /')
        split_type_name(type_name)
        if qos is None:
            profiles: list[dict[str, object]] = []
        elif isinstance(qos, Mapping):
            profiles = [normalize_qos(qos)]
        else:
            profiles = [normalize_qos(p) for p in qos]
        digest = type_hash(type_name)
        definition = message_definition(type_name)
        with self._lock:
            self._check_open()
            if topic in self._topics:
                raise ValueError(f'topic {topic} is already in the bag')
            schema_id = self._schemas.get(type_name)
            if schema_id is None:
                schema_id = self._guard(lambda: self._mcap.register_schema(
                    name=type_name, encoding='ros2msg', data=definition.encode()))
                self._schemas[type_name] = schema_id
            channel_id = self._guard(lambda: self._mcap.register_channel(
                topic=topic, message_encoding='cdr', schema_id=schema_id,
                metadata={'offered_qos_profiles': qos_yaml(profiles),
                          'topic_type_hash': digest}))
            self._topics[topic] = {
                'name': topic, 'type': type_name, 'serialization_format': 'cdr',
                'offered_qos_profiles': profiles, 'type_description_hash': digest}
            self._channel_topic[channel_id] = topic
            if has_wide_sequence(type_name):
                self._trimmed_channels[channel_id] = type_name
            self._counts[topic] = 0
            return channel_id

    def write(self, channel_id: int, data: bytes, log_time_ns: int, publish_time_ns: int,
              *, exact: bool = False) -> None:
        """Append one serialized message; log time = receive time, publish time = its stamp.

        Payloads of types with 8-byte sequences (JointState, ParameterEvent ...) are cut to their
        CDR length: for an empty such sequence ``serialize_message`` counts alignment it does not
        write and returns that many stray bytes at the end, which strict readers (rosbags)
        refuse. ``exact=True`` skips that parse for bytes known to be exact: what arrives over
        DDS, and what the project's fixed-layout codecs write."""
        self._check_open()
        type_name = None if exact else self._trimmed_channels.get(channel_id)
        if type_name is not None:
            try:
                length = cdr_length(type_name, data)
            except Exception as exc:  # any parse failure of the bytes means they are not CDR
                raise ValueError(f'message for channel {channel_id} is not a serialized '
                                 f'{type_name}: {exc}') from None
            if length < len(data):
                data = data[:length]
        with self._lock:
            self._check_open()
            topic = self._channel_topic.get(channel_id)
            if topic is None:
                raise ValueError(f'no topic registered with channel id {channel_id}')
            self._guard(lambda: self._mcap.add_message(
                channel_id=channel_id, log_time=log_time_ns, data=data,
                publish_time=publish_time_ns, sequence=self._counts[topic]))
            self._counts[topic] += 1
            self._message_count += 1
            if log_time_ns < self._first_ns:
                self._first_ns = log_time_ns
            if log_time_ns > self._last_ns:
                self._last_ns = log_time_ns
            if time.monotonic() >= self._next_flush:
                self._flush_locked()

    def flush_if_due(self) -> None:
        """Write out the chunk in progress when the flush period has passed (call when idle)."""
        with self._lock:
            if not self._closed and self._error is None and time.monotonic() >= self._next_flush:
                self._flush_locked()

    def flush(self) -> None:
        """Write out the chunk in progress now."""
        with self._lock:
            self._check_open()
            self._flush_locked()

    def _flush_locked(self) -> None:
        self._guard(self._mcap.flush)
        self._next_flush = time.monotonic() + self.flush_period

    # -- run description -----------------------------------------------------------------------

    def add_metadata(self, name: str, data: Mapping[str, str]) -> None:
        """An MCAP metadata record (written at once, so it survives a killed writer)."""
        if name == 'rosbag2':
            raise ValueError("metadata name 'rosbag2' is reserved for the bag information")
        record = {str(k): str(v) for k, v in data.items()}
        with self._lock:
            self._check_open()
            self._guard(lambda: self._mcap.add_metadata(name, record))
            self._guard(self._file.flush)

    def add_attachment(self, name: str, media_type: str, data: bytes) -> None:
        """An MCAP attachment (written at once)."""
        now = time.time_ns()
        with self._lock:
            self._check_open()
            self._guard(lambda: self._mcap.add_attachment(
                create_time=now, log_time=now, name=name, media_type=media_type, data=data))
            self._guard(self._file.flush)

    def set_custom_data(self, key: str, value: str) -> None:
        """A ``custom_data`` entry of metadata.yaml (shown by ``ros2 bag info``)."""
        with self._lock:
            self._custom_data[str(key)] = str(value)

    def add_run_info(self, *, experiment: str = '', run_parameters: str = '',
                     git_revision: str = '') -> None:
        """Store what the run was: the experiment definition (YAML text), every node's resolved
        parameters (YAML text) and the source revision, as the metadata record
        :data:`RUN_METADATA_NAME` plus the attachments :data:`EXPERIMENT_ATTACHMENT` and
        :data:`PARAMETERS_ATTACHMENT`. The texts must be valid YAML (checked here)."""
        parsed = {}
        for label, text in (('experiment', experiment), ('run_parameters', run_parameters)):
            try:
                parsed[label] = yaml.safe_load(text) if text else None
            except yaml.YAMLError as exc:
                raise ValueError(f'{label} is not valid YAML: {exc}'.splitlines()[0]) from None
        exp = parsed['experiment']
        if exp is not None and not isinstance(exp, dict):
            raise ValueError('experiment must be a YAML mapping')
        self.add_metadata(RUN_METADATA_NAME, {
            'run': self.run_name, 'experiment': experiment, 'git_revision': git_revision})
        if experiment:
            self.add_attachment(EXPERIMENT_ATTACHMENT, 'application/yaml', experiment.encode())
        if run_parameters:
            self.add_attachment(PARAMETERS_ATTACHMENT, 'application/yaml',
                                run_parameters.encode())
        if isinstance(exp, dict):
            for key in ('name', 'kind', 'controller'):
                if key in exp:
                    self.set_custom_data(f'experiment.{key}', str(exp[key]))
        if git_revision:
            self.set_custom_data('git_revision', git_revision)

    # -- state ---------------------------------------------------------------------------------

    @property
    def message_count(self) -> int:
        return self._message_count

    @property
    def topic_counts(self) -> dict[str, int]:
        with self._lock:
            return dict(self._counts)

    @property
    def error(self) -> BagWriteError | None:
        """The write error that stopped the writer, if any."""
        return self._error

    @property
    def closed(self) -> bool:
        return self._closed

    def bag_information(self) -> dict[str, object]:
        """``rosbag2_bagfile_information`` (version 9) for what has been written so far."""
        with self._lock:
            return self._bag_information_locked()

    def _bag_information_locked(self) -> dict[str, object]:
        start = self._first_ns if self._message_count else _INT64_MAX
        duration = self._last_ns - self._first_ns if self._message_count else 0
        file_name = self.mcap_path.name
        return {
            'version': METADATA_VERSION,
            'storage_identifier': 'mcap',
            'duration': {'nanoseconds': duration},
            'starting_time': {'nanoseconds_since_epoch': start},
            'message_count': self._message_count,
            'topics_with_message_count': [
                {'topic_metadata': dict(meta), 'message_count': self._counts[topic]}
                for topic, meta in self._topics.items()],
            'compression_format': '',
            'compression_mode': '',
            'relative_file_paths': [file_name],
            'files': [{'path': file_name,
                       'starting_time': {'nanoseconds_since_epoch': start},
                       'duration': {'nanoseconds': duration},
                       'message_count': self._message_count}],
            'custom_data': dict(self._custom_data) or None,
            'ros_distro': ROS_DISTRO,
        }

    # -- closing -------------------------------------------------------------------------------

    def close(self) -> None:
        """Finish the MCAP file (rosbag2 record, summary, footer) and write metadata.yaml.
        Idempotent. After a write error only metadata.yaml is attempted."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            info = self._bag_information_locked()
            if self._error is None:
                try:
                    self._mcap.flush()
                    self._mcap.add_metadata('rosbag2', {'serialized_metadata': yaml.safe_dump(
                        info, sort_keys=False, default_flow_style=False)})
                    self._mcap.finish()
                    self._file.close()
                except OSError as exc:
                    self._error = self._wrap(exc)
            if self._error is not None:
                self._close_file_quietly()
            try:
                _write_metadata_yaml(self.bag_dir, info)
            except OSError as exc:
                if self._error is None:
                    self._error = self._wrap(exc)
            if self._error is not None:
                raise self._error

    def __enter__(self) -> Rosbag2McapWriter:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    # -- errors --------------------------------------------------------------------------------

    def _check_open(self) -> None:
        if self._error is not None:
            raise self._error
        if self._closed:
            raise ValueError(f'bag {self.bag_dir} is closed')

    def _guard(self, action: Callable[[], _T]) -> _T:
        """Run a write; an OSError stops the writer (see :class:`BagWriteError`)."""
        try:
            return action()
        except OSError as exc:
            self._error = self._wrap(exc)
            self._close_file_quietly()
            raise self._error from exc

    def _wrap(self, exc: OSError) -> BagWriteError:
        reason = 'disk full' if exc.errno == errno.ENOSPC else (exc.strerror or str(exc))
        return BagWriteError(
            exc.errno, f'bag {self.bag_dir}: {reason} after {self._message_count} messages; '
            'recording stopped, the bag holds the messages up to its last complete chunk')

    def _close_file_quietly(self) -> None:
        try:
            self._file.close()
        except OSError:
            pass  # the buffered tail cannot be written; the reader stops before it


def _write_metadata_yaml(bag_dir: Path, info: Mapping[str, object]) -> None:
    """metadata.yaml via a temporary file, so a reader never sees half of it."""
    text = yaml.safe_dump({'rosbag2_bagfile_information': dict(info)}, sort_keys=False,
                          default_flow_style=False)
    tmp = bag_dir / 'metadata.yaml.tmp'
    tmp.write_text(text)
    tmp.replace(bag_dir / 'metadata.yaml')
