"""The ESC at register level: the write mask, power-on contents, the EEPROM interface, SM and
FMMU rules, the mailbox header, the DC time difference and the SM watchdog, with exact values
(ETG.1000.4 register map, ETG.1000.6 mailbox and AL status)."""
from __future__ import annotations

import dataclasses
import struct

import pytest
from wire_app import ESI, TestApplication

from ecat_arm_core.esc import (
    _WRITABLE,
    APRD,
    APWR,
    BRD,
    BRW,
    BWR,
    FPRD,
    FPWR,
    LRD,
    LRW,
    LWR,
    AlState,
    Esc,
    Segment,
    _writable_mask,
)
from ecat_arm_core.sii import SyncManager, build_sii, read_esi, sii_image

SM0, SM1, SM2, SM3, FMMU0 = 0x0800, 0x0808, 0x0810, 0x0818, 0x0600
AL_CONTROL, AL_STATUS = 0x0120, 0x0130


def u16(esc: Esc, address: int) -> int:
    return int(struct.unpack_from('<H', esc.mem, address)[0])


def u32(esc: Esc, address: int) -> int:
    return int(struct.unpack_from('<I', esc.mem, address)[0])


def new_esc(watchdog_time: float = 0.1, alias: int = 7) -> Esc:
    return Esc(sii_image(ESI, alias=alias, serial=3), TestApplication(0),
               watchdog_time=watchdog_time)


def sm(start: int, length: int, control: int, enable: int = 1) -> bytes:
    return struct.pack('<HHBBBB', start, length, control, 0, enable, 0)


def fmmu(logical: int, length: int, physical: int, kind: int, active: int = 1) -> bytes:
    return struct.pack('<IHBBHBBB3x', logical, length, 0, 7, physical, 0, kind, active)


def datagram(command: int, address: int | tuple[int, int], data: bytes | int,
             wkc: int = 0) -> bytes:
    payload = bytes(data) if isinstance(data, int) else data
    if isinstance(address, tuple):
        address = address[0] | address[1] << 16
    return struct.pack('<BBIHH', command, 0, address, len(payload), 0) + payload + \
        struct.pack('<H', wkc)


def frame(*datagrams: bytes) -> bytes:
    parts = []
    for n, part in enumerate(datagrams):
        if n < len(datagrams) - 1:
            length = struct.unpack_from('<H', part, 6)[0] | 0x8000
            part = part[:6] + struct.pack('<H', length) + part[8:]
        parts.append(part)
    body = b''.join(parts)
    return struct.pack('<H', len(body) | 0x1000) + body


def result(segment: Segment, dgram: bytes, now: float = 0.0) -> tuple[int, bytes, int]:
    """(ADP, data, working counter) of a one-datagram frame."""
    reply = segment.process(frame(dgram), now)
    assert reply is not None
    n = struct.unpack_from('<H', reply, 8)[0] & 0x7FF
    return (struct.unpack_from('<H', reply, 4)[0], reply[12:12 + n],
            struct.unpack_from('<H', reply, 12 + n)[0])


def preop(esc: Esc) -> None:
    esc.write(SM0, sm(0x1000, 128, 0x26) + sm(0x1080, 128, 0x22))
    esc.write(AL_CONTROL, b'\x02\x00')
    assert esc.state is AlState.PRE_OP


def op(esc: Esc) -> None:
    preop(esc)
    esc.write(SM2, sm(0x1100, 5, 0x64) + sm(0x1180, 19, 0x20))
    esc.write(AL_CONTROL, b'\x04\x00')
    esc.write(AL_CONTROL, b'\x08\x00')
    assert esc.state is AlState.OP


# -- the write mask ---------------------------------------------------------------------------

#: The registers a master may write (ETG.1000.4 Table 31 onwards): (first, end, bits).
WRITABLE_REGISTERS = [
    (0x0010, 0x0012, 0xFF), (0x0100, 0x0104, 0xFF), (0x0120, 0x0122, 0xFF),
    (0x0200, 0x0202, 0xFF), (0x0300, 0x0314, 0xFF), (0x0400, 0x0402, 0xFF),
    (0x0410, 0x0412, 0xFF), (0x0420, 0x0422, 0xFF), (0x0442, 0x0444, 0xFF),
    (0x0500, 0x0501, 0x03), (0x0502, 0x0503, 0x01), (0x0503, 0x0504, 0x07),
    (0x0504, 0x0510, 0xFF), (0x0600, 0x0700, 0xFF),
    *[(sm_, sm_ + 5, 0xFF) for sm_ in range(0x0800, 0x0880, 8)],
    *[(sm_ + 6, sm_ + 7, 0xC3) for sm_ in range(0x0800, 0x0880, 8)],
    (0x0920, 0x092C, 0xFF), (0x0930, 0x0932, 0xFF), (0x0934, 0x0936, 0xFF),
    (0x0980, 0x0982, 0xFF), (0x0990, 0x0998, 0xFF), (0x09A0, 0x09AA, 0xFF),
    (0x0F80, 0x1000, 0xFF),
]


def test_write_mask_is_the_register_map() -> None:
    expected = bytearray(0x1000)
    for first, end, bits in WRITABLE_REGISTERS:
        expected[first:end] = bytes([bits]) * (end - first)
    assert _writable_mask() == bytes(expected)
    assert _WRITABLE == bytes(expected)


def test_read_only_registers_keep_their_contents() -> None:
    esc = new_esc()
    before = bytes(esc.mem[0x0000:0x0010])
    assert esc.write(0x0000, b'\xAA' * 16)
    assert bytes(esc.mem[0x0000:0x0010]) == before
    esc.write(AL_STATUS, b'\x08\x00\x00\x00\x1b\x00')
    assert (u16(esc, AL_STATUS), u16(esc, 0x0134)) == (1, 0)


def test_masked_bits_of_a_register_keep_their_value() -> None:
    esc = new_esc()
    esc.write(SM2 + 6, b'\xFF')                           # activate: 0xC3 writable
    assert esc.mem[SM2 + 6] == 0xC3
    esc.write(0x0500, b'\xFF')
    assert esc.mem[0x0500] == 0x03


# -- power-on ---------------------------------------------------------------------------------

def test_power_on_registers() -> None:
    esc = new_esc(alias=0x0107)
    # type, revision, build, 8 FMMUs, 8 SMs, 4 KiB RAM, ports MII/MII, features 0x000D.
    assert bytes(esc.mem[0x0000:0x000A]) == b'\x04\x01\x01\x00\x08\x08\x04\x0f\x0d\x00'
    assert (esc.alias, esc.station_address) == (0x0107, 0)
    assert (u16(esc, 0x0140), u16(esc, 0x0150), u16(esc, 0x0152)) == (0x0C05, 0, 0)
    assert u16(esc, 0x0982) == 1000                       # SYNC impulse from SII word 2
    assert struct.unpack_from('<HHH', esc.mem, 0x0400) == (2498, 0, 0)
    assert (u16(esc, 0x0410), u16(esc, 0x0420)) == (1000, 1000)
    assert u16(esc, 0x0502) == 0x0040
    assert (u16(esc, 0x0930), u16(esc, 0x0932), u16(esc, 0x0934)) == (0x1000, 0, 0x0C00)
    assert struct.unpack_from('<HHH', esc.mem, AL_STATUS) == (1, 0, 0)
    assert u16(esc, 0x0110) == 0x5613                     # a lone ESC: the end of the line
    assert esc.identity == (0xECA70000, 0x402, 0x00010000)


def test_power_on_state() -> None:
    esc = new_esc()
    assert (esc.state, esc.error, esc.status_code, esc.operational) == \
        (AlState.INIT, False, 0, False)
    assert (esc.dropped, esc.outputs_written, esc.watchdog_trips) == (False, False, 0)
    assert (esc.last_watchdog_trip, esc.last_watchdog_interval) == (None, None)
    assert esc.outputs() == bytes(5)
    assert bytes(esc.mem[0x1000:0x2000]) == bytes(0x1000)


def test_dl_status_of_a_slave_with_a_neighbour() -> None:
    segment = Segment([new_esc(), new_esc()])
    assert [u16(esc, 0x0110) for esc in segment.escs] == [0x5A33, 0x5613]


def test_the_coe_server_answers_within_sm1() -> None:
    device = read_esi(ESI)
    sms = (SyncManager(0x1000, 128, 0x26, 1, 1), SyncManager(0x1080, 96, 0x22, 1, 2)) + \
        device.sms[2:]
    esc = Esc(build_sii(dataclasses.replace(device, sms=sms)), TestApplication(0))
    assert esc.coe.mailbox_in == 96


@pytest.mark.parametrize('time_', [0.0, 10.0])
def test_watchdog_times_at_the_limits_are_accepted(time_: float) -> None:
    assert new_esc(watchdog_time=time_).state is AlState.INIT


@pytest.mark.parametrize('time_', [-0.001, 10.001])
def test_watchdog_times_past_the_limits_are_refused(time_: float) -> None:
    with pytest.raises(ValueError, match=f'^watchdog time {time_} s is outside 0..10 s$'):
        new_esc(watchdog_time=time_)


def test_an_sii_without_process_data_sms_is_refused() -> None:
    device = read_esi(ESI)
    sii = build_sii(dataclasses.replace(device, sms=device.sms[:3]))
    with pytest.raises(ValueError, match='^the SII needs SM0/SM1 mailboxes and an output and '
                                         'an input SM$'):
        Esc(sii, TestApplication(0))


def test_an_sii_with_a_small_sm1_is_refused() -> None:
    device = read_esi(ESI)
    sms = (device.sms[0], SyncManager(0x1080, 15, 0x22, 1, 2)) + device.sms[2:]
    with pytest.raises(ValueError, match=r'^the SII mailboxes of 128/15 bytes are too small '
                                         r'\(at least 16\)$'):
        Esc(build_sii(dataclasses.replace(device, sms=sms)), TestApplication(0))


def test_an_sii_with_16_byte_mailboxes_is_accepted() -> None:
    device = read_esi(ESI)
    sms = (SyncManager(0x1000, 16, 0x26, 1, 1), SyncManager(0x1080, 16, 0x22, 1, 2)) + \
        device.sms[2:]
    assert Esc(build_sii(dataclasses.replace(device, sms=sms)), TestApplication(0)).coe \
        .mailbox_in == 16


# -- physical access --------------------------------------------------------------------------

def test_access_up_to_the_end_of_the_memory() -> None:
    esc = new_esc()
    assert esc.write(0x1FFE, b'\x01\x02') and esc.read(0x1FFE, 2) == b'\x01\x02'
    assert esc.write(0x1FFF, b'\x01\x02') is False and esc.read(0x1FFF, 2) is None


def test_a_write_across_registers_and_ram_does_both() -> None:
    esc = new_esc()
    assert esc.write(0x0FFE, b'\x11\x22\x33\x44')
    assert bytes(esc.mem[0x0FFE:0x1002]) == b'\x11\x22\x33\x44'


def test_writing_error_and_watchdog_counters_clears_them() -> None:
    esc = new_esc()
    esc.mem[0x0300:0x0314] = b'\x05' * 0x14
    esc.mem[0x0442:0x0444] = b'\x07\x07'
    esc.write(0x0302, b'\xff\xff')
    assert bytes(esc.mem[0x0300:0x0314]) == b'\x05\x05' + bytes(2) + b'\x05' * 16
    esc.write(0x0440, b'\xff\xff\xff\xff')
    assert bytes(esc.mem[0x0442:0x0444]) == bytes(2)
    esc.write(0x0312, b'\xff\xff\xff')
    assert bytes(esc.mem[0x0310:0x0315]) == b'\x05\x05\x00\x00\x00'


def test_reading_the_system_time_latches_it() -> None:
    esc = new_esc()
    segment = Segment([esc])
    segment.process(frame(datagram(BRD, (0, 0x0000), 1)), 2.5)
    esc.mem[0x0920:0x0928] = struct.pack('<q', -500)
    assert esc.read(0x0900, 0x10) is not None                  # ends at 0x0910: no latch
    assert bytes(esc.mem[0x0910:0x0918]) == bytes(8)
    assert esc.read(0x0918, 2) is not None                      # starts past it: latches
    assert struct.unpack_from('<Q', esc.mem, 0x0910)[0] == 2_500_000_000 - 500
    esc.mem[0x0910:0x0918] = bytes(8)
    assert esc.read(0x0920, 8) is not None                      # the offset: no latch
    assert bytes(esc.mem[0x0910:0x0918]) == bytes(8)
    assert esc.read(0x090F, 1) is not None                      # ends at 0x0910: no latch
    assert bytes(esc.mem[0x0910:0x0918]) == bytes(8)
    assert esc.read(0x091F, 1) is not None
    assert struct.unpack_from('<Q', esc.mem, 0x0910)[0] == 2_500_000_000 - 500


def test_a_negative_system_time_wraps_to_64_bits() -> None:
    esc = new_esc()
    esc.mem[0x0920:0x0928] = struct.pack('<q', -1)
    esc.read(0x0910, 8)
    assert struct.unpack_from('<Q', esc.mem, 0x0910)[0] == 0xFFFFFFFFFFFFFFFF


# -- DC: system time difference ---------------------------------------------------------------

def _dc(now: float, offset: int = 0, delay: int = 0) -> tuple[Esc, Segment]:
    esc = new_esc()
    segment = Segment([esc])
    esc.write(0x0920, struct.pack('<qI', offset, delay))
    segment.process(frame(datagram(BRD, (0, 0x0000), 1)), now)
    return esc, segment


@pytest.mark.parametrize(('written', 'offset', 'delay', 'difference'), [
    (1_000_000_100, 0, 0, 100),
    (999_999_900, 0, 0, 0x80000000 | 100),
    (1_000_000_000, 0, 30, 30),
    (0x10, 0xFFFFFFF0 - 1_000_000_000, 0, 0x20),          # own time wraps past 2^32
    (1_000_000_000 + 0x7FFFFFFF, 0, 0, 0x7FFFFFFF),
    (1_000_000_000 - 0x7FFFFFFF, 0, 0, 0xFFFFFFFF),
    ((1_000_000_000 + 0x80000000) & 0xFFFFFFFF, 0, 0, 0xFFFFFFFF),  # -2^31: saturates
    (1_000_000_000 + 0x100000000 + 5, 0, 0, 5),              # only the low 32 bits count
])
def test_written_system_time_gives_the_difference(written: int, offset: int, delay: int,
                                                  difference: int) -> None:
    esc, _ = _dc(1.0, offset, delay)
    esc.write(0x0910, struct.pack('<Q', written & 0xFFFFFFFFFFFFFFFF))
    assert u32(esc, 0x092C) == difference


def test_a_partial_system_time_write_keeps_the_latched_bytes() -> None:
    esc, _ = _dc(1.0)                                       # own: 1e9 = 0x3B9ACA00
    esc.read(0x0910, 8)                                     # latched: 0x3B9ACA00
    esc.write(0x0912, b'\x9b\x3b')                         # high half: 0x3B9B
    assert u32(esc, 0x092C) == 0x3B9BCA00 - 0x3B9ACA00
    esc.write(0x090C, struct.pack('<II', 0, 1_000_000_007))  # from 0x090C: bytes 4-7
    assert u32(esc, 0x092C) == 7
    esc.write(0x0914, b'\xff' * 8)                 # above the low word: the latched one
    assert u32(esc, 0x092C) == 0


def test_writing_the_receive_time_latches_the_port_times() -> None:
    first, last = new_esc(), new_esc()
    Segment([first, last]).process(frame(datagram(BWR, (0, 0x0900), b'\0\0\0\0')),
                                   0x1_0000_0000 * 1e-9 + 1e-6)
    t0 = 0x1_0000_0000 + 1000
    assert struct.unpack_from('<IIII', first.mem, 0x0900) == \
        (t0 & 0xFFFFFFFF, (t0 + 2 * 500) & 0xFFFFFFFF, 0, 0)
    assert struct.unpack_from('<Q', first.mem, 0x0918)[0] == t0
    assert struct.unpack_from('<IIII', last.mem, 0x0900) == ((t0 + 500) & 0xFFFFFFFF, 0, 0, 0)
    assert struct.unpack_from('<Q', last.mem, 0x0918)[0] == t0 + 500


# -- EEPROM interface -------------------------------------------------------------------------

def test_eeprom_read_of_the_last_words_pads_with_ones() -> None:
    esc = new_esc()
    esc.write(0x0502, struct.pack('<HI', 0x0100, 1022))     # words 1022, 1023, then past
    assert bytes(esc.mem[0x0508:0x0510]) == b'\xff' * 8
    esc.write(0x0502, struct.pack('<HI', 0x0100, 4))
    assert bytes(esc.mem[0x0508:0x0510]) == sii_image(ESI, alias=7, serial=3)[8:16]
    assert u16(esc, 0x0502) == 0x0040


@pytest.mark.parametrize('command', [2, 5, 6, 7])
def test_eeprom_commands_other_than_read_and_reload_set_the_command_error(
        command: int) -> None:
    esc = new_esc()
    esc.write(0x0502, struct.pack('<H', command << 8 | 0x01))
    assert u16(esc, 0x0502) == 0x2041                      # error, read64, write enable kept
    esc.write(0x0503, b'\x00')                              # a NOP clears the error
    assert u16(esc, 0x0502) == 0x0041


@pytest.mark.parametrize('command', [3, 4])
def test_eeprom_reload_loads_the_pdi_configuration_again(command: int) -> None:
    esc = new_esc()
    esc.mem[0x0140:0x0154] = bytes(0x14)
    esc.write(0x0503, bytes([command]))
    assert (u16(esc, 0x0140), u16(esc, 0x0150), u16(esc, 0x0152)) == (0x0C05, 0, 0)
    assert u16(esc, 0x0502) == 0x0040


def test_eeprom_nop_clears_every_error_bit() -> None:
    esc = new_esc()
    esc.mem[0x0502:0x0504] = struct.pack('<H', 0x7841)
    esc.write(0x0503, b'\x00')
    assert u16(esc, 0x0502) == 0x0041


def test_eeprom_command_only_on_a_write_of_its_high_byte() -> None:
    esc = new_esc()
    esc.mem[0x0503] = 0x01                                  # a read pending, not written
    esc.mem[0x0504:0x0508] = struct.pack('<I', 8)
    esc.write(0x0502, b'\x00')
    assert bytes(esc.mem[0x0508:0x0510]) == bytes(8)
    esc.write(0x0503, b'\x01')
    assert struct.unpack_from('<II', esc.mem, 0x0508) == (0xECA70000, 0x402)


# -- SyncManagers -----------------------------------------------------------------------------

@pytest.mark.parametrize(('start', 'length', 'enabled'), [
    (0x1F00, 0x100, True),        # ends exactly at the end of the memory
    (0x1F00, 0x101, False),
    (0x1000, 1, True),
    (0x0FFF, 1, False),
])
def test_output_sm_area_limits(start: int, length: int, enabled: bool) -> None:
    esc = new_esc()
    esc.write(SM2, sm(start, length, 0x24))
    esc.write(start, b'\x01')
    assert esc.outputs_written is enabled


def test_an_sm_written_with_enable_clear_is_off() -> None:
    esc = new_esc()
    esc.write(SM2, sm(0x1100, 5, 0x24, enable=0))
    esc.write(0x1100, b'\x01')
    assert esc.outputs_written is False


def test_an_input_sm_is_not_an_output() -> None:
    esc = new_esc()
    esc.write(SM3, sm(0x1180, 19, 0x20))
    esc.write(0x1180, b'\x01')
    assert esc.outputs_written is False


def _mailbox_request(index: int = 0x1000) -> bytes:
    return struct.pack('<HHBB', 10, 0, 0, 0x03) + struct.pack('<HBHBI', 2 << 12, 0x40, index,
                                                              0, 0)


@pytest.mark.parametrize(('length', 'served'), [(16, True), (15, False)])
def test_a_mailbox_sm_needs_16_bytes(length: int, served: bool) -> None:
    esc = new_esc()
    esc.write(SM0, sm(0x1000, length, 0x26) + sm(0x1080, 128, 0x22))
    esc.write(0x1000, _mailbox_request().ljust(length, b'\0'))
    assert bool(esc.mem[SM1 + 5] & 0x08) is served


def test_a_mailbox_write_is_handled_at_its_last_byte_only() -> None:
    esc = new_esc()
    preop(esc)
    request = _mailbox_request().ljust(128, b'\0')
    esc.write(0x1000, request[:127])
    assert not esc.mem[SM1 + 5] & 0x08
    esc.write(0x107F, request[127:])
    assert esc.mem[SM1 + 5] & 0x08


def test_reading_sm1_empties_it_at_its_last_byte_only() -> None:
    esc = new_esc()
    preop(esc)
    esc.write(0x1000, _mailbox_request().ljust(128, b'\0'))
    assert esc.read(0x1080, 127) is not None and esc.mem[SM1 + 5] & 0x08
    assert esc.read(0x10FF, 1) == b'\x00' and not esc.mem[SM1 + 5] & 0x08
    assert esc.read(0x1080, 1) is None                      # empty now


def test_disabling_sm1_drops_the_queued_replies() -> None:
    esc = new_esc()
    preop(esc)
    esc.write(0x1000, _mailbox_request().ljust(128, b'\0'))
    esc.write(0x1000, _mailbox_request(0x1018).ljust(128, b'\0'))   # queued behind
    esc.write(SM1, sm(0x1080, 128, 0x22, enable=0))
    assert not esc.mem[SM1 + 5] & 0x08
    esc.write(SM1, sm(0x1080, 128, 0x22))
    assert not esc.mem[SM1 + 5] & 0x08 and esc.read(0x1080, 128) is None


def test_replies_queue_until_sm1_is_read() -> None:
    esc = new_esc()
    preop(esc)
    esc.write(0x1000, _mailbox_request().ljust(128, b'\0'))
    esc.write(0x1000, _mailbox_request(0x1018).ljust(128, b'\0'))
    first = esc.read(0x1080, 128)
    second = esc.read(0x1080, 128)
    assert first is not None and second is not None
    assert struct.unpack_from('<BHB', first, 8) == (0x43, 0x1000, 0)
    assert struct.unpack_from('<BHB', second, 8) == (0x4F, 0x1018, 0)
    assert (first[5] >> 4, second[5] >> 4) == (1, 2)


def test_mailbox_counter_runs_1_to_7_then_1_again() -> None:
    esc = new_esc()
    preop(esc)
    counters = []
    for _ in range(8):
        esc.write(0x1000, _mailbox_request().ljust(128, b'\0'))
        reply = esc.read(0x1080, 128)
        assert reply is not None
        counters.append(reply[5] >> 4)
    assert counters == [1, 2, 3, 4, 5, 6, 7, 1]


def test_mailbox_reply_header_bytes() -> None:
    esc = new_esc()
    preop(esc)
    esc.write(0x1000, (struct.pack('<HHBB', 10, 0x1234, 0x55, 0x73)
                       + struct.pack('<HBHBI', 2 << 12, 0x40, 0x1000, 0, 0)).ljust(128, b'\0'))
    reply = esc.read(0x1080, 128)
    assert reply is not None
    # length 10, address 0, channel/priority 0, CoE (3) with counter 1; the rest zeros.
    assert reply[:6] == b'\x0a\x00\x00\x00\x00\x13'
    assert reply[6:16] == struct.pack('<HBHB', 3 << 12, 0x43, 0x1000, 0) + \
        struct.pack('<I', 0x00020192)
    assert reply[16:] == bytes(112)


@pytest.mark.parametrize(('length', 'error'), [(122, None), (123, 0x0008)])
def test_a_mailbox_length_past_sm0_is_an_invalid_size_error(length: int,
                                                           error: int | None) -> None:
    esc = new_esc()
    preop(esc)
    esc.write(0x1000, (struct.pack('<HHBB', length, 0, 0, 0x03)
                       + struct.pack('<HBHBI', 2 << 12, 0x40, 0x1000, 0, 0)).ljust(128, b'\0'))
    reply = esc.read(0x1080, 128)
    assert reply is not None
    if error is None:
        assert reply[5] & 0x0F == 3
    else:
        assert reply[:10] == b'\x04\x00\x00\x00\x00\x10' + struct.pack('<HH', 1, error)


def test_an_abort_request_gets_no_reply() -> None:
    esc = new_esc()
    preop(esc)
    esc.write(0x1000, (struct.pack('<HHBB', 10, 0, 0, 0x03)
                       + struct.pack('<HBHBI', 2 << 12, 0x80, 0x1000, 0, 0)).ljust(128, b'\0'))
    assert not esc.mem[SM1 + 5] & 0x08


def test_a_repeat_request_without_a_reply_yet_only_acknowledges() -> None:
    esc = new_esc()
    preop(esc)
    esc.write(SM1 + 6, b'\x03')
    assert esc.mem[SM1 + 7] & 0x02 and not esc.mem[SM1 + 5] & 0x08
    esc.write(SM1 + 6, b'\x01')
    assert not esc.mem[SM1 + 7] & 0x02


# -- FMMUs and logical access -----------------------------------------------------------------

def _mapped(*fmmus: bytes) -> tuple[Esc, Segment]:
    esc = new_esc()
    esc.write(FMMU0, b''.join(fmmus))
    return esc, Segment([esc])


def test_an_inactive_or_empty_fmmu_maps_nothing() -> None:
    esc, segment = _mapped(fmmu(0x100, 4, 0x1400, 1, active=0), fmmu(0x200, 0, 0x1400, 1))
    esc.mem[0x1400:0x1404] = b'\x01\x02\x03\x04'
    assert result(segment, datagram(LRD, 0x100, 4))[1:] == (bytes(4), 0)
    assert result(segment, datagram(LRD, 0x200, 4))[1:] == (bytes(4), 0)


def test_a_read_write_fmmu_counts_three_on_lrw() -> None:
    esc, segment = _mapped(fmmu(0x100, 4, 0x1400, 3))
    esc.mem[0x1400:0x1404] = b'\x01\x02\x03\x04'
    # Written, then read back in the read pass: the frame returns what it wrote.
    assert result(segment, datagram(LRW, 0x100, b'\x0a\x0b\x0c\x0d'))[1:] == \
        (b'\x0a\x0b\x0c\x0d', 3)
    assert bytes(esc.mem[0x1400:0x1404]) == b'\x0a\x0b\x0c\x0d'


def test_logical_access_maps_the_overlap_only() -> None:
    esc, segment = _mapped(fmmu(0x104, 4, 0x1400, 1), fmmu(0x204, 4, 0x1500, 2))
    esc.mem[0x1400:0x1404] = b'\x01\x02\x03\x04'
    # Logical 0x102..0x10A: the FMMU's 0x104..0x108 at bytes 2..6.
    assert result(segment, datagram(LRD, 0x102, 8))[1:] == (b'\0\0\x01\x02\x03\x04\0\0', 1)
    assert result(segment, datagram(LRD, 0x106, 8))[1:] == (b'\x03\x04' + bytes(6), 1)
    assert result(segment, datagram(LRD, 0x108, 8))[2] == 0        # just past it
    assert result(segment, datagram(LRD, 0x0FC, 8))[2] == 0        # just before it
    assert result(segment, datagram(LWR, 0x206, b'\x11\x22\x33\x44'))[2] == 1
    assert bytes(esc.mem[0x1500:0x1504]) == b'\0\0\x11\x22'


def test_an_fmmu_on_registers_goes_through_the_register_rules() -> None:
    esc, segment = _mapped(fmmu(0x100, 2, AL_STATUS, 1), fmmu(0x200, 2, AL_CONTROL, 2))
    assert result(segment, datagram(LRD, 0x100, 2))[1:] == (b'\x01\x00', 1)
    # A logical write of AL control requests PRE-OP, which fails on the mailbox config.
    assert result(segment, datagram(LWR, 0x200, b'\x02\x00'))[2] == 1
    assert (esc.state, esc.status_code) == (AlState.INIT, 0x0016)


def test_an_fmmu_on_the_mailbox_status_reads_the_sm_status() -> None:
    esc, segment = _mapped(fmmu(0x100, 1, SM1 + 5, 1))
    preop(esc)
    assert result(segment, datagram(LRD, 0x100, 1))[1] == b'\x00'
    esc.write(0x1000, _mailbox_request().ljust(128, b'\0'))
    assert result(segment, datagram(LRD, 0x100, 1))[1] == b'\x08'


def test_an_fmmu_over_sm1_reads_it_as_a_mailbox() -> None:
    esc = new_esc()
    preop(esc)
    esc.write(FMMU0, fmmu(0x100, 128, 0x1080, 1) + fmmu(0x300, 128, 0x1000, 2))
    segment = Segment([esc])
    assert result(segment, datagram(LRD, 0x100, 128))[2] == 0      # empty: refused
    # The mailbox request through the logical write FMMU is served as a physical one.
    assert result(segment, datagram(LWR, 0x300, _mailbox_request().ljust(128, b'\0')))[2] == 1
    reply = result(segment, datagram(LRD, 0x100, 128))
    assert reply[2] == 1 and reply[1][5] == 0x13
    assert not esc.mem[SM1 + 5] & 0x08


def test_an_fmmu_outside_any_sm_writes_below_op() -> None:
    esc, segment = _mapped(fmmu(0x100, 4, 0x1400, 2))
    assert result(segment, datagram(LWR, 0x100, b'\x01\x02\x03\x04'))[2] == 1
    assert bytes(esc.mem[0x1400:0x1404]) == b'\x01\x02\x03\x04'
    assert esc.outputs_written is False


def test_the_output_sm_takes_logical_writes_in_op_only() -> None:
    esc = new_esc()
    esc.write(SM2, sm(0x1100, 5, 0x64))
    esc.write(FMMU0, fmmu(0x100, 5, 0x1100, 2))
    segment = Segment([esc])
    assert result(segment, datagram(LWR, 0x100, b'\x01' * 5))[2] == 0
    assert bytes(esc.mem[0x1100:0x1105]) == bytes(5)
    op(esc)
    assert result(segment, datagram(LWR, 0x100, b'\x02' * 5), now=0.05)[2] == 1
    assert esc.outputs() == b'\x02' * 5 and esc.outputs_written
    assert esc.mem[0x0440] & 0x01


def test_an_output_sm_without_watchdog_does_not_feed_it() -> None:
    esc = new_esc(watchdog_time=0.01)
    op(esc)
    esc.write(SM2, sm(0x1100, 5, 0x24))
    esc.write(SM3, sm(0x1180, 19, 0x20))
    esc.write(FMMU0, fmmu(0x100, 5, 0x1100, 2))
    segment = Segment([esc])
    assert result(segment, datagram(LWR, 0x100, b'\x02' * 5), now=0.0)[2] == 1
    assert esc.outputs_written and not esc.mem[0x0440] & 0x01
    assert esc.check_watchdog(1.0) is False                 # no SM triggers a watchdog


def test_the_working_counter_adds_to_what_the_frame_brings_and_wraps() -> None:
    esc, segment = _mapped(fmmu(0x100, 4, 0x1400, 3))
    assert result(segment, datagram(LRD, 0x100, 4, wkc=5))[2] == 6
    assert result(segment, datagram(LRW, 0x100, 4, wkc=0xFFFE))[2] == 1
    assert result(segment, datagram(BRD, (0, 0), 1, wkc=0xFFFF))[2] == 0


def test_auto_increment_position_wraps() -> None:
    segment = Segment([new_esc(), new_esc()])
    adp, _, wkc = result(segment, datagram(APRD, (0xFFFF, 0x0000), 1))
    assert (adp, wkc) == (1, 1)
    adp, _, wkc = result(segment, datagram(APWR, (0, 0x0F80), b'\x01'))
    assert (adp, wkc) == (2, 1)
    assert [esc.mem[0x0F80] for esc in segment.escs] == [1, 0]


def test_alias_addressing_needs_the_dl_control_bit() -> None:
    esc = new_esc(alias=0x0707)
    segment = Segment([esc])
    assert result(segment, datagram(FPRD, (0x0707, 0x0000), 1))[2] == 0
    esc.write(0x0103, b'\x01')
    assert result(segment, datagram(FPRD, (0x0707, 0x0000), 1))[2] == 1
    assert result(segment, datagram(FPWR, (0x0707, 0x0F80), b'\x09'))[2] == 1
    assert esc.mem[0x0F80] == 9


# -- SM watchdog ------------------------------------------------------------------------------

def test_watchdog_trip_counts_and_sets_the_registers() -> None:
    esc = new_esc(watchdog_time=0.01)
    app = esc.application
    op(esc)
    esc.mem[0x0442] = 0xFE
    assert esc.check_watchdog(0.009) is False
    assert esc.check_watchdog(0.0101) is True
    assert (esc.watchdog_trips, esc.last_watchdog_trip) == (1, 0.0101)
    assert esc.last_watchdog_interval == pytest.approx(0.0101)
    assert esc.mem[0x0442] == 0xFF and not esc.mem[0x0440] & 0x01
    assert struct.unpack_from('<HHH', esc.mem, AL_STATUS) == (0x14, 0, 0x001B)
    assert app.transitions[-1] == (AlState.OP, AlState.SAFE_OP)  # type: ignore[attr-defined]
    assert esc.check_watchdog(1.0) is False                 # SAFE-OP: no watchdog


def test_watchdog_counter_saturates_at_255() -> None:
    esc = new_esc(watchdog_time=0.01)
    op(esc)
    esc.mem[0x0442] = 0xFF
    assert esc.check_watchdog(0.02)
    assert esc.mem[0x0442] == 0xFF


def test_watchdog_tolerance_trips_early() -> None:
    esc = new_esc(watchdog_time=0.01)
    op(esc)
    assert esc.check_watchdog(0.008, tolerance=0.001) is False
    assert esc.check_watchdog(0.0095, tolerance=0.001) is True


def test_a_zero_watchdog_time_never_trips() -> None:
    esc = new_esc(watchdog_time=0.0)
    op(esc)
    assert esc.check_watchdog(100.0) is False and esc.state is AlState.OP
    assert (u16(esc, 0x0400), u16(esc, 0x0420)) == (2498, 0)


def test_watchdog_time_from_the_registers() -> None:
    esc = new_esc(watchdog_time=0.5)
    op(esc)
    esc.write(0x0420, struct.pack('<H', 100))              # 100 x 100 us = 10 ms
    assert esc.check_watchdog(0.0099) is False
    assert esc.check_watchdog(0.0101) is True
    esc = new_esc(watchdog_time=0.5)
    op(esc)
    esc.write(0x0400, struct.pack('<H', 23))              # (23 + 2) x 40 ns = 1 us units
    assert esc.check_watchdog(0.0049) is False             # 5000 units: 5 ms
    assert esc.check_watchdog(0.0051) is True


def test_watchdog_write_and_outputs_after_trip() -> None:
    esc = new_esc(watchdog_time=0.01)
    op(esc)
    esc.write(0x1100, b'\x05' * 5)
    assert esc.mem[0x0440] & 0x01 and esc.outputs() == b'\x05' * 5
    assert esc.check_watchdog(0.02)
    assert esc.outputs() == bytes(5)


def test_set_inputs_needs_the_input_size() -> None:
    esc = new_esc()
    esc.set_inputs(bytes(range(19)))
    assert bytes(esc.mem[0x1180:0x1193]) == bytes(range(19))
    with pytest.raises(ValueError, match='^inputs of 18 bytes for an input SM of 19$'):
        esc.set_inputs(bytes(18))


def test_plain_reads_and_writes_do_not_touch_the_neighbours() -> None:
    esc, segment = _mapped(fmmu(0x100, 2, 0x1400, 1))
    esc.mem[0x13FF:0x1403] = b'\x01\x02\x03\x04'
    assert result(segment, datagram(LRD, 0x100, 2))[1] == b'\x02\x03'
    assert result(segment, datagram(FPRD, (0, 0x13FF), 4))[1] == b'\x01\x02\x03\x04'
    assert result(segment, datagram(BWR, (0, 0x1401), b'\x09'))[2] == 1
    assert bytes(esc.mem[0x13FF:0x1403]) == b'\x01\x02\x09\x04'


# -- frames -----------------------------------------------------------------------------------

def _segment() -> Segment:
    return Segment([new_esc()])


@pytest.mark.parametrize(('data', 'message'), [
    (b'', 'an EtherCAT frame needs its 2-byte header'),
    (b'\x01', 'an EtherCAT frame needs its 2-byte header'),
    (struct.pack('<H', 0x1000), 'datagram at byte 2 runs past the frame'),
    (struct.pack('<H', 0x0000 | 12) + bytes(12), 'EtherCAT frame type 0 is not 1 \\(datagrams\\)'),
    (struct.pack('<H', 0x2000 | 12) + bytes(12), 'EtherCAT frame type 2 is not 1 \\(datagrams\\)'),
    (struct.pack('<H', 0x1000 | 13) + bytes(12), 'EtherCAT header says 13 bytes, the frame has 12'),
    (struct.pack('<H', 0x1000 | 11) + bytes(12), 'datagram at byte 2 runs past the frame'),
    (struct.pack('<H', 0x1000 | 14) + datagram(BRD, 0, 4)[:14],
     'datagram at byte 2 runs past the frame'),
    (struct.pack('<H', 0x1000 | 12) + bytes([15]) + bytes(11), 'unknown datagram command 15'),
    (frame(datagram(BRD, 0, 1), datagram(BRD, 0, 1))[:-13],
     'EtherCAT header says 26 bytes, the frame has 13'),
])
def test_malformed_frame_messages(data: bytes, message: str) -> None:
    with pytest.raises(ValueError, match=f'^{message}$'):
        _segment().process(data, 0.0)


def test_frames_at_their_exact_lengths_and_with_padding() -> None:
    segment = _segment()
    exact = frame(datagram(BRD, (0, 0x0000), 1))
    assert segment.process(exact, 0.0) is not None
    padded = exact + bytes(30)                              # Ethernet's minimum size
    reply = segment.process(padded, 0.0)
    assert reply is not None and len(reply) == len(padded) and reply[-30:] == bytes(30)
    assert reply[12:15] == b'\x04\x01\x00'                  # data, wkc 1


def test_reserved_length_bits_are_ignored() -> None:
    segment = _segment()
    body = datagram(BRD, (0, 0x0000), 1)
    body = body[:6] + struct.pack('<H', 1 | 0x4000) + body[8:]  # circulating bit set
    reply = segment.process(struct.pack('<H', 0x1000 | 0x0800 | len(body)) + body, 0.0)
    assert reply is not None and reply[12] == 0x04
    with pytest.raises(ValueError):
        segment.process(struct.pack('<H', 0x1000 | 0x0800 | 14) + body, 0.0)


def test_the_highest_command_frmw_is_served() -> None:
    segment = _segment()
    reply = segment.process(frame(datagram(14, (0, 0x0000), 1)), 0.0)
    assert reply is not None and reply[12:15] == b'\x04\x01\x00'


def test_a_segment_needs_an_esc() -> None:
    with pytest.raises(ValueError, match='^a segment needs at least one ESC$'):
        Segment([])


def test_segment_counts_frames_cycle_frames_and_lost_ones() -> None:
    lose = [False]
    esc = new_esc()
    segment = Segment([esc], lose_frame=lambda: lose[0])
    assert (segment.frames, segment.cycle_frames, segment.lost_frames,
            segment.watchdog_tolerance) == (0, 0, 0, 0.0)
    segment.process(frame(datagram(LRD, 0, 4)), 0.0)
    segment.process(frame(datagram(LWR, 0, 4)), 0.0)
    lose[0] = True
    assert segment.process(frame(datagram(LRW, 0, 4)), 0.0) is None
    assert (segment.frames, segment.cycle_frames, segment.lost_frames) == (3, 2, 1)


def test_a_lost_frame_runs_the_hook_once_with_its_time() -> None:
    seen: list[float] = []
    segment = Segment([new_esc()], on_cycle=seen.append, lose_frame=lambda: True)
    assert segment.process(frame(datagram(LWR, 0, 4)), 0.25) is None
    assert seen == [0.25]


# -- AL control -------------------------------------------------------------------------------

def test_al_control_in_the_same_state_changes_nothing() -> None:
    esc = new_esc()
    esc.write(AL_CONTROL, b'\x01\x00')
    assert (esc.state, esc.error, esc.application.transitions) == (  # type: ignore[attr-defined]
        AlState.INIT, False, [])


def test_going_down_tells_the_application_which_cannot_refuse() -> None:
    esc = new_esc()
    op(esc)
    esc.application.refuse_op = 0x0024  # type: ignore[attr-defined]
    esc.write(AL_CONTROL, b'\x02\x00')
    assert (esc.state, esc.error, esc.status_code) == (AlState.PRE_OP, False, 0)
    assert esc.application.transitions[-1] == (AlState.OP, AlState.PRE_OP)  # type: ignore


def test_safe_op_checks_each_sm_setting() -> None:
    for sms, code in ((sm(0x1101, 5, 0x64) + sm(0x1180, 19, 0x20), 0x001D),   # start
                      (sm(0x1100, 5, 0x60) + sm(0x1180, 19, 0x20), 0x001D),   # direction
                      (sm(0x1100, 5, 0x64) + sm(0x1181, 19, 0x20), 0x001E),
                      (sm(0x1100, 5, 0x64) + sm(0x1180, 18, 0x20), 0x001E),
                      (sm(0x1100, 5, 0x64) + sm(0x1180, 19, 0x24), 0x001E),
                      (sm(0x1100, 5, 0x64, 0) + sm(0x1180, 19, 0x20), 0x001D)):
        esc = new_esc()
        preop(esc)
        esc.write(SM2, sms)
        esc.write(AL_CONTROL, b'\x04\x00')
        assert (esc.state, esc.error, esc.status_code) == (AlState.PRE_OP, True, code), sms
    # The watchdog bit (control bit 6) is not part of the check.
    esc = new_esc()
    preop(esc)
    esc.write(SM2, sm(0x1100, 5, 0x24) + sm(0x1180, 19, 0x60))
    esc.write(AL_CONTROL, b'\x04\x00')
    assert esc.state is AlState.SAFE_OP


def test_pre_op_checks_each_mailbox_setting() -> None:
    for sms in (sm(0x1001, 128, 0x26) + sm(0x1080, 128, 0x22),
                sm(0x1000, 127, 0x26) + sm(0x1080, 128, 0x22),
                sm(0x1000, 128, 0x22) + sm(0x1080, 128, 0x22),
                sm(0x1000, 128, 0x26) + sm(0x1080, 128, 0x26),
                sm(0x1000, 128, 0x26) + sm(0x1080, 128, 0x22, 0)):
        esc = new_esc()
        esc.write(SM0, sms)
        esc.write(AL_CONTROL, b'\x02\x00')
        assert (esc.state, esc.error, esc.status_code) == (AlState.INIT, True, 0x0016), sms
    esc = new_esc()
    esc.write(SM0, sm(0x1000, 128, 0xA6) + sm(0x1080, 128, 0x12))   # high nibble: free
    esc.write(AL_CONTROL, b'\x02\x00')
    assert esc.state is AlState.PRE_OP


def test_an_error_blocks_requests_without_acknowledge_but_init() -> None:
    esc = new_esc()
    esc.write(AL_CONTROL, b'\x02\x00')                     # refused: no mailboxes
    esc.write(SM0, sm(0x1000, 128, 0x26) + sm(0x1080, 128, 0x22))
    esc.write(AL_CONTROL, b'\x02\x00')
    assert (esc.state, esc.error) == (AlState.INIT, True)
    esc.write(AL_CONTROL, b'\x12\x00')
    assert (esc.state, esc.error, esc.status_code) == (AlState.PRE_OP, False, 0)
    assert struct.unpack_from('<HHH', esc.mem, AL_STATUS) == (2, 0, 0)


def test_pdi_configuration_comes_from_sii_words_0_1_3_and_sync_from_word_2() -> None:
    device = dataclasses.replace(read_esi(ESI), config_data=(0x0C05, 0x1234, 777, 0x5678))
    esc = Esc(build_sii(device, alias=0x4321), TestApplication(0))
    assert (u16(esc, 0x0140), u16(esc, 0x0150), u16(esc, 0x0152)) == (0x0C05, 0x1234, 0x5678)
    assert (u16(esc, 0x0982), esc.alias) == (777, 0x4321)
    esc.mem[0x0140:0x0154] = bytes(0x14)
    esc.write(0x0503, b'\x04')                              # reload: not the alias
    assert (u16(esc, 0x0140), u16(esc, 0x0150), u16(esc, 0x0152)) == (0x0C05, 0x1234, 0x5678)


def test_watchdog_time_from_the_registers_is_exact() -> None:
    esc = new_esc(watchdog_time=0.5)
    op(esc)
    esc.write(0x0420, struct.pack('<H', 100))              # 100 x 2500 x 40 ns = 10 ms
    assert esc.check_watchdog(0.01 - 5e-12) is False
    assert esc.check_watchdog(0.01) is True


def test_eeprom_read_across_the_end_of_a_full_eeprom_pads_after_the_data() -> None:
    device = dataclasses.replace(read_esi(ESI), eeprom_size=558)   # the image fills it
    sii = build_sii(device)
    esc = Esc(sii, TestApplication(0))
    esc.write(0x0502, struct.pack('<HI', 0x0100, 277))     # bytes 554-557, then past the end
    assert bytes(esc.mem[0x0508:0x0510]) == sii[554:558] + b'\xff' * 4
    assert sii[554:556] == b'\x00\x00'


def test_repeat_acknowledge_sets_only_the_repeat_bit() -> None:
    esc = new_esc()
    preop(esc)
    esc.write(SM2, sm(0x1155, 5, 0x64, enable=0))          # neighbours of SM1's bytes
    esc.write(0x1000, _mailbox_request().ljust(128, b'\0'))
    esc.write(SM1 + 6, b'\x03')
    assert esc.mem[SM1 + 7] == 0x02
    esc.write(SM1 + 6, b'\x01')
    assert esc.mem[SM1 + 7] == 0x00


def test_receive_times_above_2_to_the_31_ns() -> None:
    esc = new_esc()
    Segment([esc]).process(frame(datagram(BWR, (0, 0x0900), b'\0\0\0\0')), 3.0)
    assert struct.unpack_from('<I', esc.mem, 0x0900)[0] == 3_000_000_000


def test_a_system_time_write_of_its_low_half_word() -> None:
    esc, _ = _dc(1.0)                                       # own: 1e9 = 0x3B9ACA00
    esc.read(0x0910, 8)
    esc.write(0x0910, b'\x05\xca')                         # 0x3B9ACA05
    assert u32(esc, 0x092C) == 5


def test_a_logical_write_just_beside_an_fmmu_misses_it() -> None:
    esc, segment = _mapped(fmmu(0x204, 4, 0x1500, 2))
    assert result(segment, datagram(LWR, 0x208, b'\x01' * 4))[2] == 0
    assert result(segment, datagram(LWR, 0x200, b'\x01' * 4))[2] == 0
    assert bytes(esc.mem[0x1500:0x1504]) == bytes(4)


def test_a_logical_write_reaches_a_later_fmmu_past_a_missed_one() -> None:
    esc, segment = _mapped(fmmu(0x300, 4, 0x1400, 2), fmmu(0x100, 4, 0x1500, 2))
    assert result(segment, datagram(LWR, 0x100, b'\x01' * 4))[2] == 1
    assert bytes(esc.mem[0x1500:0x1504]) == b'\x01' * 4


def test_a_mailbox_length_above_0x7fff_is_an_invalid_size() -> None:
    esc = new_esc()
    preop(esc)
    esc.write(0x1000, (struct.pack('<HHBB', 0xFFFF, 0, 0, 0x03)
                       + struct.pack('<HBHBI', 2 << 12, 0x40, 0x1000, 0, 0)).ljust(128, b'\0'))
    reply = esc.read(0x1080, 128)
    assert reply is not None and reply[:10] == b'\x04\x00\x00\x00\x00\x10\x01\x00\x08\x00'


def test_coe_gets_exactly_the_mailbox_length_of_a_segmented_download() -> None:
    esc = new_esc()
    preop(esc)
    text = b'abcdefghijklmnopqrst'                           # 20 bytes: 4, then 16
    initiate = struct.pack('<HBHBI', 2 << 12, 0x21, 0x2101, 0, 20) + text[:4]
    esc.write(0x1000, (struct.pack('<HHBB', len(initiate), 0, 0, 0x03) + initiate)
              .ljust(128, b'\0'))
    assert esc.read(0x1080, 128) is not None
    last = struct.pack('<HB', 2 << 12, 0x01) + text[4:]
    esc.write(0x1000, (struct.pack('<HHBB', len(last), 0, 0, 0x03) + last).ljust(128, b'\0'))
    reply = esc.read(0x1080, 128)
    assert reply is not None and reply[6:9] == struct.pack('<HB', 3 << 12, 0x20)
    assert esc.application.dictionary.value(0x2101, 0) == text.decode()


def test_an_error_ignores_a_boot_request_without_acknowledge() -> None:
    esc = new_esc()
    esc.write(AL_CONTROL, b'\x02\x00')                     # refused: 0x0016
    esc.write(AL_CONTROL, b'\x03\x00')                     # BOOT, no acknowledge: ignored
    assert (esc.state, esc.error, esc.status_code) == (AlState.INIT, True, 0x0016)
    esc.write(AL_CONTROL, b'\x11\x00')                     # acknowledged in the same state
    assert (esc.state, esc.error, esc.status_code) == (AlState.INIT, False, 0)


def test_sm1_alone_is_still_a_mailbox() -> None:
    esc = new_esc()
    esc.write(SM1, sm(0x1080, 128, 0x22))                  # SM0 left disabled
    assert esc.read(0x1080, 1) is None                      # empty: not readable
    assert esc.read(0x1070, 16) == bytes(16)                # ends right at its start


def test_sm_registers_past_sm7_are_no_sm() -> None:
    esc = new_esc()
    assert esc.write(0x0840, sm(0x1400, 4, 0x24))
    esc.write(0x1400, b'\x01')
    assert esc.outputs_written is False


def test_a_queued_reply_survives_writes_of_other_sm_registers() -> None:
    esc = new_esc()
    esc.write(SM1, sm(0x1080, 128, 0x22, enable=0))        # a mailbox, not enabled yet
    esc.write(SM0, sm(0x1000, 128, 0x26))
    esc.write(0x1000, _mailbox_request().ljust(128, b'\0'))  # its reply waits in the queue
    esc.write(SM0, sm(0x1000, 128, 0x26))                  # SM0 again: ends at SM1's base
    esc.write(SM2, sm(0x1100, 5, 0x64))                    # starts at SM1's end
    esc.write(SM1, sm(0x1080, 128, 0x22))
    esc.write(0x1000, _mailbox_request(0x1018).ljust(128, b'\0'))
    reply = esc.read(0x1080, 128)
    assert reply is not None and struct.unpack_from('<H', reply, 9)[0] == 0x1000


def test_disabling_an_input_sm_leaves_the_mailbox_alone() -> None:
    esc = new_esc()
    preop(esc)
    esc.write(0x1000, _mailbox_request().ljust(128, b'\0'))
    esc.write(SM3, sm(0x1180, 19, 0x20, enable=0))
    assert esc.mem[SM1 + 5] & 0x08
    assert esc.read(0x1080, 128) is not None


def test_rewriting_sm1_unchanged_is_no_repeat_request() -> None:
    esc = new_esc()
    preop(esc)
    esc.write(0x1000, _mailbox_request().ljust(128, b'\0'))
    assert esc.read(0x1080, 128) is not None
    esc.write(SM1, sm(0x1080, 128, 0x22))
    assert not esc.mem[SM1 + 5] & 0x08 and esc.read(0x1080, 128) is None


def test_a_write_only_fmmu_is_not_read() -> None:
    esc, segment = _mapped(fmmu(0x100, 4, 0x1400, 2))
    esc.mem[0x1400:0x1404] = b'\x01\x02\x03\x04'
    assert result(segment, datagram(LRD, 0x100, 4))[1:] == (bytes(4), 0)


def test_only_fmmus_on_the_output_sm_wait_for_op() -> None:
    esc = new_esc()
    esc.write(SM2, sm(0x1100, 5, 0x64))
    esc.write(FMMU0, fmmu(0x100, 4, 0x1105, 2) + fmmu(0x200, 4, 0x10FC, 2)
              + fmmu(0x300, 4, 0x1400, 2))
    segment = Segment([esc])
    for logical in (0x100, 0x200, 0x300):
        assert result(segment, datagram(LWR, logical, b'\x01' * 4))[2] == 1, hex(logical)
    assert esc.outputs_written is False


def test_a_logical_read_reaches_a_later_fmmu_past_a_missed_one() -> None:
    esc, segment = _mapped(fmmu(0x300, 4, 0x1400, 1), fmmu(0x100, 4, 0x1500, 1))
    esc.mem[0x1500:0x1504] = b'\x01\x02\x03\x04'
    assert result(segment, datagram(LRD, 0x100, 4))[1:] == (b'\x01\x02\x03\x04', 1)


def test_logical_addresses_above_2_to_the_31() -> None:
    esc, segment = _mapped(fmmu(0x80000000, 4, 0x1400, 1))
    esc.mem[0x1400:0x1404] = b'\x01\x02\x03\x04'
    assert result(segment, datagram(LRD, 0x80000000, 4))[1:] == (b'\x01\x02\x03\x04', 1)


def test_working_counters_above_0x7fff() -> None:
    esc, segment = _mapped(fmmu(0x100, 4, 0x1400, 1))
    assert result(segment, datagram(LRD, 0x100, 4, wkc=0x8000))[2] == 0x8001
    assert result(segment, datagram(BRD, (0, 0), 1, wkc=0x9000))[2] == 0x9001


def test_station_addresses_and_positions_above_0x7fff() -> None:
    esc = new_esc()
    segment = Segment([esc])
    esc.write(0x0010, struct.pack('<H', 0x9000))
    assert result(segment, datagram(FPRD, (0x9000, 0x0000), 1))[1:] == (b'\x04', 1)
    assert result(segment, datagram(APRD, (0x7FFF, 0x0000), 1))[0] == 0x8000


def test_broadcast_reads_or_two_byte_values_little_endian() -> None:
    first, second = new_esc(), new_esc()
    segment = Segment([first, second])
    first.mem[0x0F80:0x0F82] = b'\x01\x02'
    second.mem[0x0F80:0x0F82] = b'\x10\x00'
    assert result(segment, datagram(BRD, (0, 0x0F80), b'\x00\x40'))[1:] == (b'\x11\x42', 2)


def test_brw_ors_two_byte_values_little_endian() -> None:
    first, second = new_esc(), new_esc()
    segment = Segment([first, second])
    first.mem[0x0F80:0x0F82] = b'\x01\x02'
    second.mem[0x0F80:0x0F82] = b'\x10\x00'
    data, wkc = result(segment, datagram(BRW, (0, 0x0F80), b'\x00\x40'))[1:]
    # First: writes 00 40, ORs 01 02 in: 01 42 goes on; second writes 01 42, ORs 10 00 in.
    assert (data, wkc) == (b'\x11\x42', 6)
    assert bytes(first.mem[0x0F80:0x0F82]) == b'\x00\x40'
    assert bytes(second.mem[0x0F80:0x0F82]) == b'\x01\x42'


def test_frmw_reply_keeps_the_frame_length() -> None:
    first, second = new_esc(), new_esc()
    segment = Segment([first, second])
    first.write(0x0010, b'\x01\x10')
    sent = frame(datagram(14, (0x1001, 0x0F80), b'\x99'), datagram(BRD, (0, 0x0000), 1))
    first.mem[0x0F80] = 0x11
    reply = segment.process(sent, 0.0)
    assert reply is not None and len(reply) == len(sent)
    assert reply[12:15] == b'\x11\x02\x00'                 # read at 0x1001, written at the other
    assert reply[-3:] == b'\x04\x02\x00'


@pytest.mark.parametrize(('time_', 'registers'), [
    (6.55354, (2498, 65535)),           # 65535.4 units of 100 us: still the reset divider
    (6.5536, (2499, 65510)),            # 65536 units: the next divider
    (7.8642, (2998, 65535)),            # exactly 3000 x 65535 x 40 ns
    (7.864204, (2999, 65513)),          # 100 x 40 ns more
    (7.8668610787992, (3000, 65513)),   # 65513.49999 units of 3002 x 40 ns
])
def test_watchdog_registers_at_the_divider_steps(time_: float,
                                                 registers: tuple[int, int]) -> None:
    esc = new_esc(watchdog_time=time_)
    assert (u16(esc, 0x0400), u16(esc, 0x0420)) == registers


def test_the_default_watchdog_time_is_100_ms() -> None:
    esc = Esc(sii_image(ESI), TestApplication(0))
    assert (u16(esc, 0x0400), u16(esc, 0x0420)) == (2498, 1000)
    op(esc)
    assert esc.check_watchdog(0.0999) is False and esc.check_watchdog(0.1) is True


def test_register_words_above_0x7fff_at_power_on() -> None:
    device = dataclasses.replace(read_esi(ESI), config_data=(0x8C05, 0x9234, 0x9000, 0xA678))
    esc = Esc(build_sii(device, alias=0x9001), TestApplication(0))
    assert (u16(esc, 0x0140), u16(esc, 0x0150), u16(esc, 0x0152)) == (0x8C05, 0x9234, 0xA678)
    assert (u16(esc, 0x0982), esc.alias) == (0x9000, 0x9001)


def test_an_application_code_above_0x7fff_shows_in_the_al_status() -> None:
    esc = new_esc()
    esc.application.refuse_op = 0x8001  # type: ignore[attr-defined]
    preop(esc)
    esc.write(SM2, sm(0x1100, 5, 0x64) + sm(0x1180, 19, 0x20))
    esc.write(AL_CONTROL, b'\x04\x00')
    esc.write(AL_CONTROL, b'\x08\x00')
    assert struct.unpack_from('<HHH', esc.mem, AL_STATUS) == (0x14, 0, 0x8001)


def test_each_trip_counts_once_and_clears_only_the_status_bit() -> None:
    esc = new_esc(watchdog_time=0.01)
    op(esc)
    esc.write(0x1100, b'\x01' * 5)
    assert esc.check_watchdog(0.02)
    assert (esc.mem[0x0440], esc.mem[0x0442]) == (0x00, 1)
    esc.write(AL_CONTROL, b'\x18\x00')
    assert esc.check_watchdog(0.04)
    assert (esc.watchdog_trips, esc.mem[0x0442]) == (2, 2)


def test_reading_an_output_sm_area_is_plain() -> None:
    esc = new_esc()
    esc.write(SM2, sm(0x1100, 5, 0x64))
    esc.mem[0x1100:0x1105] = b'\x01\x02\x03\x04\x05'
    assert esc.read(0x1100, 5) == b'\x01\x02\x03\x04\x05'


@pytest.mark.parametrize('control', [0x20, 0x21])
def test_sms_the_master_reads_are_no_outputs(control: int) -> None:
    esc = new_esc()
    esc.write(SM3, sm(0x1180, 19, control))
    esc.write(FMMU0, fmmu(0x100, 4, 0x1180, 2))
    esc.write(0x1180, b'\x01')
    assert esc.outputs_written is False
    assert result(Segment([esc]), datagram(LWR, 0x100, b'\x01' * 4))[2] == 1   # below OP


def test_a_write_to_an_output_sm_without_watchdog_does_not_feed_it() -> None:
    esc = new_esc()
    esc.write(SM2, sm(0x1100, 5, 0x24))
    esc.write(0x1100, b'\x01')
    assert esc.outputs_written and not esc.mem[0x0440] & 0x01


def test_a_multi_byte_register_write_masks_each_byte_on_its_own() -> None:
    esc = new_esc()
    esc.write(SM0, sm(0x1000, 0x7C, 0x26))
    esc.write(SM0 + 4, b'\x26\x00\x01')
    assert esc.mem[SM0 + 6] == 0x01


def test_writes_just_past_a_register_trigger_nothing() -> None:
    esc = new_esc(watchdog_time=0.00063)
    assert esc.write(0x0314, b'\x00')                         # past the error counters
    esc.mem[0x0120] = 0x02
    esc.write(SM0, sm(0x1000, 128, 0x26) + sm(0x1080, 128, 0x22))
    esc.write(0x0122, b'\x00')                               # past AL control
    assert esc.state is AlState.INIT
    esc.write(0x0502, b'\x00\x02')                           # a write: command error
    esc.write(0x0504, b'\x00')                               # past the command byte
    assert u16(esc, 0x0502) == 0x2040
    segment = Segment([esc])
    segment.process(frame(datagram(BRD, (0, 0), 1)), 1.0)
    esc.write(0x0904, b'\x00' * 4)                           # past the receive time latch
    assert bytes(esc.mem[0x0900:0x0904]) == bytes(4)
    esc.write(0x0918, b'\x00' * 8)                           # past the system time
    assert u32(esc, 0x092C) == 0
    esc.mem[0x0120] = 0x01
    op(esc)
    esc.write(0x0402, b'\x00\x00')                           # past the divider
    esc.write(0x0422, b'\x00\x00')                           # past the SM watchdog time
    # Still the constructor's 630 us, not the registers' 600 us (OP entered at 1.0 s).
    assert esc.check_watchdog(1.00061) is False and esc.check_watchdog(1.00064) is True


def test_receive_time_latch_outside_a_frame_uses_port_1_zero_until_a_frame() -> None:
    first = new_esc()
    Segment([first, new_esc()])
    first.write(0x0900, b'\x00' * 4)
    assert struct.unpack_from('<II', first.mem, 0x0900) == (0, 0)


def test_lost_frames_add_up() -> None:
    segment = Segment([new_esc()], lose_frame=lambda: True)
    for _ in range(3):
        segment.process(frame(datagram(LWR, 0, 4)), 0.0)
    assert (segment.frames, segment.cycle_frames, segment.lost_frames) == (3, 3, 3)


def test_enabling_sm1_with_its_repeat_bit_set_is_no_repeat_request() -> None:
    esc = new_esc()
    esc.write(SM1, struct.pack('<HHBBBB', 0x1080, 128, 0x22, 0, 0x03, 0))
    assert esc.mem[SM1 + 7] == 0x00


def test_an_fmmu_on_registers_fills_only_its_part_of_a_longer_datagram() -> None:
    esc, segment = _mapped(fmmu(0x100, 2, AL_STATUS, 1))
    assert result(segment, datagram(LRD, 0x100, 4))[1:] == (b'\x01\x00\x00\x00', 1)


def test_inactive_fmmus_map_nothing_whatever_their_other_bytes() -> None:
    table = bytearray(b'\x01' * 0x100)
    table[12::16] = bytes(16)                               # every active byte 0
    esc, segment = _mapped(bytes(table))
    assert result(segment, datagram(LRD, 0x01010101, 4))[2] == 0
    assert result(segment, datagram(LWR, 0x01010101, 4))[2] == 0


def test_an_sm_longer_than_the_memory_does_not_arm_the_watchdog() -> None:
    esc = new_esc(watchdog_time=0.01)
    op(esc)
    esc.write(SM2, sm(0x1100, 5, 0x24))                     # the output SM: no watchdog now
    esc.write(0x0820, sm(0x1400, 0x8000, 0x64))              # SM4: 32 KiB, watchdog on
    assert esc.check_watchdog(1.0) is False
