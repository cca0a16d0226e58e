"""The SII (slave information interface) EEPROM image of a slave, built from its ESI file.

The ESI (EtherCAT slave information, ETG.2000) is the XML description of a device; the SII
(ETG.1000.6 clause 5.4, "SII coding") is the binary image in the slave's EEPROM that a master
reads at start-up. :func:`sii_image` turns the one into the other:

- words 0x00-0x07, the ESC configuration area: PDI control, PDI configuration, SYNC impulse
  length, extended PDI configuration (from the ESI's ``Eeprom/ConfigData``), the configured
  station alias, two reserved words and the checksum (CRC-8, polynomial x^8+x^2+x+1, initial
  value 0xFF, over bytes 0-13, in the low byte of word 7);
- words 0x08-0x3F: vendor id, product code, revision, serial number, the bootstrap and the
  standard mailbox (offset and size of the receive (SM0) and send (SM1) mailbox), the mailbox
  protocols, the EEPROM size (in KiBit - 1) and the SII version;
- from word 0x40 the categories, each a type word, a length word (in words) and its data:
  STRINGS (10), GENERAL (30), FMMU (40), SYNCM (41), TXPDO (50), RXPDO (51), then 0xFFFF.

String 1 is the device name: SOEM (``ecx_config_init``) names a slave after string 1. The
layout follows SOEM's readers (``ecx_siifind``, ``ecx_siistring``, ``ecx_siiFMMU``,
``ecx_siiSM``, ``ecx_siiPDO``). :func:`parse_sii` reads an image back (the ESC uses it for
its power-on registers and SM defaults; the tests use it to check the categories), and
:func:`mapping_entries` gives the CoE objects (0x1C00, 0x1C1x, 0x16xx, 0x1Axx) that describe
the same process data, so the SII and the object dictionary cannot disagree.
"""
from __future__ import annotations

import struct
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from typing import Final

from ecat_arm_core.coe import DATA_TYPES, Entry

CAT_STRINGS: Final = 10
CAT_GENERAL: Final = 30
CAT_FMMU: Final = 40
CAT_SYNCM: Final = 41
CAT_TXPDO: Final = 50
CAT_RXPDO: Final = 51
CAT_END: Final = 0xFFFF

#: Word addresses of the SII header (ETG.1000.6 Table 16).
WORD_ALIAS: Final = 0x04
WORD_CHECKSUM: Final = 0x07
WORD_VENDOR: Final = 0x08
WORD_PRODUCT: Final = 0x0A
WORD_REVISION: Final = 0x0C
WORD_SERIAL: Final = 0x0E
WORD_MAILBOX: Final = 0x18
WORD_PROTOCOLS: Final = 0x1C
WORD_SIZE: Final = 0x3E
WORD_VERSION: Final = 0x3F
WORD_CATEGORIES: Final = 0x40

#: SyncManager types of the SYNCM category and FMMU usages of the FMMU category.
SM_TYPES: Final = {'MBoxOut': 1, 'MBoxIn': 2, 'Outputs': 3, 'Inputs': 4}
FMMU_USAGES: Final = {'Outputs': 1, 'Inputs': 2, 'MBoxState': 3}
#: Mailbox protocol bits (word 0x1C) and CoE detail bits (GENERAL category byte 5).
PROTOCOL_COE: Final = 0x0004
COE_SDO: Final = 0x01
COE_SDO_INFO: Final = 0x02
COE_PDO_ASSIGN: Final = 0x04
COE_PDO_CONFIG: Final = 0x08
COE_UPLOAD_AT_STARTUP: Final = 0x10
COE_COMPLETE_ACCESS: Final = 0x20
#: Physical port codes of the GENERAL category, by ESI ``Physics`` letter.
_PHYSICS: Final = {'Y': 0x1, 'K': 0x3, 'H': 0x4, ' ': 0x0}
#: PDO flag: the content is fixed (ETG.1000.6 Table 22).
PDO_FIXED: Final = 0x0010


@dataclass(frozen=True)
class PdoEntry:
    index: int
    subindex: int
    name: str
    data_type: str
    bit_length: int


@dataclass(frozen=True)
class Pdo:
    index: int
    name: str
    sm: int
    fixed: bool
    entries: tuple[PdoEntry, ...]

    @property
    def bit_length(self) -> int:
        return sum(e.bit_length for e in self.entries)


@dataclass(frozen=True)
class SyncManager:
    start: int
    size: int
    control: int
    enable: int
    type: int


@dataclass(frozen=True)
class Device:
    """What the SII carries of one ESI device description."""
    vendor_id: int
    product_code: int
    revision: int
    name: str
    type_name: str
    group: str
    profile: int
    coe_details: int
    fmmus: tuple[int, ...]
    sms: tuple[SyncManager, ...]
    rx_pdos: tuple[Pdo, ...]
    tx_pdos: tuple[Pdo, ...]
    eeprom_size: int
    config_data: tuple[int, int, int, int]
    physics: str


@dataclass(frozen=True)
class SiiInfo:
    """An SII image read back (the fields a master and the ESC use)."""
    words: tuple[int, ...]
    vendor_id: int
    product_code: int
    revision: int
    serial: int
    alias: int
    mailbox_out: tuple[int, int]
    mailbox_in: tuple[int, int]
    protocols: int
    strings: tuple[str, ...]
    general: bytes
    fmmus: tuple[int, ...]
    sms: tuple[SyncManager, ...]
    tx_pdos: tuple[Pdo, ...]
    rx_pdos: tuple[Pdo, ...]

    @property
    def name(self) -> str:
        return self.strings[0] if self.strings else ''

    @property
    def coe_details(self) -> int:
        return self.general[5]


def crc8(data: bytes) -> int:
    """CRC-8 of the ESC configuration area (polynomial 0x07, initial value 0xFF)."""
    crc = 0xFF
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x07) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc


def _number(text: str | None, what: str) -> int:
    if text is None or not text.strip():
        raise ValueError(f'ESI: {what} is missing')
    text = text.strip()
    try:
        return int(text[2:], 16) if text.startswith('#x') else int(text)
    except ValueError:
        raise ValueError(f'ESI: {what} is not a number: {text!r}') from None


def _text(element: ET.Element, path: str, what: str) -> str:
    found = element.find(path)
    if found is None or not (found.text or '').strip():
        raise ValueError(f'ESI: {what} ({path}) is missing')
    return (found.text or '').strip()


def _flag(value: str | None) -> bool:
    return (value or '').strip().lower() in ('1', 'true')


def _pdos(device: ET.Element, tag: str) -> tuple[Pdo, ...]:
    pdos = []
    for element in device.findall(tag):
        index = _number(element.findtext('Index'), f'{tag}/Index')
        entries = []
        for item in element.findall('Entry'):
            entry_index = _number(item.findtext('Index'), f'{tag} 0x{index:04X} Entry/Index')
            bits = _number(item.findtext('BitLen'), f'{tag} 0x{index:04X} Entry/BitLen')
            if entry_index == 0:  # a gap in the mapping
                entries.append(PdoEntry(0, 0, '', '', bits))
                continue
            data_type = (item.findtext('DataType') or '').strip()
            if data_type not in DATA_TYPES:
                raise ValueError(f'ESI: {tag} 0x{index:04X} entry 0x{entry_index:04X} has '
                                 f'an unknown DataType {data_type!r}')
            size = DATA_TYPES[data_type][1]
            if size and bits != 8 * size:
                raise ValueError(f'ESI: {tag} 0x{index:04X} entry 0x{entry_index:04X}: BitLen '
                                 f'{bits} does not fit {data_type}')
            entries.append(PdoEntry(
                entry_index, _number(item.findtext('SubIndex') or '0', 'SubIndex'),
                (item.findtext('Name') or '').strip(), data_type, bits))
        sm = element.get('Sm')
        pdos.append(Pdo(index, _text(element, 'Name', f'{tag} 0x{index:04X} Name'),
                        _number(sm, f'{tag} 0x{index:04X} Sm') if sm is not None else 0xFF,
                        _flag(element.get('Fixed')), tuple(entries)))
    return tuple(pdos)


def read_esi(path: str | Path) -> Device:
    """The first device of an ESI file; ValueError naming what is wrong."""
    try:
        root = ET.parse(path).getroot()
    except (OSError, ET.ParseError) as error:
        raise ValueError(f'ESI {path}: cannot be read: {error}') from None
    if root.tag != 'EtherCATInfo':
        raise ValueError(f'ESI {path}: the root element is {root.tag}, not EtherCATInfo')
    device = root.find('Descriptions/Devices/Device')
    if device is None:
        raise ValueError(f'ESI {path}: no Descriptions/Devices/Device')
    type_element = device.find('Type')
    if type_element is None:
        raise ValueError(f'ESI {path}: the device has no Type')
    rx_pdos, tx_pdos = _pdos(device, 'RxPdo'), _pdos(device, 'TxPdo')
    sms = []
    for n, element in enumerate(device.findall('Sm')):
        kind = (element.text or '').strip()
        if kind not in SM_TYPES:
            raise ValueError(f'ESI {path}: Sm {n} has an unknown type {kind!r}')
        size = element.get('DefaultSize')
        if size is None:  # a process data SM is as large as the PDOs assigned to it
            bits = sum(p.bit_length for p in rx_pdos + tx_pdos if p.sm == n)
            size = str((bits + 7) // 8)
        sms.append(SyncManager(_number(element.get('StartAddress'), f'Sm {n} StartAddress'),
                               _number(size, f'Sm {n} DefaultSize'),
                               _number(element.get('ControlByte'), f'Sm {n} ControlByte'),
                               _number(element.get('Enable') or '0', f'Sm {n} Enable'),
                               SM_TYPES[kind]))
    fmmus = []
    for element in device.findall('Fmmu'):
        usage = (element.text or '').strip()
        if usage not in FMMU_USAGES:
            raise ValueError(f'ESI {path}: unknown Fmmu usage {usage!r}')
        fmmus.append(FMMU_USAGES[usage])
    coe = device.find('Mailbox/CoE')
    details = 0
    if coe is not None:
        details = COE_SDO
        for attribute, bit in (('SdoInfo', COE_SDO_INFO), ('PdoAssign', COE_PDO_ASSIGN),
                               ('PdoConfig', COE_PDO_CONFIG),
                               ('PdoUpload', COE_UPLOAD_AT_STARTUP),
                               ('CompleteAccess', COE_COMPLETE_ACCESS)):
            details |= bit if _flag(coe.get(attribute)) else 0
    config_hex = (device.findtext('Eeprom/ConfigData') or '').strip()
    try:
        config = bytes.fromhex(config_hex).ljust(8, b'\x00')
    except ValueError:
        raise ValueError(f'ESI {path}: Eeprom/ConfigData is not hex: {config_hex!r}') from None
    physics = device.get('Physics', '')
    if any(letter not in _PHYSICS for letter in physics) or len(physics) > 4:
        raise ValueError(f'ESI {path}: unsupported Physics {physics!r}')
    return Device(
        vendor_id=_number(root.findtext('Vendor/Id'), 'Vendor/Id'),
        product_code=_number(type_element.get('ProductCode'), 'Type ProductCode'),
        revision=_number(type_element.get('RevisionNo'), 'Type RevisionNo'),
        name=_text(device, 'Name', 'device Name'),
        type_name=(type_element.text or '').strip(),
        group=_text(device, 'GroupType', 'GroupType'),
        profile=_number(device.findtext('Profile/ProfileNo') or '0', 'Profile/ProfileNo'),
        coe_details=details, fmmus=tuple(fmmus), sms=tuple(sms), rx_pdos=rx_pdos,
        tx_pdos=tx_pdos,
        eeprom_size=_number(device.findtext('Eeprom/ByteSize'), 'Eeprom/ByteSize'),
        config_data=struct.unpack_from('<4H', config), physics=physics)


class _Strings:
    """The STRINGS category: string 1 first, duplicates share an index."""

    def __init__(self) -> None:
        self.items: list[str] = []

    def index(self, text: str) -> int:
        if not text:
            return 0
        if text not in self.items:
            if len(text.encode('latin-1')) > 255:
                raise ValueError(f'SII string longer than 255 bytes: {text[:40]!r}...')
            self.items.append(text)
        return self.items.index(text) + 1

    def data(self) -> bytes:
        return bytes([len(self.items)]) + b''.join(
            bytes([len(s)]) + s.encode('latin-1') for s in self.items)


def _category(kind: int, data: bytes) -> bytes:
    if len(data) % 2:
        data += b'\x00'
    return struct.pack('<HH', kind, len(data) // 2) + data


def _pdo_category(pdos: tuple[Pdo, ...], strings: _Strings) -> bytes:
    data = b''
    for pdo in pdos:
        data += struct.pack('<HBBBBH', pdo.index, len(pdo.entries), pdo.sm, 0,
                            strings.index(pdo.name), PDO_FIXED if pdo.fixed else 0)
        for entry in pdo.entries:
            code = DATA_TYPES[entry.data_type][0] if entry.data_type else 0
            data += struct.pack('<HBBBBH', entry.index, entry.subindex,
                                strings.index(entry.name), code, entry.bit_length, 0)
    return data


def build_sii(device: Device, *, alias: int = 0, serial: int = 0) -> bytes:
    """The SII EEPROM image (``device.eeprom_size`` bytes, unused words 0xFFFF)."""
    if not 0 <= alias <= 0xFFFF:
        raise ValueError(f'station alias {alias} is not a 16-bit number')
    if not 0 <= serial <= 0xFFFFFFFF:
        raise ValueError(f'serial number {serial} is not a 32-bit number')
    mailboxes = [sm for sm in device.sms if sm.type in (1, 2)]
    mbx_out = next(((sm.start, sm.size) for sm in mailboxes if sm.type == 1), (0, 0))
    mbx_in = next(((sm.start, sm.size) for sm in mailboxes if sm.type == 2), (0, 0))
    head = bytearray(WORD_CATEGORIES * 2)
    struct.pack_into('<4HH', head, 0, *device.config_data, alias)
    struct.pack_into('<H', head, WORD_CHECKSUM * 2, crc8(bytes(head[:14])))
    struct.pack_into('<4I', head, WORD_VENDOR * 2, device.vendor_id, device.product_code,
                     device.revision, serial)
    struct.pack_into('<4HH', head, WORD_MAILBOX * 2, *mbx_out, *mbx_in,
                     PROTOCOL_COE if device.coe_details else 0)
    size_kibit = device.eeprom_size * 8 // 1024
    if size_kibit < 1:
        raise ValueError(f'EEPROM ByteSize {device.eeprom_size} is below 1 KiBit')
    struct.pack_into('<HH', head, WORD_SIZE * 2, size_kibit - 1, 1)

    strings = _Strings()
    strings.index(device.name)  # string 1: the name SOEM shows
    name_index = 1
    order_index = strings.index(device.type_name)
    group_index = strings.index(device.group)
    ports = 0
    for n, letter in enumerate(device.physics):
        ports |= _PHYSICS[letter] << (4 * n)
    general = struct.pack('<BBBBBBBBBBBBhBBHH12x', group_index, 0, order_index, name_index, 0,
                          device.coe_details, 0, 0, 0, 1 if device.profile == 402 else 0, 0, 0,
                          0, group_index, 0, ports, 0)
    fmmu = bytes(device.fmmus)
    syncm = b''.join(struct.pack('<HHBBBB', sm.start, sm.size, sm.control, 0, sm.enable, sm.type)
                     for sm in device.sms)
    txpdo = _pdo_category(device.tx_pdos, strings)
    rxpdo = _pdo_category(device.rx_pdos, strings)
    # STRINGS goes first: SOEM looks the name up before anything else.
    image = bytes(head) + _category(CAT_STRINGS, strings.data()) + _category(CAT_GENERAL, general)
    if fmmu:
        image += _category(CAT_FMMU, fmmu)
    image += _category(CAT_SYNCM, syncm)
    if txpdo:
        image += _category(CAT_TXPDO, txpdo)
    if rxpdo:
        image += _category(CAT_RXPDO, rxpdo)
    image += struct.pack('<H', CAT_END)
    if len(image) > device.eeprom_size:
        raise ValueError(f'the SII takes {len(image)} bytes, more than the EEPROM ByteSize '
                         f'{device.eeprom_size}')
    return image.ljust(device.eeprom_size, b'\xff')


def sii_image(esi_path: str | Path, *, alias: int = 0, serial: int = 0) -> bytes:
    """The SII EEPROM image of the device in the ESI file ``esi_path``."""
    return build_sii(read_esi(esi_path), alias=alias, serial=serial)


def _parse_pdos(data: bytes, strings: tuple[str, ...]) -> tuple[Pdo, ...]:
    def name(i: int) -> str:
        return strings[i - 1] if 0 < i <= len(strings) else ''

    codes = {code: type_name for type_name, (code, _, _) in DATA_TYPES.items()}
    pdos, offset = [], 0
    while offset + 8 <= len(data):
        index, count, sm, _, name_index, flags = struct.unpack_from('<HBBBBH', data, offset)
        offset += 8
        entries = []
        for _ in range(count):
            e_index, e_sub, e_name, code, bits, _ = struct.unpack_from('<HBBBBH', data, offset)
            offset += 8
            entries.append(PdoEntry(e_index, e_sub, name(e_name), codes.get(code, ''), bits))
        pdos.append(Pdo(index, name(name_index), sm, bool(flags & PDO_FIXED), tuple(entries)))
    return tuple(pdos)


def parse_sii(image: bytes) -> SiiInfo:
    """Read an SII image back; ValueError if its header or categories are broken."""
    if len(image) < WORD_CATEGORIES * 2 + 2 or len(image) % 2:
        raise ValueError(f'an SII image of {len(image)} bytes is too short or odd')
    words = struct.unpack(f'<{len(image) // 2}H', image)
    if words[WORD_CHECKSUM] & 0xFF != crc8(image[:14]):
        raise ValueError('SII checksum (word 7) does not match words 0-6')
    categories: dict[int, bytes] = {}
    offset = WORD_CATEGORIES * 2
    while True:
        if offset + 2 > len(image):
            raise ValueError('SII categories run past the end of the image')
        kind = words[offset // 2]
        if kind == CAT_END:
            break
        length = words[offset // 2 + 1] * 2
        categories.setdefault(kind, image[offset + 4:offset + 4 + length])
        offset += 4 + length
    try:  # a category shorter than the counts it holds
        raw = categories.get(CAT_STRINGS, b'\x00')
        strings, pos = [], 1
        for _ in range(raw[0]):
            strings.append(raw[pos + 1:pos + 1 + raw[pos]].decode('latin-1'))
            pos += 1 + raw[pos]
        syncm = categories.get(CAT_SYNCM, b'')
        sms = tuple(SyncManager(*struct.unpack_from('<HHB', syncm, n), *syncm[n + 6:n + 8])
                    for n in range(0, len(syncm) - 7, 8))
        names = tuple(strings)
        tx_pdos = _parse_pdos(categories.get(CAT_TXPDO, b''), names)
        rx_pdos = _parse_pdos(categories.get(CAT_RXPDO, b''), names)
    except (IndexError, struct.error):
        raise ValueError('an SII category is shorter than the entries it counts') from None

    def u32(word: int) -> int:
        return words[word] | words[word + 1] << 16

    return SiiInfo(
        words=words, vendor_id=u32(WORD_VENDOR), product_code=u32(WORD_PRODUCT),
        revision=u32(WORD_REVISION), serial=u32(WORD_SERIAL), alias=words[WORD_ALIAS],
        mailbox_out=(words[WORD_MAILBOX], words[WORD_MAILBOX + 1]),
        mailbox_in=(words[WORD_MAILBOX + 2], words[WORD_MAILBOX + 3]),
        protocols=words[WORD_PROTOCOLS], strings=names,
        general=categories.get(CAT_GENERAL, bytes(32)).ljust(32, b'\x00'),
        fmmus=tuple(categories.get(CAT_FMMU, b'')), sms=sms,
        tx_pdos=tx_pdos, rx_pdos=rx_pdos)


def mapping_entries(device: Device) -> list[Entry]:
    """The CoE objects of the device's PDO mapping and assignment (read-only, as the ESI's
    fixed PDOs are): 0x1C00 SM communication types, 0x1C10+n SM n's PDO assignment and each
    PDO's mapping object (entries ``index << 16 | subindex << 8 | bit length``)."""
    entries = [Entry(0x1C00, 0, 'Number of SMs', 'USINT', 'ro', len(device.sms))]
    entries += [Entry(0x1C00, n + 1, f'SM{n} type', 'USINT', 'ro', sm.type)
                for n, sm in enumerate(device.sms)]
    for n, sm in enumerate(device.sms):
        if sm.type not in (3, 4):
            continue
        pdos = [p for p in device.rx_pdos + device.tx_pdos if p.sm == n]
        entries.append(Entry(0x1C10 + n, 0, f'SM{n} PDO assignment', 'USINT', 'ro', len(pdos)))
        entries += [Entry(0x1C10 + n, k + 1, f'PDO {k + 1}', 'UINT', 'ro', p.index)
                    for k, p in enumerate(pdos)]
        for pdo in pdos:
            entries.append(Entry(pdo.index, 0, pdo.name, 'USINT', 'ro', len(pdo.entries)))
            entries += [Entry(pdo.index, k + 1, f'{pdo.name} entry {k + 1}', 'UDINT', 'ro',
                              e.index << 16 | e.subindex << 8 | e.bit_length)
                        for k, e in enumerate(pdo.entries)]
    return entries
