"""The SII image built from the drive's ESI: checksum, header words, categories."""
from __future__ import annotations

import struct
from pathlib import Path

import pytest
from wire_app import ESI

from ecat_arm_core.sii import crc8, mapping_entries, parse_sii, read_esi, sii_image


def igh_crc(data: bytes) -> int:
    """The SII checksum as the IgH EtherCAT master computes it (an augmented shift register
    that starts at 0x48, the state init 0xFF reaches after 8 zero bits): an independent
    formulation of the same CRC."""
    crc = 0x48
    for byte in data:
        for i in range(8):
            bit = crc & 0x80
            crc = ((crc << 1) | ((byte >> (7 - i)) & 1)) & 0xFF
            if bit:
                crc ^= 0x07
    for _ in range(8):
        bit = crc & 0x80
        crc = (crc << 1) & 0xFF
        if bit:
            crc ^= 0x07
    return crc


def test_crc8_of_one_zero_byte_is_the_hand_computed_0xf3() -> None:
    # 0xFF ^ 0x00, then eight shifts with x^8+x^2+x+1: F9 F5 ED DD BD 7D FA F3.
    assert crc8(b'\x00') == 0xF3
    assert crc8(b'123456789') == igh_crc(b'123456789') == 0xFB


def test_image_header_words() -> None:
    image = sii_image(ESI, alias=3, serial=0x1234)
    words = struct.unpack('<64H', image[:128])
    assert words[0:5] == (0x0C05, 0x0000, 1000, 0x0000, 3)
    assert words[7] == igh_crc(image[:14])
    assert struct.unpack_from('<4I', image, 16) == (0xECA70000, 0x402, 0x00010000, 0x1234)
    assert words[0x18:0x1D] == (0x1000, 128, 0x1080, 128, 0x0004)
    assert words[0x3E:0x40] == (15, 1)        # 16 KiBit - 1, SII version 1
    assert len(image) == 2048 and image[-2:] == b'\xff\xff'


def test_categories_parse_back() -> None:
    info = parse_sii(sii_image(ESI, alias=1))
    assert info.name == 'ecat_arm joint drive'
    assert info.strings[info.general[0] - 1] == 'ecat_arm drives'   # group string
    assert info.coe_details == 0x25           # SDO, PDO assign, complete access; no SDO info
    assert info.general[16:18] == b'\x11\x00'  # ports 0 and 1: MII
    assert info.fmmus == (1, 2, 3, 0)
    assert [(sm.start, sm.size, sm.control, sm.enable, sm.type) for sm in info.sms] == [
        (0x1000, 128, 0x26, 1, 1), (0x1080, 128, 0x22, 1, 2),
        (0x1100, 5, 0x64, 1, 3), (0x1180, 19, 0x20, 1, 4)]
    (rx,), (tx,) = info.rx_pdos, info.tx_pdos
    assert (rx.index, rx.sm, rx.fixed, rx.bit_length) == (0x1600, 2, True, 40)
    assert [(e.index, e.data_type, e.bit_length) for e in rx.entries] == [
        (0x6040, 'UINT', 16), (0x6060, 'SINT', 8), (0x6071, 'INT', 16)]
    assert (tx.index, tx.sm, tx.bit_length) == (0x1A00, 3, 152)
    assert [e.name for e in tx.entries][-2:] == ['Joint torque sensor', 'Error code']


def test_mapping_objects_match_the_pdos() -> None:
    entries = {(e.index, e.subindex): e.value for e in mapping_entries(read_esi(ESI))}
    assert entries[(0x1C00, 0)] == 4 and entries[(0x1C00, 3)] == 3
    assert entries[(0x1C12, 1)] == 0x1600 and entries[(0x1C13, 1)] == 0x1A00
    assert entries[(0x1A00, 0)] == 7 and entries[(0x1A00, 6)] == 0x20100020


@pytest.mark.parametrize(('edit', 'message'), [
    (('<Id>#xECA70000</Id>', '<Id>#xZZ</Id>'), 'Vendor/Id is not a number'),
    (('<DataType>SINT</DataType>', '<DataType>REAL</DataType>'), 'unknown DataType'),
    (('>MBoxOut<', '>Mailbox<'), 'unknown type'),
    (('<ByteSize>2048</ByteSize>', '<ByteSize>512</ByteSize>'), 'more than the EEPROM ByteSize'),
    (('<Name>ecat_arm joint drive</Name>', ''), 'device Name'),
])
def test_broken_esi_is_one_value_error(tmp_path: Path, edit: tuple[str, str],
                                       message: str) -> None:
    path = tmp_path / 'broken.xml'
    path.write_text(ESI.read_text().replace(*edit, 1))
    with pytest.raises(ValueError, match=message):
        sii_image(path)
