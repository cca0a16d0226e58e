"""The SII image byte by byte (ETG.1000.6 5.4, ETG.2000), the ESI reader's checks with their
messages, and parse_sii's bounds: values computed by hand from the drive's ESI."""
from __future__ import annotations

import dataclasses
import struct
from pathlib import Path

import pytest
from wire_app import ESI

from ecat_arm_core.sii import (
    Device,
    Pdo,
    PdoEntry,
    SyncManager,
    build_sii,
    crc8,
    mapping_entries,
    parse_sii,
    read_esi,
    sii_image,
)

#: The strings of the drive's ESI in the order the image holds them: name, order code
#: (Type), group, then the names of the TxPDO and its entries, then the RxPDO's.
STRINGS = ('ecat_arm joint drive', 'ECAT-ARM-JD', 'ecat_arm drives', 'TxPDO', 'Statusword',
           'Modes of operation display', 'Position actual value', 'Velocity actual value',
           'Torque actual value', 'Joint torque sensor', 'Error code', 'RxPDO', 'Controlword',
           'Modes of operation', 'Target torque')


def categories(image: bytes) -> list[tuple[int, bytes]]:
    """The categories from word 0x40 on, walked independently of parse_sii."""
    found, offset = [], 0x80
    while True:
        kind, words = struct.unpack_from('<HH', image, offset)
        if kind == 0xFFFF:
            return found
        found.append((kind, image[offset + 4:offset + 4 + 2 * words]))
        offset += 4 + 2 * words


def header(image: bytes) -> tuple[int, ...]:
    return struct.unpack_from('<64H', image)


def esi_with(tmp_path: Path, old: str, new: str) -> Path:
    text = ESI.read_text()
    assert old in text, old
    path = tmp_path / 'edited.xml'
    path.write_text(text.replace(old, new, 1))
    return path


def image(head: bytes = b'', *, alias: int = 0, tail: bytes = b'\xff\xff') -> bytes:
    """A hand-made image: words 0-6 (with ``alias``), the checksum, zeros up to 0x80, ``tail``."""
    words = bytearray(14)
    struct.pack_into('<H', words, 8, alias)
    base = bytes(words) + struct.pack('<H', crc8(bytes(words)))
    return (base + head).ljust(0x80, b'\x00') + tail


def device(**changes: object) -> Device:
    return dataclasses.replace(read_esi(ESI), **changes)


# -- the image of the drive's ESI -------------------------------------------------------------

def test_category_order_and_end_marker() -> None:
    sii = sii_image(ESI)
    assert [kind for kind, _ in categories(sii)] == [10, 30, 40, 41, 50, 51]
    assert sii[556:558] == b'\xff\xff' and set(sii[558:]) == {0xFF}


def test_strings_category_is_a_count_then_length_prefixed_strings() -> None:
    raw = dict(categories(sii_image(ESI)))[10]
    expected = bytes([15]) + b''.join(bytes([len(s)]) + s.encode() for s in STRINGS)
    assert len(expected) == 240 and raw == expected             # 120 words, no padding


def test_general_category_bytes() -> None:
    raw = dict(categories(sii_image(ESI)))[30]
    # group string 3, image 0, order string 2, name string 1, reserved, CoE details 0x25
    # (SDO, PDO assign, complete access), FoE/EoE/SoE 0, DS402 channels 1, SysmanClass 0,
    # flags 0, current on E-bus 0, group string again, reserved, ports 0x0011 (MII, MII),
    # physical memory address 0, 12 padding bytes.
    assert raw == bytes([3, 0, 2, 1, 0, 0x25, 0, 0, 0, 1, 0, 0, 0, 0, 3, 0, 0x11, 0, 0, 0]) \
        + bytes(12)


def test_fmmu_category_is_one_usage_byte_per_fmmu_padded() -> None:
    assert dict(categories(sii_image(ESI)))[40] == b'\x01\x02\x03\x00'


def test_syncm_category_bytes() -> None:
    raw = dict(categories(sii_image(ESI)))[41]
    assert raw == (b'\x00\x10\x80\x00\x26\x00\x01\x01' b'\x80\x10\x80\x00\x22\x00\x01\x02'
                   b'\x00\x11\x05\x00\x64\x00\x01\x03' b'\x80\x11\x13\x00\x20\x00\x01\x04')


def test_txpdo_category_bytes() -> None:
    raw = dict(categories(sii_image(ESI)))[50]
    head = struct.pack('<HBBBBH', 0x1A00, 7, 3, 0, 4, 0x0010)
    entries = [(0x6041, 5, 6, 16), (0x6061, 6, 2, 8), (0x6064, 7, 4, 32), (0x606C, 8, 4, 32),
               (0x6077, 9, 3, 16), (0x2010, 10, 4, 32), (0x603F, 11, 6, 16)]
    assert raw == head + b''.join(struct.pack('<HBBBBH', i, 0, n, c, b, 0)
                                  for i, n, c, b in entries)


def test_rxpdo_category_bytes() -> None:
    raw = dict(categories(sii_image(ESI)))[51]
    assert raw == struct.pack('<HBBBBH', 0x1600, 3, 2, 0, 12, 0x0010) + \
        struct.pack('<HBBBBH', 0x6040, 0, 13, 6, 16, 0) + \
        struct.pack('<HBBBBH', 0x6060, 0, 14, 2, 8, 0) + \
        struct.pack('<HBBBBH', 0x6071, 0, 15, 3, 16, 0)


def test_default_alias_and_serial_are_zero() -> None:
    for sii in (sii_image(ESI), build_sii(read_esi(ESI))):
        words = header(sii)
        assert words[4] == 0 and words[0x0E:0x10] == (0, 0)
        assert words[7] == 0x81 == crc8(sii[:14])


def test_alias_and_serial_at_their_limits() -> None:
    words = header(build_sii(read_esi(ESI), alias=0xFFFF, serial=0xFFFFFFFF))
    assert words[4] == 0xFFFF and words[0x0E:0x10] == (0xFFFF, 0xFFFF)
    assert words[7] == 0x17


@pytest.mark.parametrize(('arguments', 'message'), [
    ({'alias': 0x10000}, '^station alias 65536 is not a 16-bit number$'),
    ({'alias': -1}, '^station alias -1 is not a 16-bit number$'),
    ({'serial': 0x100000000}, '^serial number 4294967296 is not a 32-bit number$'),
    ({'serial': -1}, '^serial number -1 is not a 32-bit number$'),
])
def test_alias_and_serial_one_past_their_range_are_refused(arguments: dict[str, int],
                                                           message: str) -> None:
    with pytest.raises(ValueError, match=message):
        build_sii(read_esi(ESI), **arguments)


def test_a_device_without_coe_or_mailboxes_has_zero_mailbox_words() -> None:
    sms = tuple(sm for sm in read_esi(ESI).sms if sm.type in (3, 4))
    words = header(build_sii(device(coe_details=0, sms=sms)))
    assert words[0x18:0x1D] == (0, 0, 0, 0, 0)


def test_general_flags_of_another_profile_and_other_ports() -> None:
    raw = dict(categories(build_sii(device(profile=5001, physics='KH Y'))))[30]
    assert raw[9] == 0                              # no DS402 channel
    assert raw[16:18] == b'\x43\x10'                 # ports 0 K (3), 1 H (4), 2 none, 3 Y (1)


def test_an_empty_order_code_is_string_0() -> None:
    raw = dict(categories(build_sii(device(type_name=''))))[30]
    assert raw[0:4] == bytes([2, 0, 0, 1])           # group is string 2 now


def test_equal_strings_share_their_index() -> None:
    sii = build_sii(device(type_name='ecat_arm drives'))
    raw = dict(categories(sii))[30]
    assert raw[0:4] == bytes([2, 0, 2, 1])
    assert parse_sii(sii).strings[:3] == ('ecat_arm joint drive', 'ecat_arm drives', 'TxPDO')


def test_strings_up_to_255_bytes() -> None:
    assert parse_sii(build_sii(device(type_name='t' * 255))).strings[1] == 't' * 255
    with pytest.raises(ValueError, match=r"^SII string longer than 255 bytes: '" + 'u' * 40
                       + r"'\.\.\.$"):
        build_sii(device(type_name='u' * 256))


def test_an_eeprom_just_large_enough_is_accepted() -> None:
    assert len(build_sii(device(eeprom_size=558))) == 558
    with pytest.raises(ValueError, match='^the SII takes 558 bytes, more than the EEPROM '
                                         'ByteSize 557$'):
        build_sii(device(eeprom_size=557))


def test_an_eeprom_below_one_kibit_is_refused() -> None:
    with pytest.raises(ValueError, match='^EEPROM ByteSize 127 is below 1 KiBit$'):
        build_sii(device(eeprom_size=127))


def test_the_size_word_of_a_large_eeprom() -> None:
    sii = build_sii(device(eeprom_size=0x8001 * 128))    # 32769 KiBit
    assert header(sii)[0x3E] == 0x8000


def test_config_words_above_0x7fff() -> None:
    sii = build_sii(device(config_data=(0xFFFF, 0x8000, 1000, 0)))
    assert header(sii)[0:4] == (0xFFFF, 0x8000, 1000, 0)
    assert header(sii)[7] == crc8(sii[:14])


def _pdo_device() -> Device:
    """PDOs the drive does not have: no Sm, not fixed, high indices, a gap, subindices."""
    entries = (PdoEntry(0x8000, 0x81, 'high', 'UINT', 16), PdoEntry(0, 0, '', '', 8),
               PdoEntry(0x7000, 3, 'third', 'USINT', 8))
    return device(tx_pdos=(Pdo(0x1A00, 'first', 3, False, entries),
                           Pdo(0x1A01, 'empty', 0xFF, True, ())),
                  rx_pdos=(), sms=read_esi(ESI).sms[:2] + (
                      SyncManager(0x8000, 4, 0x64, 1, 3), SyncManager(0x1180, 4, 0x20, 1, 4)))


def test_pdo_category_of_unfixed_pdos_gaps_and_no_sm() -> None:
    cats = dict(categories(build_sii(_pdo_device())))
    assert 51 not in cats
    assert cats[50] == (struct.pack('<HBBBBH', 0x1A00, 3, 3, 0, 4, 0)
                        + struct.pack('<HBBBBH', 0x8000, 0x81, 5, 6, 16, 0)
                        + struct.pack('<HBBBBH', 0, 0, 0, 0, 8, 0)
                        + struct.pack('<HBBBBH', 0x7000, 3, 6, 5, 8, 0)
                        + struct.pack('<HBBBBH', 0x1A01, 0, 0xFF, 0, 7, 0x0010))
    assert cats[41][16:24] == b'\x00\x80\x04\x00\x64\x00\x01\x03'


def test_pdos_parse_back_with_gaps_names_and_flags() -> None:
    info = parse_sii(build_sii(_pdo_device()))
    assert info.rx_pdos == ()
    assert info.tx_pdos == (
        Pdo(0x1A00, 'first', 3, False, (PdoEntry(0x8000, 0x81, 'high', 'UINT', 16),
                                         PdoEntry(0, 0, '', '', 8),
                                         PdoEntry(0x7000, 3, 'third', 'USINT', 8))),
        Pdo(0x1A01, 'empty', 0xFF, True, ()))
    assert info.sms[2] == SyncManager(0x8000, 4, 0x64, 1, 3)


def test_a_category_longer_than_32k_words() -> None:
    gaps = tuple(PdoEntry(0, 0, '', '', 8) for _ in range(255))
    pdos = tuple(Pdo(0x1A00 + n, 'p', 3, True, gaps) for n in range(33))   # 33 x 2048 bytes
    sii = build_sii(device(tx_pdos=pdos, rx_pdos=(), eeprom_size=0x20000))
    assert len(dict(categories(sii))[50]) == 2 * 33792
    assert len(parse_sii(sii).tx_pdos) == 33


# -- mapping objects --------------------------------------------------------------------------

def test_mapping_entries_names_and_values() -> None:
    entries = {(e.index, e.subindex): (e.name, e.data_type, e.value)
               for e in mapping_entries(_pdo_device())}
    assert entries[(0x1C00, 0)] == ('Number of SMs', 'USINT', 4)
    assert entries[(0x1C00, 3)] == ('SM2 type', 'USINT', 3)
    assert entries[(0x1C12, 0)] == ('SM2 PDO assignment', 'USINT', 0)
    assert entries[(0x1C13, 0)] == ('SM3 PDO assignment', 'USINT', 1)
    assert entries[(0x1C13, 1)] == ('PDO 1', 'UINT', 0x1A00)
    assert entries[(0x1A00, 0)] == ('first', 'USINT', 3)
    assert entries[(0x1A00, 1)] == ('first entry 1', 'UDINT', 0x80008110)
    assert entries[(0x1A00, 3)] == ('first entry 3', 'UDINT', 0x70000308)
    assert (0x1C13, 0) in entries and (0x1A01, 0) not in entries   # Sm 0xFF: assigned nowhere


def test_mapping_entries_of_two_pdos_on_one_sm() -> None:
    pdo = Pdo(0x1A01, 'second', 3, True, (PdoEntry(0x6000, 0, 'x', 'UINT', 16),))
    entries = {(e.index, e.subindex): (e.name, e.value)
               for e in mapping_entries(device(tx_pdos=read_esi(ESI).tx_pdos + (pdo,)))}
    assert entries[(0x1C13, 0)] == ('SM3 PDO assignment', 2)
    assert entries[(0x1C13, 2)] == ('PDO 2', 0x1A01)
    assert entries[(0x1A01, 1)] == ('second entry 1', 0x60000010)


# -- parse_sii --------------------------------------------------------------------------------

def test_parse_reads_the_header_fields() -> None:
    info = parse_sii(build_sii(device(sms=(SyncManager(0x1000, 96, 0x26, 1, 1),
                                           SyncManager(0x1080, 80, 0x22, 1, 2))
                                           + read_esi(ESI).sms[2:]),
                               alias=0x0102, serial=0x12345678))
    assert (info.vendor_id, info.product_code, info.revision, info.serial) == \
        (0xECA70000, 0x402, 0x00010000, 0x12345678)
    assert info.alias == 0x0102
    assert (info.mailbox_out, info.mailbox_in, info.protocols) == \
        ((0x1000, 96), (0x1080, 80), 0x0004)


def test_the_shortest_image_is_130_bytes() -> None:
    info = parse_sii(image())
    assert len(image()) == 130
    assert (info.strings, info.name, info.fmmus, info.sms, info.tx_pdos, info.rx_pdos) == \
        ((), '', (), (), (), ())
    assert info.general == bytes(32) and info.coe_details == 0
    for short in (image()[:128], image()[:129], image() + b'\x00'):
        with pytest.raises(ValueError,
                           match=f'^an SII image of {len(short)} bytes is too short or odd$'):
            parse_sii(short)


def test_a_checksum_that_does_not_match_is_refused() -> None:
    broken = bytearray(image())
    broken[14] ^= 0x01
    with pytest.raises(ValueError, match=r'^SII checksum \(word 7\) does not match words 0-6$'):
        parse_sii(bytes(broken))


def test_categories_must_end_inside_the_image() -> None:
    empty_category = struct.pack('<HH', 1, 0)
    assert parse_sii(image(tail=empty_category + b'\xff\xff')).strings == ()
    # 132 bytes: the category ends at the end of the image, with no room for the end marker.
    with pytest.raises(ValueError, match='^SII categories run past the end of the image$'):
        parse_sii(image(tail=empty_category))
    with pytest.raises(ValueError, match='^SII categories run past the end of the image$'):
        parse_sii(image(tail=struct.pack('<HH', 1, 2) + b'\xff\xff'))


def test_a_short_general_category_is_padded_with_zeros() -> None:
    tail = struct.pack('<HH', 30, 2) + b'\x01\x02\x03\x04' + b'\xff\xff'
    assert parse_sii(image(tail=tail)).general == b'\x01\x02\x03\x04' + bytes(28)


def test_a_repeated_category_keeps_the_first() -> None:
    tail = struct.pack('<HH', 40, 1) + b'\x01\x02' + struct.pack('<HH', 40, 1) + b'\x03\x03' \
        + b'\xff\xff'
    assert parse_sii(image(tail=tail)).fmmus == (1, 2)


def test_pdo_name_indices_at_the_limits_of_the_strings() -> None:
    strings = struct.pack('<HH', 10, 3) + b'\x02\x01a\x01b\x00'
    pdos = b''.join(struct.pack('<HBBBBH', 0x1A00 + n, 0, 3, 0, name, 0)
                    for n, name in enumerate((0, 1, 2, 3)))
    tail = strings + struct.pack('<HH', 50, len(pdos) // 2) + pdos + b'\xff\xff'
    assert [p.name for p in parse_sii(image(tail=tail)).tx_pdos] == ['', 'a', 'b', '']


def test_an_unknown_pdo_entry_data_type_code_reads_as_empty() -> None:
    pdo = struct.pack('<HBBBBH', 0x1600, 1, 2, 0, 0, 0) + struct.pack('<HBBBBH', 1, 2, 0, 0x55,
                                                                        8, 0)
    tail = struct.pack('<HH', 51, 8) + pdo + b'\xff\xff'
    assert parse_sii(image(tail=tail)).rx_pdos[0].entries == (PdoEntry(1, 2, '', '', 8),)


# -- read_esi ---------------------------------------------------------------------------------

def test_read_esi_fields_of_the_drive() -> None:
    d = read_esi(ESI)
    assert (d.vendor_id, d.product_code, d.revision) == (0xECA70000, 0x402, 0x00010000)
    assert (d.name, d.type_name, d.group, d.profile) == \
        ('ecat_arm joint drive', 'ECAT-ARM-JD', 'ecat_arm drives', 402)
    assert (d.coe_details, d.fmmus, d.eeprom_size, d.physics) == (0x25, (1, 2, 3), 2048, 'YY')
    assert d.config_data == (0x0C05, 0, 1000, 0)
    assert d.sms[2] == SyncManager(0x1100, 5, 0x64, 1, 3)
    assert d.rx_pdos[0].entries[0] == PdoEntry(0x6040, 0, 'Controlword', 'UINT', 16)


@pytest.mark.parametrize(('old', 'new', 'details'), [
    ('SdoInfo="false"', 'SdoInfo="true"', 0x27),
    ('PdoConfig="false"', 'PdoConfig="1"', 0x2D),
    ('PdoUpload="false"', 'PdoUpload=" TRUE "', 0x35),
    ('PdoAssign="true"', 'PdoAssign="0"', 0x21),
    ('CompleteAccess="true"', '', 0x05),
])
def test_each_coe_attribute_sets_its_detail_bit(tmp_path: Path, old: str, new: str,
                                                details: int) -> None:
    assert read_esi(esi_with(tmp_path, old, new)).coe_details == details


def test_no_coe_element_means_no_coe(tmp_path: Path) -> None:
    path = esi_with(tmp_path, '<CoE SdoInfo', '<NoCoE SdoInfo')
    d = read_esi(path)
    assert d.coe_details == 0
    assert header(sii_image(path))[0x1C] == 0


@pytest.mark.parametrize(('old', 'new', 'attribute', 'value'), [
    ('<ConfigData>050C0000E8030000</ConfigData>', '<ConfigData>0500</ConfigData>',
     'config_data', (5, 0, 0, 0)),
    ('<ConfigData>050C0000E8030000</ConfigData>', '', 'config_data', (0, 0, 0, 0)),
    ('<ConfigData>050C0000E8030000</ConfigData>', '<ConfigData>FFFF00800000E803</ConfigData>',
     'config_data', (0xFFFF, 0x8000, 0, 0x03E8)),
    (' Physics="YY"', '', 'physics', ''),
    ('Physics="YY"', 'Physics="YYKH"', 'physics', 'YYKH'),
    ('<Profile>\n          <ProfileNo>402</ProfileNo>\n        </Profile>', '', 'profile', 0),
    ('>ECAT-ARM-JD</Type>', '></Type>', 'type_name', ''),
])
def test_optional_esi_fields(tmp_path: Path, old: str, new: str, attribute: str,
                             value: object) -> None:
    assert getattr(read_esi(esi_with(tmp_path, old, new)), attribute) == value


def test_an_sm_without_enable_is_disabled(tmp_path: Path) -> None:
    d = read_esi(esi_with(tmp_path, 'ControlByte="#x26" Enable="1"', 'ControlByte="#x26"'))
    assert d.sms[0] == SyncManager(0x1000, 128, 0x26, 0, 1)


def test_a_pdo_entry_gap_and_defaults(tmp_path: Path) -> None:
    gap = ('<Entry>\n            <Index>#x6060</Index>\n            <SubIndex>0</SubIndex>\n'
           '            <BitLen>8</BitLen>\n            <Name>Modes of operation</Name>\n'
           '            <DataType>SINT</DataType>\n          </Entry>')
    path = esi_with(tmp_path, gap, '<Entry><Index>0</Index><BitLen>8</BitLen></Entry>')
    entries = read_esi(path).rx_pdos[0].entries
    assert entries == (PdoEntry(0x6040, 0, 'Controlword', 'UINT', 16), PdoEntry(0, 0, '', '', 8),
                       PdoEntry(0x6071, 0, 'Target torque', 'INT', 16))


def test_a_pdo_entry_without_subindex_and_name(tmp_path: Path) -> None:
    old = ('<SubIndex>0</SubIndex>\n            <BitLen>16</BitLen>\n'
           '            <Name>Controlword</Name>')
    path = esi_with(tmp_path, old, '<BitLen>16</BitLen>')
    assert read_esi(path).rx_pdos[0].entries[0] == PdoEntry(0x6040, 0, '', 'UINT', 16)


def test_a_pdo_without_sm_is_assigned_to_none(tmp_path: Path) -> None:
    d = read_esi(esi_with(tmp_path, '<RxPdo Fixed="1" Sm="2">', '<RxPdo>'))
    assert (d.rx_pdos[0].sm, d.rx_pdos[0].fixed) == (0xFF, False)
    assert d.sms[2].size == 0                       # nothing assigned to SM2 any more


def test_a_string_entry_takes_any_bit_length(tmp_path: Path) -> None:
    old = '<BitLen>16</BitLen>\n            <Name>Controlword</Name>\n            ' \
          '<DataType>UINT</DataType>'
    new = '<BitLen>24</BitLen><Name>Controlword</Name><DataType>VISIBLE_STRING</DataType>'
    entry = read_esi(esi_with(tmp_path, old, new)).rx_pdos[0].entries[0]
    assert (entry.data_type, entry.bit_length) == ('VISIBLE_STRING', 24)


P = 'ESI: RxPdo 0x1600'


@pytest.mark.parametrize(('old', 'new', 'message'), [
    ('<Index>#x1600</Index>', '', 'ESI: RxPdo/Index is missing'),
    ('<Index>#x6040</Index>', '<Index> </Index>', f'{P} Entry/Index is missing'),
    ('<BitLen>16</BitLen>', '', f'{P} Entry/BitLen is missing'),
    ('<BitLen>16</BitLen>', '<BitLen>8</BitLen>',
     f'{P} entry 0x6040: BitLen 8 does not fit UINT'),
    ('<DataType>UINT</DataType>', '', f"{P} entry 0x6040 has an unknown DataType ''"),
    ('<SubIndex>0</SubIndex>', '<SubIndex>x</SubIndex>', "ESI: SubIndex is not a number: 'x'"),
    ('<Name>RxPDO</Name>', '<Name> </Name>', f'{P} Name \\(Name\\) is missing'),
    ('<Name>RxPDO</Name>', '<Name></Name>', f'{P} Name \\(Name\\) is missing'),
    ('Sm="2"', 'Sm="q"', f"{P} Sm is not a number: 'q'"),
    ('ProductCode="#x00000402"', '', 'ESI: Type ProductCode is missing'),
    ('RevisionNo="#x00010000"', '', 'ESI: Type RevisionNo is missing'),
    ('<Name>ecat_arm joint drive</Name>', '', 'ESI: device Name \\(Name\\) is missing'),
    ('<GroupType>ecat_arm drives</GroupType>', '',
     'ESI: GroupType \\(GroupType\\) is missing'),
    ('<ProfileNo>402</ProfileNo>', '<ProfileNo>x</ProfileNo>',
     "ESI: Profile/ProfileNo is not a number: 'x'"),
    ('<ByteSize>2048</ByteSize>', '', 'ESI: Eeprom/ByteSize is missing'),
    ('<Id>#xECA70000</Id>', '', 'ESI: Vendor/Id is missing'),
    ('StartAddress="#x1000" ', '', 'ESI: Sm 0 StartAddress is missing'),
    ('DefaultSize="128" StartAddress="#x1000"', 'DefaultSize="x" StartAddress="#x1000"',
     "ESI: Sm 0 DefaultSize is not a number: 'x'"),
    ('ControlByte="#x26" ', '', 'ESI: Sm 0 ControlByte is missing'),
    ('ControlByte="#x26" Enable="1"', 'ControlByte="#x26" Enable="z"',
     "ESI: Sm 0 Enable is not a number: 'z'"),
])
def test_esi_errors_name_what_is_wrong(tmp_path: Path, old: str, new: str,
                                       message: str) -> None:
    with pytest.raises(ValueError, match=f'^{message}$'):
        read_esi(esi_with(tmp_path, old, new))


@pytest.mark.parametrize(('old', 'new', 'message'), [
    ('<EtherCATInfo Version="1.6">', '<Info>', 'the root element is Info, not EtherCATInfo'),
    ('<Device Physics="YY">', '<Other Physics="YY">', 'no Descriptions/Devices/Device'),
    ('<Type ProductCode', '<Kind ProductCode', 'the device has no Type'),
    ('>MBoxOut</Sm>', '></Sm>', "Sm 0 has an unknown type ''"),
    ('<Fmmu>Inputs</Fmmu>', '<Fmmu></Fmmu>', "unknown Fmmu usage ''"),
    ('<ConfigData>050C0000E8030000</ConfigData>', '<ConfigData>05G</ConfigData>',
     "Eeprom/ConfigData is not hex: '05G'"),
    ('Physics="YY"', 'Physics="YQ"', "unsupported Physics 'YQ'"),
    ('Physics="YY"', 'Physics="YYYYY"', "unsupported Physics 'YYYYY'"),
])
def test_esi_structure_errors_name_the_file(tmp_path: Path, old: str, new: str,
                                            message: str) -> None:
    text = ESI.read_text().replace(old, new, 1)
    if old.startswith('<EtherCATInfo'):
        text = text.replace('</EtherCATInfo>', '</Info>')
    if old.startswith('<Device '):
        text = text.replace('</Device>', '</Other>')
    if old.startswith('<Type '):
        text = text.replace('>ECAT-ARM-JD</Type>', '>ECAT-ARM-JD</Kind>')
    path = tmp_path / 'edited.xml'
    path.write_text(text)
    with pytest.raises(ValueError, match=f'^ESI {path}: {message}$'):
        read_esi(path)


def test_an_unreadable_esi_names_the_file(tmp_path: Path) -> None:
    path = tmp_path / 'missing.xml'
    with pytest.raises(ValueError, match=f'^ESI {path}: cannot be read: '):
        read_esi(path)


def test_a_pdo_entry_subindex_is_read(tmp_path: Path) -> None:
    old = '<Index>#x6071</Index>\n            <SubIndex>0</SubIndex>'
    path = esi_with(tmp_path, old, '<Index>#x6071</Index><SubIndex>#x0A</SubIndex>')
    assert read_esi(path).rx_pdos[0].entries[2] == PdoEntry(0x6071, 10, 'Target torque', 'INT',
                                                            16)


def test_ports_of_a_single_h_port() -> None:
    raw = dict(categories(build_sii(device(physics='H'))))[30]
    assert raw[16:18] == b'\x04\x00'
    raw = dict(categories(build_sii(device(physics=''))))[30]
    assert raw[16:18] == b'\x00\x00'


def test_an_eeprom_of_one_kibit_is_too_small_for_the_image() -> None:
    with pytest.raises(ValueError, match='^the SII takes 558 bytes, more than the EEPROM '
                                         'ByteSize 255$'):
        build_sii(device(eeprom_size=255))


def test_mailbox_words_above_0x7fff() -> None:
    sms = (SyncManager(0x8000, 0x9000, 0x26, 1, 1), SyncManager(0xA000, 128, 0x22, 1, 2))
    words = header(build_sii(device(sms=sms + read_esi(ESI).sms[2:])))
    assert words[0x18:0x1C] == (0x8000, 0x9000, 0xA000, 128)


@pytest.mark.parametrize('tail', [
    # STRINGS: one string counted, of 2 bytes, with 1 byte there.
    struct.pack('<HH', 10, 1) + b'\x02\x01' + b'\xff\xff',
    # TXPDO: a PDO of 3 entries with none there.
    struct.pack('<HH', 50, 4) + struct.pack('<HBBBBH', 0x1A00, 1, 3, 0, 0, 0) + b'\xff\xff'])
def test_a_category_shorter_than_its_counts_is_a_value_error(tail: bytes) -> None:
    with pytest.raises(ValueError, match='an SII category is shorter than the entries it counts'):
        parse_sii(image(tail=tail))
