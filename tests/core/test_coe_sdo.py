"""CoE, the corners: data type ranges, every abort code and message, the command specifiers of
each transfer kind byte by byte, segment toggles and padding, and the request counters."""
from __future__ import annotations

import struct

import pytest

from ecat_arm_core.coe import (
    ABORT_COMMAND,
    ABORT_LENGTH,
    ABORT_NO_OBJECT,
    ABORT_NO_SUBINDEX,
    ABORT_RANGE,
    ABORT_READ_ONLY,
    ABORT_TOGGLE,
    ABORT_UNSUPPORTED_ACCESS,
    CoeServer,
    Entry,
    ObjectDictionary,
    SdoAbort,
    decode,
    encode,
)

REQUEST = 2 << 12
RESPONSE = 3 << 12


def sdo(command: int, index: int, subindex: int, data: bytes = bytes(4)) -> bytes:
    return struct.pack('<HBHB', REQUEST, command, index, subindex) + data


def segment(command: int, data: bytes) -> bytes:
    return struct.pack('<HB', REQUEST, command) + data


def abort(index: int, subindex: int, code: int) -> bytes:
    return struct.pack('<HBHBI', REQUEST, 0x80, index, subindex, code)


def ok_download(index: int, subindex: int) -> bytes:
    return struct.pack('<HBHBI', RESPONSE, 0x60, index, subindex, 0)


def dictionary() -> ObjectDictionary:
    """High indices and subindices (above 0x7FFF / 0x7F) and one object of each kind."""
    return ObjectDictionary([
        Entry(0x8000, 0x81, 'byte', 'USINT', 'rw', 0x5A),
        Entry(0x8001, 0x90, 'dword', 'UDINT', 'rw', 0x11223344),
        Entry(0x8002, 0xC0, 'text', 'VISIBLE_STRING', 'rw', 'hello'),
        Entry(0x8003, 0, 'word', 'UINT', 'rw', 0xBEEF),
        Entry(0x3000, 0, 'count', 'USINT', 'ro', 2),
        Entry(0x3000, 1, 'a', 'UINT', 'rw', 0x0102),
        Entry(0x3000, 2, 'b', 'DINT', 'rw', -2),
        Entry(0x3001, 0, 'flag', 'BOOL', 'rw', 1),
        Entry(0x3002, 0, 'name', 'VISIBLE_STRING', 'rw', 'ab'),
        Entry(0x3002, 1, 'x', 'UINT', 'rw', 0),
        Entry(0x3003, 0, 'ro word', 'UINT', 'ro', 7),
        Entry(0x3004, 0, 'text', 'VISIBLE_STRING', 'rw', ''),
    ])


@pytest.fixture
def server() -> CoeServer:
    return CoeServer(dictionary(), 32)     # room 16 in an upload, 23 in a segment


# -- data types -------------------------------------------------------------------------------

@pytest.mark.parametrize(('data_type', 'low', 'high', 'size'), [
    ('BOOL', 0, 1, 1), ('SINT', -0x80, 0x7F, 1), ('INT', -0x8000, 0x7FFF, 2),
    ('DINT', -0x80000000, 0x7FFFFFFF, 4), ('USINT', 0, 0xFF, 1), ('UINT', 0, 0xFFFF, 2),
    ('UDINT', 0, 0xFFFFFFFF, 4),
])
def test_encode_takes_a_type_range_to_its_limits_and_not_one_past(
        data_type: str, low: int, high: int, size: int) -> None:
    assert len(encode(data_type, low)) == len(encode(data_type, high)) == size
    assert decode(data_type, encode(data_type, low)) == low
    assert decode(data_type, encode(data_type, high)) == high
    for value in (low - 1, high + 1):
        message = rf'^{value} is not a {data_type} \({low}\.\.{high}\)$'
        with pytest.raises(ValueError, match=message):
            encode(data_type, value)


def test_encode_is_little_endian() -> None:
    assert encode('UDINT', 0x11223344) == b'\x44\x33\x22\x11'
    assert encode('INT', -2) == b'\xfe\xff'


def test_encode_refuses_a_str_or_a_bool_for_an_integer_type() -> None:
    with pytest.raises(ValueError, match=r"^'7' is not a UINT \(0\.\.65535\)$"):
        encode('UINT', '7')
    with pytest.raises(ValueError, match=r'^True is not a BOOL \(0\.\.1\)$'):
        encode('BOOL', True)


def test_encode_refuses_a_non_str_string_and_an_unknown_type() -> None:
    with pytest.raises(ValueError, match='^a VISIBLE_STRING value must be a str, not 5$'):
        encode('VISIBLE_STRING', 5)
    with pytest.raises(ValueError, match="^unknown CoE data type 'REAL'$"):
        encode('REAL', 1)


def test_strings_are_latin_1() -> None:
    assert encode('VISIBLE_STRING', 'é') == b'\xe9'
    assert decode('VISIBLE_STRING', b'\xe9') == 'é'


def test_sdo_abort_text_shows_the_code_and_the_message() -> None:
    assert str(SdoAbort(0x05030000)) == 'SDO abort 0x05030000'
    assert str(SdoAbort(0x06020000, 'no object')) == 'SDO abort 0x06020000: no object'
    assert SdoAbort(0x06020000, 'x').code == 0x06020000


# -- the dictionary ---------------------------------------------------------------------------

def test_dictionary_membership() -> None:
    d = dictionary()
    assert (0x8000, 0x81) in d and (0x8000, 0x80) not in d


def test_index_and_subindex_limits_are_accepted_one_past_refused() -> None:
    d = ObjectDictionary([Entry(0x0000, 0x00, 'a', 'USINT', 'rw', 0),
                          Entry(0xFFFF, 0xFF, 'b', 'USINT', 'rw', 0)])
    assert (0, 0) in d and (0xFFFF, 0xFF) in d
    with pytest.raises(ValueError, match=r'^index/subindex out of range: 65536:0$'):
        d.add(Entry(0x10000, 0, 'c', 'USINT', 'rw', 0))
    with pytest.raises(ValueError, match=r'^index/subindex out of range: 1:256$'):
        d.add(Entry(1, 0x100, 'c', 'USINT', 'rw', 0))
    with pytest.raises(ValueError, match=r'^index/subindex out of range: -1:0$'):
        d.add(Entry(-1, 0, 'c', 'USINT', 'rw', 0))


def test_access_other_than_ro_or_rw_is_refused() -> None:
    with pytest.raises(ValueError, match=r"^0x3000:01: access must be ro or rw, not 'wo'$"):
        ObjectDictionary([Entry(0x3000, 1, 'a', 'UINT', 'wo', 0)])


def test_missing_objects_and_subindices_abort_with_their_messages() -> None:
    d = dictionary()
    with pytest.raises(SdoAbort, match='^SDO abort 0x06020000: no object 0x7777$') as error:
        d.entry(0x7777, 0)
    assert error.value.code == ABORT_NO_OBJECT
    with pytest.raises(SdoAbort, match='^SDO abort 0x06090011: no subindex 0x3000:09$') as error:
        d.value(0x3000, 9)
    assert error.value.code == ABORT_NO_SUBINDEX


def test_set_value_stores_without_access_check() -> None:
    d = dictionary()
    d.set_value(0x3003, 0, 9)
    assert d.value(0x3003, 0) == 9 and d.read(0x3003, 0) == b'\x09\x00'


@pytest.mark.parametrize(('index', 'data', 'code', 'message'), [
    (0x3003, b'\x01\x00', ABORT_READ_ONLY, '0x3003:00 is read-only'),
    (0x8003, b'\x01', ABORT_LENGTH, 'UINT takes 2 bytes, not 1'),
    (0x8003, b'\x01\x02\x03', ABORT_LENGTH, 'UINT takes 2 bytes, not 3'),
    (0x3001, b'\x02', ABORT_RANGE, 'BOOL value 2'),
])
def test_writes_are_checked_with_code_and_message(index: int, data: bytes, code: int,
                                                   message: str) -> None:
    with pytest.raises(SdoAbort, match=f'^SDO abort 0x{code:08X}: {message}$'):
        dictionary().write(index, 0, data)


def test_bool_takes_0_and_1() -> None:
    d = dictionary()
    d.write(0x3001, 0, b'\x00')
    assert d.value(0x3001, 0) == 0
    d.write(0x3001, 0, b'\x01')
    assert d.value(0x3001, 0) == 1


def test_complete_read_from_subindex_1_has_no_count_and_no_padding() -> None:
    assert dictionary().read_complete(0x3000, 1) == b'\x02\x01' + b'\xfe\xff\xff\xff'
    assert dictionary().read_complete(0x3000, 0) == b'\x02\x00\x02\x01\xfe\xff\xff\xff'


@pytest.mark.parametrize(('index', 'subindex', 'code', 'message'), [
    (0x7777, 0, ABORT_NO_OBJECT, 'no object 0x7777'),
    (0x3000, 2, ABORT_UNSUPPORTED_ACCESS, 'complete access starts at subindex 0 or 1'),
])
def test_complete_access_targets_are_checked(index: int, subindex: int, code: int,
                                             message: str) -> None:
    for access in (lambda d: d.read_complete(index, subindex),
                   lambda d: d.write_complete(index, subindex, b'')):
        with pytest.raises(SdoAbort, match=f'^SDO abort 0x{code:08X}: {message}$'):
            access(dictionary())


def test_complete_write_of_a_string_object_is_unsupported() -> None:
    with pytest.raises(SdoAbort,
                       match='^SDO abort 0x06010000: complete access to a string object$'):
        dictionary().write_complete(0x3002, 0, b'ab\x00\x00\x00')


@pytest.mark.parametrize(('data', 'message'), [
    (b'\x02\x00\x09\x00\x01\x00\x00', 'complete access data too short for 0x3000'),
    (b'\x02\x00\x09\x00\x01\x00\x00\x00\x00', 'complete access data too long for 0x3000'),
    (b'\x03\x00\x09\x00\x01\x00\x00\x00', None),
])
def test_complete_write_checks_length_and_read_only_entries(data: bytes,
                                                            message: str | None) -> None:
    d = dictionary()
    if message is None:
        with pytest.raises(SdoAbort, match='^SDO abort 0x06010002: 0x3000:00 is read-only$'):
            d.write_complete(0x3000, 0, data)
    else:
        with pytest.raises(SdoAbort, match=f'^SDO abort 0x06070010: {message}$'):
            d.write_complete(0x3000, 0, data)
    assert (d.value(0x3000, 1), d.value(0x3000, 2)) == (0x0102, -2)


def test_complete_write_calls_on_write_with_each_entry_and_value() -> None:
    d = dictionary()
    seen: list[tuple[int, int, int | str]] = []
    d.on_write = lambda entry, value: seen.append((entry.index, entry.subindex, value))
    d.write_complete(0x3000, 1, b'\x09\x00\x05\x00\x00\x00')
    assert seen == [(0x3000, 1, 9), (0x3000, 2, 5)]
    assert (d.value(0x3000, 1), d.value(0x3000, 2)) == (9, 5)


# -- the server: framing ----------------------------------------------------------------------

def test_the_smallest_mailbox_is_16_bytes() -> None:
    assert CoeServer(ObjectDictionary(), 16).mailbox_in == 16
    with pytest.raises(ValueError, match='^a mailbox of 15 bytes is too small for CoE '
                                         r'\(at least 16\)$'):
        CoeServer(ObjectDictionary(), 15)


@pytest.mark.parametrize('request_', [
    struct.pack('<HB', 1 << 12, 0),            # an emergency
    struct.pack('<HBHB', 8 << 12, 0x40, 0x8003, 0),  # SDO information
    struct.pack('<HBH', REQUEST, 0x40, 0x8003),      # an SDO request of 5 bytes
])
def test_what_is_not_an_sdo_request_is_aborted_at_index_0(server: CoeServer,
                                                          request_: bytes) -> None:
    assert server.handle(request_) == abort(0, 0, ABORT_COMMAND)
    assert server.counts == {'unsupported': 1}


def test_a_six_byte_upload_request_is_served(server: CoeServer) -> None:
    reply = server.handle(struct.pack('<HBHB', REQUEST, 0x40, 0x8003, 0))
    assert reply == struct.pack('<HBHB', RESPONSE, 0x4B, 0x8003, 0) + b'\xef\xbe\x00\x00'


def test_an_unknown_command_specifier_aborts_and_counts(server: CoeServer) -> None:
    assert server.handle(sdo(0xA0, 0x8000, 0x81)) == abort(0x8000, 0x81, ABORT_COMMAND)
    assert server.counts == {'aborted': 1}


def test_an_abort_request_is_counted_and_not_answered(server: CoeServer) -> None:
    assert server.handle(sdo(0x80, 0x8003, 0)) is None
    assert server.counts == {'abort_request': 1}


# -- uploads ----------------------------------------------------------------------------------

@pytest.mark.parametrize(('index', 'subindex', 'command', 'data'), [
    (0x8000, 0x81, 0x4F, b'\x5a\x00\x00\x00'),        # 1 byte: 3 unused
    (0x8003, 0x00, 0x4B, b'\xef\xbe\x00\x00'),        # 2 bytes: 2 unused
    (0x8001, 0x90, 0x43, b'\x44\x33\x22\x11'),        # 4 bytes: 0 unused
])
def test_expedited_upload_command_says_the_unused_bytes(server: CoeServer, index: int,
                                                        subindex: int, command: int,
                                                        data: bytes) -> None:
    reply = server.handle(sdo(0x40, index, subindex))
    assert reply == struct.pack('<HBHB', RESPONSE, command, index, subindex) + data
    assert server.counts == {'upload_expedited': 1}


def test_a_five_byte_value_is_a_normal_upload(server: CoeServer) -> None:
    reply = server.handle(sdo(0x40, 0x8002, 0xC0))
    assert reply == struct.pack('<HBHBI', RESPONSE, 0x41, 0x8002, 0xC0, 5) + b'hello'
    assert server.counts == {'upload_normal': 1}


def test_a_value_that_just_fits_the_mailbox_is_not_segmented(server: CoeServer) -> None:
    server.dictionary.set_value(0x3004, 0, 'p' * 16)      # room: 32 - 6 - 10 = 16
    reply = server.handle(sdo(0x40, 0x3004, 0))
    assert reply == struct.pack('<HBHBI', RESPONSE, 0x41, 0x3004, 0, 16) + b'p' * 16
    assert server.counts == {'upload_normal': 1}
    assert server.handle(sdo(0x60, 0x3004, 0)) == abort(0x3004, 0, ABORT_COMMAND)


def test_complete_access_upload_answers_0x51_and_counts(server: CoeServer) -> None:
    reply = server.handle(sdo(0x50, 0x3000, 0))
    assert reply == struct.pack('<HBHBI', RESPONSE, 0x51, 0x3000, 0, 8) + \
        b'\x02\x00\x02\x01\xfe\xff\xff\xff'
    assert server.counts == {'upload_complete': 1}


def test_segmented_upload_over_three_segments_toggles_and_pads_the_last(
        server: CoeServer) -> None:
    text = bytes(range(65, 65 + 16)) + bytes(range(97, 97 + 23)) * 2 + b'XYZ'  # 16+23+23+3
    server.dictionary.set_value(0x3004, 0, text.decode())
    first = server.handle(sdo(0x40, 0x3004, 0))
    assert first == struct.pack('<HBHBI', RESPONSE, 0x41, 0x3004, 0, 65) + text[:16]
    assert server.handle(sdo(0x60, 0, 0)) == struct.pack('<HB', RESPONSE, 0x00) + text[16:39]
    assert server.handle(sdo(0x70, 0, 0)) == struct.pack('<HB', RESPONSE, 0x10) + text[39:62]
    # Last: 3 bytes, 4 unused (n = 4 in bits 1-3), toggle 0 again, padded to 7 with zeros.
    assert server.handle(sdo(0x60, 0, 0)) == struct.pack('<HB', RESPONSE, 0x09) + b'XYZ' + \
        bytes(4)
    assert server.counts == {'upload_segmented': 1}
    # Over: a further segment request has no upload to continue.
    assert server.handle(sdo(0x70, 0, 0)) == abort(0, 0, ABORT_COMMAND)


def test_upload_segment_with_the_wrong_toggle_aborts_at_the_transfer_index(
        server: CoeServer) -> None:
    server.dictionary.set_value(0x3004, 0, 'q' * 40)
    server.handle(sdo(0x40, 0x3004, 0))
    assert server.handle(sdo(0x70, 0, 0)) == abort(0x3004, 0, ABORT_TOGGLE)
    assert server.counts == {'upload_segmented': 1, 'aborted': 1}


def test_upload_segment_during_a_download_aborts(server: CoeServer) -> None:
    server.handle(struct.pack('<HBHBI', REQUEST, 0x21, 0x3004, 0, 30) + b'a' * 4)
    assert server.handle(sdo(0x60, 0, 0)) == abort(0x3004, 0, ABORT_COMMAND)


# -- downloads --------------------------------------------------------------------------------

def test_expedited_download_without_size_takes_four_bytes(server: CoeServer) -> None:
    # 0x2E: expedited, size not indicated; its n bits (3) mean nothing then.
    assert server.handle(sdo(0x2E, 0x8001, 0x90, b'\x01\x02\x03\x04')) == \
        ok_download(0x8001, 0x90)
    assert server.dictionary.value(0x8001, 0x90) == 0x04030201
    assert server.counts == {'download_expedited': 1}


def test_expedited_download_takes_only_its_four_data_bytes(server: CoeServer) -> None:
    # A request padded past the 4 data bytes (as mailboxes are).
    assert server.handle(sdo(0x22, 0x8001, 0x90, b'\x01\x02\x03\x04\x05')) == \
        ok_download(0x8001, 0x90)
    assert server.dictionary.value(0x8001, 0x90) == 0x04030201


def test_expedited_download_with_size_of_one_byte(server: CoeServer) -> None:
    assert server.handle(sdo(0x2F, 0x8000, 0x81, b'\x07\xff\xff\xff')) == \
        ok_download(0x8000, 0x81)
    assert server.dictionary.value(0x8000, 0x81) == 7


def test_expedited_complete_access_is_unsupported(server: CoeServer) -> None:
    assert server.handle(sdo(0x33, 0x3000, 0)) == abort(0x3000, 0, ABORT_UNSUPPORTED_ACCESS)


def test_normal_download_of_an_empty_value_in_a_ten_byte_request(server: CoeServer) -> None:
    server.dictionary.set_value(0x3004, 0, 'old')
    request = struct.pack('<HBHBI', REQUEST, 0x21, 0x3004, 0, 0)
    assert len(request) == 10 and server.handle(request) == ok_download(0x3004, 0)
    assert server.dictionary.value(0x3004, 0) == ''
    assert server.counts == {'download_normal': 1}


def test_normal_download_without_its_size_aborts(server: CoeServer) -> None:
    request = struct.pack('<HBHBH', REQUEST, 0x21, 0x3004, 0, 0)   # 8 bytes
    assert server.handle(request) == abort(0x3004, 0, ABORT_LENGTH)


def test_normal_download_counts_and_stores(server: CoeServer) -> None:
    request = struct.pack('<HBHBI', REQUEST, 0x21, 0x8002, 0xC0, 3) + b'abc'
    assert server.handle(request) == ok_download(0x8002, 0xC0)
    assert server.dictionary.value(0x8002, 0xC0) == 'abc'
    assert server.counts == {'download_normal': 1}


def test_complete_access_download_counts(server: CoeServer) -> None:
    data = b'\x02\x00\x05\x00\x06\x00\x00\x00'
    request = struct.pack('<HBHBI', REQUEST, 0x31, 0x3000, 0, len(data)) + data
    assert server.handle(request) == ok_download(0x3000, 0)
    assert (server.dictionary.value(0x3000, 1), server.dictionary.value(0x3000, 2)) == (5, 6)
    assert server.counts == {'download_complete': 1}


def test_a_huge_announced_size_starts_a_segmented_download(server: CoeServer) -> None:
    request = struct.pack('<HBHBI', REQUEST, 0x21, 0x3004, 0, 0xFFFFFFFF) + b'abc'
    assert server.handle(request) == ok_download(0x3004, 0)
    assert server.counts == {'download_segmented': 1}
    assert server.dictionary.value(0x3004, 0) == ''


def test_segmented_download_over_three_segments_alternates_the_toggle(
        server: CoeServer) -> None:
    text = b'0123456789' * 3                                    # 30 bytes: 4 + 7 + 7 + 12
    first = struct.pack('<HBHBI', REQUEST, 0x21, 0x8002, 0xC0, 30) + text[:4]
    assert server.handle(first) == ok_download(0x8002, 0xC0)
    assert server.handle(segment(0x00, text[4:11])) == struct.pack('<HB', RESPONSE, 0x20) + \
        bytes(7)
    assert server.handle(segment(0x10, text[11:18])) == struct.pack('<HB', RESPONSE, 0x30) + \
        bytes(7)
    # The last one, 12 bytes, n = 0, toggle 0 again.
    assert server.handle(segment(0x01, text[18:])) == struct.pack('<HB', RESPONSE, 0x20) + \
        bytes(7)
    assert server.dictionary.value(0x8002, 0xC0) == text.decode()
    assert server.counts == {'download_segmented': 1}
    # Over: another segment has no download to continue.
    assert server.handle(segment(0x10, bytes(7))) == abort(0, 0, ABORT_COMMAND)


def test_last_download_segment_of_seven_bytes_says_no_unused(server: CoeServer) -> None:
    first = struct.pack('<HBHBI', REQUEST, 0x21, 0x3004, 0, 7)
    server.handle(first)
    assert server.handle(segment(0x01, b'abcdefg')) == struct.pack('<HB', RESPONSE, 0x20) + \
        bytes(7)
    assert server.dictionary.value(0x3004, 0) == 'abcdefg'


def test_segmented_complete_access_download(server: CoeServer) -> None:
    data = b'\x02\x00\x05\x00\x06\x00\x00\x00'
    first = struct.pack('<HBHBI', REQUEST, 0x31, 0x3000, 0, len(data)) + data[:2]
    assert server.handle(first) == ok_download(0x3000, 0)
    assert server.handle(segment(0x01 | 1 << 1, data[2:])) == \
        struct.pack('<HB', RESPONSE, 0x20) + bytes(7)
    assert (server.dictionary.value(0x3000, 1), server.dictionary.value(0x3000, 2)) == (5, 6)


def test_segmented_complete_access_download_checks_its_target_first(server: CoeServer) -> None:
    first = struct.pack('<HBHBI', REQUEST, 0x31, 0x3000, 2, 20) + b'ab'
    assert server.handle(first) == abort(0x3000, 2, ABORT_UNSUPPORTED_ACCESS)
    first = struct.pack('<HBHBI', REQUEST, 0x21, 0x3000, 9, 20) + b'ab'
    assert server.handle(first) == abort(0x3000, 9, ABORT_NO_SUBINDEX)


def test_download_segment_with_the_wrong_toggle_aborts(server: CoeServer) -> None:
    server.handle(struct.pack('<HBHBI', REQUEST, 0x21, 0x3004, 0, 30) + b'a' * 4)
    assert server.handle(segment(0x10, bytes(7))) == abort(0x3004, 0, ABORT_TOGGLE)
    assert server.counts == {'download_segmented': 1, 'aborted': 1}


def test_download_segment_without_a_download_aborts(server: CoeServer) -> None:
    assert server.handle(segment(0x00, bytes(7))) == abort(0, 0, ABORT_COMMAND)


def test_download_segment_during_an_upload_aborts(server: CoeServer) -> None:
    server.dictionary.set_value(0x3004, 0, 'q' * 40)
    server.handle(sdo(0x40, 0x3004, 0))
    assert server.handle(segment(0x00, bytes(7))) == abort(0x3004, 0, ABORT_COMMAND)


def test_a_segment_past_the_announced_size_aborts_at_once(server: CoeServer) -> None:
    server.handle(struct.pack('<HBHBI', REQUEST, 0x21, 0x3004, 0, 10) + b'a' * 4)
    assert server.handle(segment(0x00, b'b' * 8)) == abort(0x3004, 0, ABORT_LENGTH)
    assert server.dictionary.value(0x3004, 0) == ''


def test_a_last_segment_short_of_the_announced_size_aborts(server: CoeServer) -> None:
    server.handle(struct.pack('<HBHBI', REQUEST, 0x21, 0x3004, 0, 20) + b'a' * 4)
    assert server.handle(segment(0x01, b'b' * 8)) == abort(0x3004, 0, ABORT_LENGTH)
    assert server.dictionary.value(0x3004, 0) == ''


def test_counts_add_up_per_kind(server: CoeServer) -> None:
    server.handle(sdo(0x40, 0x8003, 0))
    server.handle(sdo(0x40, 0x8003, 0))
    server.handle(sdo(0x40, 0x7777, 0))
    assert server.counts == {'upload_expedited': 2, 'aborted': 1}
