"""The project's one bag reader: rosbag2 MCAP bags, complete or cut short.

A bag is a directory with ``metadata.yaml`` and ``<run>_0.mcap`` (or the ``.mcap`` alone). The
file is read front to back once, record by record, so a file without summary (its recorder was
killed) reads up to its last complete chunk; :attr:`BagReader.complete` tells which case it was.
Messages are kept raw; :meth:`BagReader.messages` yields them raw or decoded by ``mcap_ros2``,
and :meth:`BagReader.series` turns JointState / WrenchStamped / PoseStamped topics into numpy
arrays without decoding message by message (:mod:`ecat_arm.bag.cdr`). :meth:`BagReader.table`
flattens any topic into named columns (:meth:`BagReader.dataframe`: the same as a pandas
DataFrame, where pandas is installed), what ``ecat-arm export`` writes.

Every problem with the input (missing path, not MCAP, damaged, nothing readable, missing topic) is a
ValueError with one line that names the file and the problem.
"""
from __future__ import annotations

import io
import struct
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from mcap.exceptions import EndOfFile, McapError, RecordLengthLimitExceeded
from mcap.records import Attachment, Channel, Chunk, Footer, Header, Message, Metadata, Schema
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap_ros2.decoder import DecoderFactory

from ecat_arm.bag import cdr
from ecat_arm.bag.writer import EXPERIMENT_ATTACHMENT, PARAMETERS_ATTACHMENT, RUN_METADATA_NAME

MAGIC = b'\x89MCAP0\r\n'
_SERIES_KINDS = {
    'sensor_msgs/msg/JointState': 'joint_state',
    'geometry_msgs/msg/WrenchStamped': 'wrench',
    'geometry_msgs/msg/PoseStamped': 'pose',
}

Progress = Callable[[int, int], None]


@dataclass(frozen=True)
class TopicInfo:
    """One topic of the bag: name, type, message count, offered QoS profiles, RIHS01 hash."""

    name: str
    type: str
    count: int
    offered_qos: list[dict[str, Any]]
    type_hash: str


@dataclass(frozen=True)
class RunInfo:
    """What the run was, as the recorder stored it (empty when the bag carries none)."""

    run: str
    experiment: dict[str, Any]
    experiment_text: str
    run_parameters: dict[str, Any]
    git_revision: str


@dataclass(frozen=True)
class BagMessage:
    topic: str
    type: str
    log_time_ns: int
    publish_time_ns: int
    data: Any  # bytes when raw, else the decoded message


@dataclass
class _Channel:
    channel: Channel
    schema: Schema | None
    log_ns: list[int] = field(default_factory=list)
    publish_ns: list[int] = field(default_factory=list)
    data: list[bytes] = field(default_factory=list)


class BagReader:
    """Reads a bag directory or an ``.mcap`` file (everything is read in the constructor).

    ``progress(done_bytes, total_bytes)`` is called while reading, for progress bars.
    """

    def __init__(self, path: Path | str, progress: Progress | None = None) -> None:
        self.path = Path(path)
        self.mcap_path = _locate_mcap(self.path)
        self.name = self.path.name if self.path.is_dir() else self.mcap_path.stem.removesuffix(
            '_0')
        self.complete = False
        self.header: Header | None = None
        self.metadata: dict[str, dict[str, str]] = {}
        self.attachments: dict[str, bytes] = {}
        self._channels: dict[int, _Channel] = {}
        self._read(progress)

    # -- reading -------------------------------------------------------------------------------

    def _read(self, progress: Progress | None) -> None:
        raw = self.mcap_path.read_bytes()
        if not raw.startswith(MAGIC):
            raise ValueError(f'{self.mcap_path}: not an MCAP file (no MCAP magic at the start)')
        total = len(raw)
        schemas: dict[int, Schema] = {}
        stream = io.BytesIO(raw)
        reader = StreamReader(stream, emit_chunks=True, record_size_limit=total)
        records = reader.records
        next_report = 0
        try:
            for record in records:
                if isinstance(record, Chunk):
                    for inner in breakup_chunk(record):
                        self._take(inner, schemas)
                    if progress is not None and stream.tell() >= next_report:
                        progress(stream.tell(), total)
                        next_report = stream.tell() + total // 100
                else:
                    self._take(record, schemas)
                if isinstance(record, Header):
                    self.header = record
                elif isinstance(record, Footer):
                    self.complete = True
        except (EndOfFile, RecordLengthLimitExceeded, struct.error) as exc:
            # a cut-off record (the writer was killed or the disk filled): all before it was read
            if self.header is None:
                raise ValueError(f'{self.mcap_path}: truncated or damaged MCAP file, cut off '
                                 f'inside its header ({type(exc).__name__})') from None
        except (McapError, ValueError, IndexError, KeyError) as exc:  # damaged, not cut short
            raise ValueError(f'{self.mcap_path}: unreadable MCAP file: '
                             f'{type(exc).__name__}: {exc}'.splitlines()[0]) from None
        if not self.complete and not self.message_count:
            raise ValueError(f'{self.mcap_path}: truncated MCAP file without one complete chunk '
                             '(no message is readable)')
        if self.header is not None and self.header.profile != 'ros2':
            raise ValueError(f'{self.mcap_path}: MCAP profile {self.header.profile!r}, '
                             "not a ROS 2 bag (profile 'ros2')")
        if progress is not None:
            progress(total, total)

    def _take(self, record: object, schemas: dict[int, Schema]) -> None:
        if isinstance(record, Message):
            ch = self._channels.get(record.channel_id)
            if ch is None:
                raise McapError(f'message on unknown channel {record.channel_id}')
            ch.log_ns.append(record.log_time)
            ch.publish_ns.append(record.publish_time)
            ch.data.append(record.data)
        elif isinstance(record, Schema):
            schemas[record.id] = record
        elif isinstance(record, Channel):
            if record.id not in self._channels:
                self._channels[record.id] = _Channel(record, schemas.get(record.schema_id))
        elif isinstance(record, Metadata):
            self.metadata[record.name] = dict(record.metadata)
        elif isinstance(record, Attachment):
            self.attachments[record.name] = bytes(record.data)

    # -- what is in it -------------------------------------------------------------------------

    @property
    def message_count(self) -> int:
        return sum(len(ch.data) for ch in self._channels.values())

    @property
    def topics(self) -> dict[str, TopicInfo]:
        """Topics by name, in channel order."""
        out = {}
        for ch in self._channels.values():
            meta = ch.channel.metadata
            try:
                qos = yaml.safe_load(meta.get('offered_qos_profiles', '')) or []
            except yaml.YAMLError:
                qos = []
            out[ch.channel.topic] = TopicInfo(
                name=ch.channel.topic, type=ch.schema.name if ch.schema else '',
                count=len(ch.data), offered_qos=qos if isinstance(qos, list) else [],
                type_hash=meta.get('topic_type_hash', ''))
        return out

    @property
    def start_ns(self) -> int:
        """Earliest log time (0 for a bag without messages)."""
        firsts = [min(ch.log_ns) for ch in self._channels.values() if ch.log_ns]
        return min(firsts) if firsts else 0

    @property
    def end_ns(self) -> int:
        lasts = [max(ch.log_ns) for ch in self._channels.values() if ch.log_ns]
        return max(lasts) if lasts else 0

    def run_info(self) -> RunInfo:
        """The experiment definition, resolved parameters and revision stored with the run."""
        record = self.metadata.get(RUN_METADATA_NAME, {})
        text = record.get('experiment', '') or self.attachments.get(
            EXPERIMENT_ATTACHMENT, b'').decode()
        params_text = self.attachments.get(PARAMETERS_ATTACHMENT, b'').decode()
        experiment = self._yaml_mapping(text, 'experiment')
        params = self._yaml_mapping(params_text, 'run parameters')
        return RunInfo(run=record.get('run', self.name), experiment=experiment,
                       experiment_text=text, run_parameters=params,
                       git_revision=record.get('git_revision', ''))

    def _yaml_mapping(self, text: str, what: str) -> dict[str, Any]:
        if not text:
            return {}
        try:
            value = yaml.safe_load(text)
        except yaml.YAMLError as exc:
            raise ValueError(f'{self.mcap_path}: stored {what} is not valid YAML: '
                             f'{str(exc).splitlines()[0]}') from None
        if value is None:
            return {}
        if not isinstance(value, dict):
            raise ValueError(f'{self.mcap_path}: stored {what} is not a YAML mapping')
        return value

    # -- messages ------------------------------------------------------------------------------

    def _channel(self, topic: str) -> _Channel:
        for ch in self._channels.values():
            if ch.channel.topic == topic:
                return ch
        known = ', '.join(sorted(self.topics)) or 'none'
        raise ValueError(f'{self.path}: no topic {topic} in the bag (topics: {known})')

    def messages(self, topics: Iterable[str] | None = None,
                 raw: bool = True) -> Iterator[BagMessage]:
        """Messages of ``topics`` (all when None) in log-time order (file order for ties);
        ``raw=False`` decodes them with mcap_ros2 (attribute access like the ROS message)."""
        channels = (list(self._channels.values()) if topics is None
                    else [self._channel(t) for t in topics])
        if not channels:
            return
        which = np.concatenate([np.full(len(ch.data), i) for i, ch in enumerate(channels)])
        index = np.concatenate([np.arange(len(ch.data)) for ch in channels])
        times = np.concatenate([np.asarray(ch.log_ns, dtype=np.int64) for ch in channels])
        order = np.argsort(times, kind='stable')
        decoders: list[Callable[[bytes], Any] | None] = [None] * len(channels)
        if not raw:
            factory = DecoderFactory()
            for i, ch in enumerate(channels):
                decoders[i] = factory.decoder_for(ch.channel.message_encoding, ch.schema)
                if decoders[i] is None:
                    raise ValueError(f'{self.path}: cannot decode topic {ch.channel.topic} '
                                     '(needs cdr messages with a ros2msg schema)')
        for k in order:
            i, j = int(which[k]), int(index[k])
            ch = channels[i]
            data = ch.data[j]
            decoder = decoders[i]
            yield BagMessage(
                topic=ch.channel.topic, type=ch.schema.name if ch.schema else '',
                log_time_ns=ch.log_ns[j], publish_time_ns=ch.publish_ns[j],
                data=data if decoder is None else decoder(data))

    def raw(self, topic: str) -> tuple[np.ndarray, np.ndarray, list[bytes]]:
        """(log times ns, publish times ns, serialized messages) of one topic, in file order."""
        ch = self._channel(topic)
        return (np.asarray(ch.log_ns, dtype=np.int64), np.asarray(ch.publish_ns, dtype=np.int64),
                list(ch.data))

    def series(self, topic: str) -> dict[str, Any]:
        """Arrays of a JointState, WrenchStamped or PoseStamped topic, sorted by header stamp.

        Always ``t`` (header stamp, s), ``log_time`` (s), ``frame_id``. JointState: ``names``,
        ``position``, ``velocity``, ``effort`` as (N, n) (NaN where a message left a field
        empty). WrenchStamped: ``force``, ``torque`` (N, 3). PoseStamped: ``position`` (N, 3),
        ``orientation`` (N, 4, xyzw)."""
        ch = self._channel(topic)
        type_name = ch.schema.name if ch.schema else ''
        kind = _SERIES_KINDS.get(type_name)
        if kind is None:
            raise ValueError(f'{self.path}: topic {topic} is {type_name or "untyped"}; series '
                             f'reads {", ".join(_SERIES_KINDS)}')
        if not ch.data:
            raise ValueError(f'{self.path}: topic {topic} has no messages')
        try:
            stamps, blocks, strings = cdr.extract(ch.data, kind)
        except (ValueError, struct.error) as exc:
            raise ValueError(f'{self.path}: topic {topic}: {exc}') from None
        order = np.argsort(stamps, kind='stable')
        out: dict[str, Any] = {
            't': stamps[order] * 1e-9,
            'log_time': np.asarray(ch.log_ns, dtype=np.int64)[order] * 1e-9,
            'frame_id': strings[0],
        }
        blocks = [b[order] for b in blocks]
        if kind == 'joint_state':
            out.update(names=list(strings[1:]), position=blocks[0], velocity=blocks[1],
                       effort=blocks[2])
        elif kind == 'wrench':
            out.update(force=blocks[0][:, :3], torque=blocks[0][:, 3:])
        else:
            out.update(position=blocks[0][:, :3], orientation=blocks[0][:, 3:])
        return out


    def table(self, topic: str) -> dict[str, np.ndarray]:
        """One topic as named columns of equal length, one row per message.

        ``t`` (s) is the header stamp where the type has one, else the log time; ``log_time``
        (s) follows. JointState, WrenchStamped and PoseStamped come from :meth:`series`, sorted
        by stamp: ``joint4.position``, ``joint4.velocity``, ``joint4.effort`` … per joint (the
        fields the messages fill);
        ``force.x`` … ``torque.z``; ``position.x`` … ``orientation.w``. Any other type is decoded
        and flattened, in log-time order: nested fields dotted, sequence items indexed
        (``status[3].values[0].value``); a field some messages lack is NaN (numbers) or ''.
        Frame ids and joint names, the same in every message, are not columns."""
        ch = self._channel(topic)
        if not ch.data:
            raise ValueError(f'{self.path}: topic {topic} has no messages')
        if _SERIES_KINDS.get(ch.schema.name if ch.schema else '') is not None:
            return _series_table(self.series(topic))
        rows = []
        for m in self.messages([topic], raw=False):
            row: dict[str, object] = {}
            _flatten(m.data, '', row)
            sec, nsec = row.get('header.stamp.sec'), row.get('header.stamp.nanosec')
            t_ns = (sec * 1_000_000_000 + nsec if isinstance(sec, int) and isinstance(nsec, int)
                    else m.log_time_ns)
            rows.append({'t': t_ns * 1e-9, 'log_time': m.log_time_ns * 1e-9, **row})
        names = list(dict.fromkeys(name for row in rows for name in row))
        return {name: _column([row.get(name) for row in rows]) for name in names}

    def dataframe(self, topic: str) -> Any:
        """:meth:`table` as a pandas DataFrame (pandas is optional: ModuleNotFoundError, naming
        it, where it is not installed)."""
        try:
            import pandas
        except ModuleNotFoundError:
            raise ModuleNotFoundError('BagReader.dataframe needs pandas (pip install pandas); '
                                      'BagReader.table gives the same columns as numpy arrays',
                                      name='pandas') from None
        return pandas.DataFrame(self.table(topic))


def _series_table(series: dict[str, Any]) -> dict[str, np.ndarray]:
    out = {'t': series['t'], 'log_time': series['log_time']}
    if 'names' in series:
        # a field no message fills (a command's position) has no columns
        fields = [f for f in ('position', 'velocity', 'effort') if series[f].shape[1]]
        for j, name in enumerate(series['names']):
            for field in fields:
                out[f'{name}.{field}'] = series[field][:, j]
    else:
        blocks = ({'force': 'xyz', 'torque': 'xyz'} if 'force' in series
                  else {'position': 'xyz', 'orientation': 'xyzw'})
        for block, axes in blocks.items():
            for i, axis in enumerate(axes):
                out[f'{block}.{axis}'] = series[block][:, i]
    return out


def _flatten(value: Any, name: str, row: dict[str, object]) -> None:
    """A decoded message into ``row``: dotted field names, indexed sequence items."""
    fields = getattr(type(value), '__slots__', None)
    if fields:
        for field_name in fields:
            _flatten(getattr(value, field_name), f'{name}.{field_name}' if name else field_name,
                     row)
    elif isinstance(value, (list, tuple, bytes, np.ndarray)):
        for i, item in enumerate(value):
            _flatten(item, f'{name}[{i}]', row)
    else:
        row[name] = value


def _column(values: list[object]) -> np.ndarray:
    """bool, int64 or float64 where every value is of that kind (a missing number: NaN), else
    strings ('' where missing)."""
    present = [v for v in values if v is not None]
    if all(isinstance(v, bool) for v in present) and len(present) == len(values):
        return np.array(values, dtype=bool)
    if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in present):
        if len(present) == len(values) and all(isinstance(v, int) for v in present):
            return np.array(values, dtype=np.int64)
        return np.array([np.nan if v is None else v for v in values], dtype=float)
    return np.array(['' if v is None else str(v) for v in values], dtype=object)


def _locate_mcap(path: Path) -> Path:
    if not path.exists():
        raise ValueError(f'{path}: no such file or directory')
    if path.is_file():
        return path
    metadata = path / 'metadata.yaml'
    if metadata.is_file():
        try:
            info = yaml.safe_load(metadata.read_text())['rosbag2_bagfile_information']
            files = [path / Path(p).name for p in info['relative_file_paths']]
        except (yaml.YAMLError, KeyError, TypeError) as exc:
            raise ValueError(f'{metadata}: not a rosbag2 metadata file ({exc!r})') from None
        if info.get('storage_identifier') != 'mcap':
            raise ValueError(f'{path}: storage {info.get("storage_identifier")!r}, '
                             'only mcap bags are read')
        if len(files) != 1:
            raise ValueError(f'{path}: {len(files)} storage files; one per bag is read')
        if not files[0].is_file():
            raise ValueError(f'{path}: storage file {files[0].name} named in metadata.yaml is '
                             'missing')
        return files[0]
    found = sorted(path.glob('*.mcap'))
    if len(found) != 1:
        raise ValueError(f'{path}: not a bag directory ({len(found)} .mcap files, '
                         'no metadata.yaml)')
    return found[0]
