"""CANopen over EtherCAT (CoE): an object dictionary and the SDO server of one slave.

Modelled after ETG.1000.6 (EtherCAT application layer, clause 5.6, CoE) and CiA 301 (object
dictionary, SDO abort codes). The server answers the CoE part of a mailbox message (the CoE
header and what follows; the 6-byte mailbox header is the ESC's business, see ``esc.py``):

- SDO download: expedited, normal, segmented (toggle bit), complete access (CA);
- SDO upload: expedited (1 to 4 bytes), normal (also for an empty value, e.g. an empty
  VISIBLE_STRING: expedited cannot say 0 bytes), segmented (toggle bit), complete access;
- abort transfer requests from the master (they end a segmented transfer, no reply);
- anything else is answered with an abort, code 0x05040001 (command specifier unknown).

Complete access transfers a whole index: subindex 0 first as 16 bits (an 8-bit value and a
padding byte, as SOEM's ``ec_PDOassignt``/``ec_PDOdesct`` expect) when the access starts at
subindex 0, then every entry in subindex order, each in its own byte size (no bit packing:
this dictionary holds no BOOL in records). The SDO information service is not offered: the
SII/ESI declare it unsupported, so a master does not ask.

Data types are named as in CiA 301 (``BOOL``, ``SINT``, ``INT``, ``DINT``, ``USINT``,
``UINT``, ``UDINT``, ``VISIBLE_STRING``) with their CoE data type codes (ETG.1000.6
Table 64) for the SII's PDO entries.
"""
from __future__ import annotations

import struct
from collections.abc import Callable
from dataclasses import dataclass
from typing import Final

#: CiA 301 / ETG.1000.6 SDO abort codes used here.
ABORT_TOGGLE: Final = 0x05030000
ABORT_COMMAND: Final = 0x05040001
ABORT_UNSUPPORTED_ACCESS: Final = 0x06010000
ABORT_READ_ONLY: Final = 0x06010002
ABORT_NO_OBJECT: Final = 0x06020000
ABORT_LENGTH: Final = 0x06070010
ABORT_NO_SUBINDEX: Final = 0x06090011
ABORT_RANGE: Final = 0x06090030
ABORT_GENERAL: Final = 0x08000000

#: CoE data type: (code, size in bytes (0: variable), struct format (''/string)).
DATA_TYPES: Final[dict[str, tuple[int, int, str]]] = {
    'BOOL': (0x0001, 1, '<B'),
    'SINT': (0x0002, 1, '<b'),
    'INT': (0x0003, 2, '<h'),
    'DINT': (0x0004, 4, '<i'),
    'USINT': (0x0005, 1, '<B'),
    'UINT': (0x0006, 2, '<H'),
    'UDINT': (0x0007, 4, '<I'),
    'VISIBLE_STRING': (0x0009, 0, ''),
}

_INT_RANGES: Final = {
    'BOOL': (0, 1), 'SINT': (-0x80, 0x7F), 'INT': (-0x8000, 0x7FFF),
    'DINT': (-0x80000000, 0x7FFFFFFF), 'USINT': (0, 0xFF), 'UINT': (0, 0xFFFF),
    'UDINT': (0, 0xFFFFFFFF),
}

# CoE header service numbers (ETG.1000.6 Table 29) and SDO command specifiers (CiA 301).
_SDO_REQUEST: Final = 2
_SDO_RESPONSE: Final = 3
_CCS_DOWNLOAD_SEGMENT: Final = 0
_CCS_DOWNLOAD: Final = 1
_CCS_UPLOAD: Final = 2
_CCS_UPLOAD_SEGMENT: Final = 3
_CCS_ABORT: Final = 4
_COMPLETE_ACCESS: Final = 0x10
_TOGGLE: Final = 0x10
# A segment is padded to 7 data bytes; an SDO frame (CoE header + command + index +
# subindex + 4 data bytes) is at least 10 bytes.
_MIN_SEGMENT: Final = 7
_SDO_HEADER: Final = 10


class SdoAbort(Exception):
    """An SDO transfer refused with a CiA 301 abort code."""

    def __init__(self, code: int, message: str = '') -> None:
        super().__init__(f'SDO abort 0x{code:08X}' + (f': {message}' if message else ''))
        self.code = code


@dataclass
class Entry:
    """One object dictionary entry (an index:subindex) with its current value."""
    index: int
    subindex: int
    name: str
    data_type: str
    access: str
    value: int | str

    @property
    def type_code(self) -> int:
        """The CoE data type code (ETG.1000.6 Table 64)."""
        return DATA_TYPES[self.data_type][0]

    @property
    def bit_length(self) -> int:
        return len(encode(self.data_type, self.value)) * 8


def encode(data_type: str, value: int | str) -> bytes:
    """The little-endian bytes of ``value`` as ``data_type``; ValueError if out of range."""
    if data_type == 'VISIBLE_STRING':
        if not isinstance(value, str):
            raise ValueError(f'a VISIBLE_STRING value must be a str, not {value!r}')
        return value.encode('latin-1')
    if data_type not in _INT_RANGES:
        raise ValueError(f'unknown CoE data type {data_type!r}')
    low, high = _INT_RANGES[data_type]
    if isinstance(value, str) or isinstance(value, bool) or not low <= value <= high:
        raise ValueError(f'{value!r} is not a {data_type} ({low}..{high})')
    return struct.pack(DATA_TYPES[data_type][2], value)


def decode(data_type: str, data: bytes) -> int | str:
    """The value of ``data`` as ``data_type`` (its length must fit the type)."""
    if data_type == 'VISIBLE_STRING':
        return bytes(data).decode('latin-1')
    value: int = struct.unpack(DATA_TYPES[data_type][2], data)[0]
    return value


class ObjectDictionary:
    """The entries of one slave, addressed by (index, subindex).

    ``on_write(entry, value)`` is called for every SDO write after the value was checked and
    before it is stored; it may raise :class:`SdoAbort` to refuse it (the application's own
    checks). The application itself reads values with :meth:`value` and updates them, also
    read-only ones, with :meth:`set_value`.
    """

    def __init__(self, entries: list[Entry] | None = None) -> None:
        self._entries: dict[tuple[int, int], Entry] = {}
        self._objects: dict[int, list[Entry]] = {}
        self.on_write: Callable[[Entry, int | str], None] | None = None
        for entry in entries or []:
            self.add(entry)

    def add(self, entry: Entry) -> None:
        key = (entry.index, entry.subindex)
        if key in self._entries:
            raise ValueError(f'object 0x{entry.index:04X}:{entry.subindex:02X} is defined twice')
        if entry.access not in ('ro', 'rw'):
            raise ValueError(f'0x{entry.index:04X}:{entry.subindex:02X}: access must be ro or '
                             f'rw, not {entry.access!r}')
        if not 0 <= entry.index <= 0xFFFF or not 0 <= entry.subindex <= 0xFF:
            raise ValueError(f'index/subindex out of range: {entry.index}:{entry.subindex}')
        encode(entry.data_type, entry.value)
        self._entries[key] = entry
        subs = self._objects.setdefault(entry.index, [])
        subs.append(entry)
        subs.sort(key=lambda e: e.subindex)

    def __contains__(self, key: tuple[int, int]) -> bool:
        return key in self._entries

    def entry(self, index: int, subindex: int) -> Entry:
        """The entry, or SdoAbort 0x06020000 / 0x06090011 if there is none."""
        entry = self._entries.get((index, subindex))
        if entry is None:
            if index not in self._objects:
                raise SdoAbort(ABORT_NO_OBJECT, f'no object 0x{index:04X}')
            raise SdoAbort(ABORT_NO_SUBINDEX, f'no subindex 0x{index:04X}:{subindex:02X}')
        return entry

    def value(self, index: int, subindex: int) -> int | str:
        return self.entry(index, subindex).value

    def set_value(self, index: int, subindex: int, value: int | str) -> None:
        """Set a value as the application (no access check, no ``on_write``)."""
        entry = self.entry(index, subindex)
        encode(entry.data_type, value)
        entry.value = value

    def read(self, index: int, subindex: int) -> bytes:
        entry = self.entry(index, subindex)
        return encode(entry.data_type, entry.value)

    def write(self, index: int, subindex: int, data: bytes) -> None:
        entry = self.entry(index, subindex)
        value = self._checked(entry, data)
        if self.on_write is not None:
            self.on_write(entry, value)
        entry.value = value

    def read_complete(self, index: int, subindex: int) -> bytes:
        """Complete access upload of ``index`` from subindex 0 or 1 (ETG.1000.6 5.6.2)."""
        parts = []
        for entry in self._complete(index, subindex):
            data = encode(entry.data_type, entry.value)
            parts.append(data + b'\x00' if entry.subindex == 0 else data)
        return b''.join(parts)

    def write_complete(self, index: int, subindex: int, data: bytes) -> None:
        """Complete access download: every entry of ``index`` from ``subindex`` in one go.

        A read-only entry may only be "written" with its current value (a master writes the
        whole object, subindex 0 included); nothing is stored unless every entry is accepted.
        """
        values: list[tuple[Entry, int | str]] = []
        offset = 0
        for entry in self._complete(index, subindex):
            size = len(encode(entry.data_type, entry.value))
            if entry.data_type == 'VISIBLE_STRING':
                raise SdoAbort(ABORT_UNSUPPORTED_ACCESS, 'complete access to a string object')
            chunk = data[offset:offset + size]
            offset += size + (1 if entry.subindex == 0 else 0)
            if len(chunk) < size:
                raise SdoAbort(ABORT_LENGTH, f'complete access data too short for 0x{index:04X}')
            value = decode(entry.data_type, chunk)
            if entry.access == 'ro':
                if value != entry.value:
                    raise SdoAbort(ABORT_READ_ONLY,
                                   f'0x{index:04X}:{entry.subindex:02X} is read-only')
                continue
            values.append((entry, self._checked(entry, chunk)))
        if offset != len(data):
            raise SdoAbort(ABORT_LENGTH, f'complete access data too long for 0x{index:04X}')
        if self.on_write is not None:
            for entry, value in values:
                self.on_write(entry, value)
        for entry, value in values:
            entry.value = value

    def _complete(self, index: int, subindex: int) -> list[Entry]:
        if index not in self._objects:
            raise SdoAbort(ABORT_NO_OBJECT, f'no object 0x{index:04X}')
        if subindex > 1:
            raise SdoAbort(ABORT_UNSUPPORTED_ACCESS, 'complete access starts at subindex 0 or 1')
        return [e for e in self._objects[index] if e.subindex >= subindex]

    @staticmethod
    def _checked(entry: Entry, data: bytes) -> int | str:
        if entry.access != 'rw':
            raise SdoAbort(ABORT_READ_ONLY,
                           f'0x{entry.index:04X}:{entry.subindex:02X} is read-only')
        size = DATA_TYPES[entry.data_type][1]
        if size and len(data) != size:
            raise SdoAbort(ABORT_LENGTH, f'{entry.data_type} takes {size} bytes, not {len(data)}')
        value = decode(entry.data_type, data)
        if entry.data_type == 'BOOL' and value not in (0, 1):
            raise SdoAbort(ABORT_RANGE, f'BOOL value {value}')
        return value


@dataclass
class _Transfer:
    """A segmented transfer in progress."""
    upload: bool
    index: int
    subindex: int
    complete: bool
    data: bytearray
    size: int
    toggle: int = 0


class CoeServer:
    """Answers the SDO requests of one slave's mailbox.

    ``mailbox_in`` is the size of SM1 (slave -> master) in bytes, mailbox header included: what
    one response carries before the server goes to segments. (What one request carries is
    bounded by SM0, which the ESC checks against the mailbox header's length.)
    """

    def __init__(self, dictionary: ObjectDictionary, mailbox_in: int) -> None:
        if mailbox_in < 6 + _SDO_HEADER:
            raise ValueError(f'a mailbox of {mailbox_in} bytes is too small for CoE (at least '
                             f'{6 + _SDO_HEADER})')
        self.dictionary = dictionary
        self.mailbox_in = mailbox_in
        self._transfer: _Transfer | None = None
        #: Requests served, by kind (for tests and diagnostics).
        self.counts: dict[str, int] = {}

    def handle(self, request: bytes) -> bytes | None:
        """The CoE response to ``request`` (CoE header onwards), or None if none is due."""
        if len(request) < 6 or (request[1] >> 4) != _SDO_REQUEST:
            # Not an SDO request (emergency, PDO, SDO information): not served here.
            self._count('unsupported')
            return self._abort(0, 0, ABORT_COMMAND)
        command = request[2]
        index, subindex = struct.unpack_from('<HB', request, 3)
        ccs = command >> 5
        try:
            if ccs == _CCS_DOWNLOAD:
                return self._download(request, command, index, subindex)
            if ccs == _CCS_UPLOAD:
                return self._upload(command, index, subindex)
            if ccs == _CCS_DOWNLOAD_SEGMENT:
                return self._download_segment(request, command)
            if ccs == _CCS_UPLOAD_SEGMENT:
                return self._upload_segment(command)
            if ccs == _CCS_ABORT:
                self._count('abort_request')
                self._transfer = None
                return None
            raise SdoAbort(ABORT_COMMAND, f'command specifier {ccs}')
        except SdoAbort as abort:
            self._count('aborted')
            if self._transfer is not None:
                index, subindex = self._transfer.index, self._transfer.subindex
            self._transfer = None
            return self._abort(index, subindex, abort.code)

    def _count(self, kind: str) -> None:
        self.counts[kind] = self.counts.get(kind, 0) + 1

    @staticmethod
    def _frame(command: int, payload: bytes) -> bytes:
        return struct.pack('<HB', _SDO_RESPONSE << 12, command) + payload

    @staticmethod
    def _abort(index: int, subindex: int, code: int) -> bytes:
        # An abort travels as an SDO request service (ETG.1000.6 5.6.2.7).
        return struct.pack('<HBHBI', _SDO_REQUEST << 12, 0x80, index, subindex, code)

    def _download(self, request: bytes, command: int, index: int, subindex: int) -> bytes:
        self._transfer = None
        complete = bool(command & _COMPLETE_ACCESS)
        if command & 0x02:  # expedited: the data in the 4 bytes of the request
            if complete:
                raise SdoAbort(ABORT_UNSUPPORTED_ACCESS, 'expedited complete access')
            size = 4 - ((command >> 2) & 0x03) if command & 0x01 else 4
            self._count('download_expedited')
            self._store(index, subindex, False, bytes(request[6:6 + size]))
        else:
            if len(request) < _SDO_HEADER:
                raise SdoAbort(ABORT_LENGTH, 'download request without a size')
            size = struct.unpack_from('<I', request, 6)[0]
            data = bytearray(request[_SDO_HEADER:])
            if len(data) >= size:
                self._count('download_complete' if complete else 'download_normal')
                self._store(index, subindex, complete, bytes(data[:size]))
            else:
                self._count('download_segmented')
                # Check the target now, as a real slave does before taking segments.
                if complete:
                    self.dictionary._complete(index, subindex)
                else:
                    self.dictionary.entry(index, subindex)
                self._transfer = _Transfer(False, index, subindex, complete, data, size)
        return self._frame(0x60, struct.pack('<HBI', index, subindex, 0))

    def _store(self, index: int, subindex: int, complete: bool, data: bytes) -> None:
        if complete:
            self.dictionary.write_complete(index, subindex, data)
        else:
            self.dictionary.write(index, subindex, data)

    def _download_segment(self, request: bytes, command: int) -> bytes:
        transfer = self._transfer
        if transfer is None or transfer.upload:
            raise SdoAbort(ABORT_COMMAND, 'download segment without a download')
        if (command & _TOGGLE) != transfer.toggle:
            raise SdoAbort(ABORT_TOGGLE, 'toggle bit not alternated')
        data = request[3:]
        if len(request) == _SDO_HEADER:  # a minimum-size segment says how much is padding
            data = data[:_MIN_SEGMENT - ((command >> 1) & 0x07)]
        transfer.data.extend(data)
        transfer.toggle ^= _TOGGLE
        last = bool(command & 0x01)
        if len(transfer.data) > transfer.size or (last and len(transfer.data) != transfer.size):
            raise SdoAbort(ABORT_LENGTH, f'{len(transfer.data)} bytes for {transfer.size}')
        if last:
            self._transfer = None
            self._store(transfer.index, transfer.subindex, transfer.complete,
                        bytes(transfer.data))
        return self._frame(0x20 | (command & _TOGGLE), bytes(_MIN_SEGMENT))

    def _upload(self, command: int, index: int, subindex: int) -> bytes:
        self._transfer = None
        complete = bool(command & _COMPLETE_ACCESS)
        if complete:
            data = self.dictionary.read_complete(index, subindex)
        else:
            data = self.dictionary.read(index, subindex)
        # Expedited for 1 to 4 bytes: its 2-bit "unused bytes" field cannot say 4 of 4, so
        # an empty value goes as a normal upload of size 0.
        if 0 < len(data) <= 4 and not complete:
            self._count('upload_expedited')
            command = 0x43 | ((4 - len(data)) << 2)
            return self._frame(command, struct.pack('<HB', index, subindex)
                               + data.ljust(4, b'\x00'))
        # Normal upload: as much as fits in SM1 after the mailbox header and the SDO header.
        room = self.mailbox_in - 6 - _SDO_HEADER
        head = struct.pack('<HBI', index, subindex, len(data)) + data[:room]
        if len(data) > room:
            self._count('upload_segmented')
            self._transfer = _Transfer(True, index, subindex, complete,
                                       bytearray(data[room:]), len(data))
        else:
            self._count('upload_complete' if complete else 'upload_normal')
        return self._frame(0x41 | (command & _COMPLETE_ACCESS), head)

    def _upload_segment(self, command: int) -> bytes:
        transfer = self._transfer
        if transfer is None or not transfer.upload:
            raise SdoAbort(ABORT_COMMAND, 'upload segment without an upload')
        if (command & _TOGGLE) != transfer.toggle:
            raise SdoAbort(ABORT_TOGGLE, 'toggle bit not alternated')
        room = self.mailbox_in - 6 - 3
        chunk = bytes(transfer.data[:room])
        del transfer.data[:room]
        transfer.toggle ^= _TOGGLE
        response = command & _TOGGLE
        if not transfer.data:
            self._transfer = None
            response |= 0x01
            if len(chunk) < _MIN_SEGMENT:
                response |= (_MIN_SEGMENT - len(chunk)) << 1
                chunk = chunk.ljust(_MIN_SEGMENT, b'\x00')
        return self._frame(response, chunk)
