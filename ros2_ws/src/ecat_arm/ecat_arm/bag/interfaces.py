"""Message definitions and type hashes from the installed interface packages.

What rosbag2 puts in a bag for each type, built the way ``ros2 bag record`` builds it
(rosbag2_cpp's local message definition source): the ``.msg`` text of the type, followed by the
text of every type it depends on, each once, depth first in sorted order, each introduced by
a line of 80 ``=`` and ``MSG: pkg/Type``. The RIHS01 type hash (REP 2011) is read from the
``.json`` type description that rosidl generates next to the ``.msg``.

No rclpy here: the files are found through ``AMENT_PREFIX_PATH`` (and this Python's prefix).
"""
from __future__ import annotations

import json
import os
import re
import struct
import sys
from functools import cache
from pathlib import Path

DELIMITER = '=' * 80 + '\n'
# A field line starts with its type: "pkg/Type name", "Type[] name", "float64[3] name".
_FIELD_TYPE = re.compile(r'(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+')
_PRIMITIVES = frozenset({'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16',
                         'uint16', 'int32', 'uint32', 'int64', 'uint64', 'string'})
_FULL_NAME = re.compile(r'^([a-zA-Z][a-zA-Z0-9_]*)/msg/([a-zA-Z][a-zA-Z0-9_]*)$')
_SHORT_NAME = re.compile(r'^([a-zA-Z][a-zA-Z0-9_]*)/([a-zA-Z][a-zA-Z0-9_]*)$')


def share_dirs() -> list[Path]:
    """``<prefix>/share`` of every prefix in AMENT_PREFIX_PATH, then this Python's prefix."""
    prefixes = [p for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]
    if sys.prefix not in prefixes:
        prefixes.append(sys.prefix)
    return [Path(p) / 'share' for p in prefixes]


def split_type_name(type_name: str) -> tuple[str, str]:
    """``'sensor_msgs/msg/JointState'`` → ``('sensor_msgs', 'JointState')``."""
    match = _FULL_NAME.match(type_name)
    if match is None:
        raise ValueError(f'message type {type_name!r} is not of the form pkg/msg/Type')
    return match.group(1), match.group(2)


def _interface_file(package: str, name: str, suffix: str) -> Path:
    for share in share_dirs():
        path = share / package / 'msg' / f'{name}{suffix}'
        if path.is_file():
            return path
    raise ValueError(f'no interface file {package}/msg/{name}{suffix} in any share directory of '
                     'AMENT_PREFIX_PATH (is the interface package installed?)')


@cache
def _msg_text(short_name: str) -> str:
    match = _SHORT_NAME.match(short_name)
    if match is None:
        raise ValueError(f'dependency {short_name!r} is not of the form pkg/Type')
    return _interface_file(match.group(1), match.group(2), '.msg').read_text()


def _dependencies(text: str, package: str) -> list[str]:
    deps = set()
    for match in _FIELD_TYPE.finditer(text):
        field_type = match.group(1)
        if field_type in _PRIMITIVES:
            continue
        deps.add(field_type if '/' in field_type else f'{package}/{field_type}')
    return sorted(deps)


def _with_dependencies(text: str, package: str, what: str) -> str:
    """``text`` followed by the definition of every type it depends on (module docstring)."""
    seen: set[str] = set()

    def expand(text: str, package: str, depth: int) -> str:
        if depth > 50:
            raise ValueError(f'definition of {what} nests deeper than 50 levels')
        for dep in _dependencies(text, package):
            if dep not in seen:
                seen.add(dep)
                text += '\n' + DELIMITER + f'MSG: {dep}\n' + expand(_msg_text(dep),
                                                                  dep.split('/')[0], depth + 1)
        return text

    return expand(text, package, 0)


@cache
def message_definition(type_name: str) -> str:
    """The ``ros2msg`` schema text rosbag2 writes for ``type_name`` (pkg/msg/Type)."""
    package, name = split_type_name(type_name)
    return _with_dependencies(_msg_text(f'{package}/{name}'), package, type_name)


_SERVICE_NAME = re.compile(r'^([a-zA-Z][a-zA-Z0-9_]*)/srv/([a-zA-Z][a-zA-Z0-9_]*)$')


@cache
def service_definitions(type_name: str) -> tuple[str, str]:
    """The ``ros2msg`` schema texts of a service's request and response (pkg/srv/Type): the
    two halves of its ``.srv``, each with its dependencies as :func:`message_definition`."""
    match = _SERVICE_NAME.match(type_name)
    if match is None:
        raise ValueError(f'service type {type_name!r} is not of the form pkg/srv/Type')
    package, name = match.groups()
    for share in share_dirs():
        path = share / package / 'srv' / f'{name}.srv'
        if path.is_file():
            break
    else:
        raise ValueError(f'no interface file {package}/srv/{name}.srv in any share directory '
                         'of AMENT_PREFIX_PATH (is the interface package installed?)')
    parts = re.split(r'^---[ \t]*\n?', path.read_text(), maxsplit=1, flags=re.MULTILINE)
    if len(parts) != 2:
        raise ValueError(f'{path} has no --- line between request and response')
    return (_with_dependencies(parts[0], package, type_name),
            _with_dependencies(parts[1], package, type_name))


@cache
def type_hash(type_name: str) -> str:
    """The RIHS01 type description hash of ``type_name``, from its ``.json`` description."""
    package, name = split_type_name(type_name)
    path = _interface_file(package, name, '.json')
    for entry in json.loads(path.read_text()).get('type_hashes', []):
        if entry.get('type_name') == type_name:
            return str(entry['hash_string'])
    raise ValueError(f'{path} holds no type hash for {type_name}')


_WIDE_SEQUENCE = re.compile(r'(?:^|\n)\s*(?:float64|int64|uint64)\[(?:<=\d+)?\]\s')


@cache
def has_wide_sequence(type_name: str) -> bool:
    """Whether ``type_name`` (or a type it contains) has a sequence of 8-byte numbers, the case
    in which ``serialize_message`` returns stray bytes after the message when it is empty."""
    return _WIDE_SEQUENCE.search(message_definition(type_name)) is not None


_STAMP = {1: struct.Struct('<iI'), 0: struct.Struct('>iI')}  # by the encapsulation's byte 1


def header_stamp_ns(data: bytes) -> int | None:
    """The stamp (ns) of a serialized message whose type :func:`starts_with_stamp`: the 8 bytes
    after the CDR encapsulation header, in its byte order; None when the message is too short.
    A zero stamp too is a stamp: in simulated time it is cycle 0, not "unstamped"."""
    if len(data) < 12:
        return None
    sec, nsec = _STAMP[data[1] & 1].unpack_from(data, 4)
    return sec * 1_000_000_000 + nsec


@cache
def starts_with_stamp(type_name: str) -> bool:
    """Whether the first field of ``type_name`` is a std_msgs/Header or a builtin Time, so that
    the 8 bytes after the CDR encapsulation header are its stamp (sec, nanosec)."""
    package, name = split_type_name(type_name)
    for line in _msg_text(f'{package}/{name}').splitlines():
        tokens = line.split('#', 1)[0].split()
        if len(tokens) < 2 or '=' in line.split('#', 1)[0]:
            continue  # blank, comment or constant
        field_type = tokens[0] if '/' in tokens[0] else f'{package}/{tokens[0]}'
        return field_type in ('std_msgs/Header', 'builtin_interfaces/Time')
    return False
