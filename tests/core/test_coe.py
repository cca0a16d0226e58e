"""CoE: the object dictionary's checks and the SDO server, byte by byte."""
from __future__ import annotations

import struct

import pytest
from wire_app import LONG_TEXT, TestApplication

from ecat_arm_core.coe import (
    ABORT_COMMAND,
    ABORT_LENGTH,
    ABORT_NO_OBJECT,
    ABORT_NO_SUBINDEX,
    ABORT_RANGE,
    ABORT_READ_ONLY,
    ABORT_TOGGLE,
    CoeServer,
    Entry,
    ObjectDictionary,
    SdoAbort,
)

REQUEST = 2 << 12


def sdo(command: int, index: int, subindex: int, data: bytes = bytes(4)) -> bytes:
    return struct.pack('<HBHB', REQUEST, command, index, subindex) + data


def abort_code(reply: bytes) -> int:
    service, command, _, _, code = struct.unpack('<HBHBI', reply)
    assert (service >> 12, command) == (2, 0x80)
    return code


@pytest.fixture
def server() -> CoeServer:
    return CoeServer(TestApplication(0).dictionary, 128)


def test_expedited_upload_of_a_uint16_says_two_unused_bytes(server: CoeServer) -> None:
    reply = server.handle(sdo(0x40, 0x6072, 0))
    # scs 2, expedited, size indicated, n = 2 unused: 0x4B; value 1000 = e8 03.
    assert reply == struct.pack('<HBHB', 3 << 12, 0x4B, 0x6072, 0) + b'\xe8\x03\x00\x00'


def test_upload_of_an_empty_value_is_a_normal_upload_of_size_0(server: CoeServer) -> None:
    # Expedited would need "4 of 4 bytes unused", which its 2-bit field cannot say.
    assert server.dictionary.value(0x2101, 0) == ''
    reply = server.handle(sdo(0x40, 0x2101, 0))
    assert reply == struct.pack('<HBHBI', 3 << 12, 0x41, 0x2101, 0, 0)
    assert server.counts == {'upload_normal': 1}


def test_mailboxes_too_small_for_an_sdo_are_refused() -> None:
    with pytest.raises(ValueError, match='at least 16'):
        CoeServer(ObjectDictionary(), 15)


def test_expedited_download_stores_and_answers_0x60(server: CoeServer) -> None:
    reply = server.handle(sdo(0x2B, 0x6072, 0, b'\x34\x12\x00\x00'))
    assert reply == struct.pack('<HBHBI', 3 << 12, 0x60, 0x6072, 0, 0)
    assert server.dictionary.value(0x6072, 0) == 0x1234


def test_normal_upload_carries_the_size_and_the_data(server: CoeServer) -> None:
    reply = server.handle(sdo(0x40, 0x1008, 0))
    assert reply is not None
    service, command, index, subindex, size = struct.unpack_from('<HBHBI', reply)
    assert (service >> 12, command, index, size) == (3, 0x41, 0x1008, 20)
    assert reply[10:] == b'ecat_arm joint drive'


def test_segmented_upload_toggles_and_pads_the_last_segment(server: CoeServer) -> None:
    first = server.handle(sdo(0x40, 0x2100, 0))
    assert first is not None
    room = 128 - 6 - 10
    assert struct.unpack_from('<I', first, 6)[0] == 240 and first[10:] == LONG_TEXT[:room].encode()
    second = server.handle(sdo(0x60, 0x2100, 0))       # toggle 0
    assert second is not None and second[2] == 0x00      # more segments, toggle 0
    assert second[3:] == LONG_TEXT[room:room + 119].encode()
    third = server.handle(sdo(0x70, 0x2100, 0))        # toggle 1
    assert third is not None
    rest = LONG_TEXT[room + 119:].encode()                # 240 - 112 - 119 = 9 bytes
    assert third[2] == 0x11 and third[3:] == rest          # last, toggle 1, no padding (9 >= 7)


def test_segmented_upload_with_a_wrong_toggle_aborts(server: CoeServer) -> None:
    server.handle(sdo(0x40, 0x2100, 0))
    assert abort_code(server.handle(sdo(0x70, 0x2100, 0)) or b'') == ABORT_TOGGLE
    # The transfer is over: another segment request has nothing to continue.
    assert abort_code(server.handle(sdo(0x60, 0x2100, 0)) or b'') == ABORT_COMMAND


def test_segmented_download_assembles_the_segments(server: CoeServer) -> None:
    text = b'x' * 150
    first = struct.pack('<HBHBI', REQUEST, 0x21, 0x2101, 0, len(text)) + text[:100]
    assert server.handle(first) == struct.pack('<HBHBI', 3 << 12, 0x60, 0x2101, 0, 0)
    middle = struct.pack('<HB', REQUEST, 0x00) + text[100:146]
    assert server.handle(middle) == struct.pack('<HB', 3 << 12, 0x20) + bytes(7)
    # Last segment of 4 bytes in a minimum frame: 3 unused bytes, toggle 1.
    last = struct.pack('<HB', REQUEST, 0x10 | 0x01 | 3 << 1) + text[146:] + bytes(3)
    assert server.handle(last) == struct.pack('<HB', 3 << 12, 0x30) + bytes(7)
    assert server.dictionary.value(0x2101, 0) == 'x' * 150


def test_complete_access_upload_pads_subindex_zero_to_16_bits(server: CoeServer) -> None:
    reply = server.handle(sdo(0x50, 0x1C12, 0))
    assert reply is not None
    assert struct.unpack_from('<I', reply, 6)[0] == 4
    assert reply[10:] == b'\x01\x00\x00\x16'   # n = 1, padding, 0x1600
    reply = server.handle(sdo(0x50, 0x1600, 0))
    assert reply is not None
    assert reply[10:] == b'\x03\x00' + struct.pack('<3I', 0x60400010, 0x60600008, 0x60710010)


def test_complete_access_download_checks_read_only_entries() -> None:
    dictionary = ObjectDictionary([Entry(0x3000, 0, 'n', 'USINT', 'ro', 2),
                                   Entry(0x3000, 1, 'a', 'UINT', 'rw', 0),
                                   Entry(0x3000, 2, 'b', 'DINT', 'rw', 0)])
    server = CoeServer(dictionary, 128)
    data = b'\x02\x00' + struct.pack('<Hi', 7, -9)
    request = struct.pack('<HBHBI', REQUEST, 0x31, 0x3000, 0, len(data)) + data
    assert server.handle(request) == struct.pack('<HBHBI', 3 << 12, 0x60, 0x3000, 0, 0)
    assert (dictionary.value(0x3000, 1), dictionary.value(0x3000, 2)) == (7, -9)
    data = b'\x03\x00' + struct.pack('<Hi', 1, 1)   # changes the read-only count
    request = struct.pack('<HBHBI', REQUEST, 0x31, 0x3000, 0, len(data)) + data
    assert abort_code(server.handle(request) or b'') == ABORT_READ_ONLY
    assert dictionary.value(0x3000, 1) == 7         # nothing stored


@pytest.mark.parametrize(('request_', 'code'), [
    (sdo(0x40, 0x7777, 0), ABORT_NO_OBJECT),
    (sdo(0x40, 0x1018, 9), ABORT_NO_SUBINDEX),
    (sdo(0x2B, 0x1000, 0, bytes(4)), ABORT_READ_ONLY),
    (sdo(0x2F, 0x6072, 0, bytes(4)), ABORT_LENGTH),       # 1 byte into a UINT
    (sdo(0x2F, 0x2102, 0, b'\x02\x00\x00\x00'), ABORT_RANGE),
    (sdo(0xE0, 0x6072, 0), ABORT_COMMAND),                 # command specifier 7
])
def test_refused_requests_abort_with_their_code(server: CoeServer, request_: bytes,
                                                code: int) -> None:
    reply = server.handle(request_)
    assert reply is not None and abort_code(reply) == code
    assert reply[3:6] == request_[3:6]                     # index and subindex echoed


def test_abort_request_ends_a_transfer_without_reply(server: CoeServer) -> None:
    server.handle(sdo(0x40, 0x2100, 0))
    assert server.handle(sdo(0x80, 0x2100, 0)) is None
    assert abort_code(server.handle(sdo(0x60, 0x2100, 0)) or b'') == ABORT_COMMAND


def test_on_write_can_refuse_after_validation() -> None:
    dictionary = TestApplication(0).dictionary
    seen = []

    def refuse_big(entry: Entry, value: int | str) -> None:
        seen.append((entry.index, value))
        if isinstance(value, int) and value > 2000:
            raise SdoAbort(0x06090031)

    dictionary.on_write = refuse_big
    server = CoeServer(dictionary, 128)
    assert abort_code(server.handle(sdo(0x2B, 0x6072, 0, b'\xd1\x07\x00\x00')) or b'') \
        == 0x06090031
    assert dictionary.value(0x6072, 0) == 1000 and seen == [(0x6072, 2001)]
    server.handle(sdo(0x2B, 0x6072, 0, b'\xd0\x07\x00\x00'))
    assert dictionary.value(0x6072, 0) == 2000


def test_dictionary_rejects_bad_definitions_with_value_error() -> None:
    dictionary = ObjectDictionary([Entry(0x6040, 0, 'cw', 'UINT', 'rw', 0)])
    with pytest.raises(ValueError, match='twice'):
        dictionary.add(Entry(0x6040, 0, 'cw', 'UINT', 'rw', 0))
    with pytest.raises(ValueError, match='not a SINT'):
        dictionary.add(Entry(0x6060, 0, 'mode', 'SINT', 'rw', 200))
    with pytest.raises(ValueError, match='not a UINT'):
        dictionary.set_value(0x6040, 0, -1)
