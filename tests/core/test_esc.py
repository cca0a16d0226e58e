"""The ESC and the segment at the datagram level: addressing, working counters, FMMUs, the
cycle hook, frame loss, the AL state machine, the SM watchdog, the mailbox, SII and DC."""
from __future__ import annotations

import struct

import pytest
from wire_app import ESI, INPUT_FORMAT, TestApplication, make_segment

from ecat_arm_core.esc import (
    APRD,
    APRW,
    APWR,
    ARMW,
    BRD,
    BRW,
    BWR,
    FPRD,
    FPRW,
    FPWR,
    FRMW,
    HOP_NS,
    LRD,
    LRW,
    LWR,
    NOP,
    AlState,
    Esc,
    MalformedFrame,
    Segment,
)
from ecat_arm_core.sii import parse_sii, sii_image

SM0, SM2, FMMU0, AL_CONTROL, AL_STATUS = 0x0800, 0x0810, 0x0600, 0x0120, 0x0130


def datagram(command: int, address: int | tuple[int, int], data: bytes | int) -> bytes:
    payload = bytes(data) if isinstance(data, int) else data
    if isinstance(address, tuple):
        address = address[0] | address[1] << 16
    return struct.pack('<BBIHH', command, 0x5A, address, len(payload), 0) + payload + b'\0\0'


def frame(*datagrams: bytes) -> bytes:
    parts = []
    for n, part in enumerate(datagrams):
        if n < len(datagrams) - 1:  # "more datagrams follow"
            length = struct.unpack_from('<H', part, 6)[0] | 0x8000
            part = part[:6] + struct.pack('<H', length) + part[8:]
        parts.append(part)
    body = b''.join(parts)
    return struct.pack('<H', len(body) | 0x1000) + body


def replies(reply: bytes | None) -> list[tuple[int, bytes, int]]:
    """(ADP, data, working counter) of each returned datagram."""
    assert reply is not None
    out, offset = [], 2
    while True:
        adp, length = struct.unpack_from('<H', reply, offset + 2)[0], \
            struct.unpack_from('<H', reply, offset + 6)[0]
        n = length & 0x7FF
        data = reply[offset + 10:offset + 10 + n]
        out.append((adp, data, struct.unpack_from('<H', reply, offset + 10 + n)[0]))
        offset += 12 + n
        if not length & 0x8000:
            return out


def one(segment: Segment, *datagrams: bytes, now: float = 0.0) -> list[tuple[int, bytes, int]]:
    return replies(segment.process(frame(*datagrams), now))


def sm(start: int, length: int, control: int, enable: int = 1) -> bytes:
    return struct.pack('<HHBBBB', start, length, control, 0, enable, 0)


def fmmu(logical: int, length: int, physical: int, kind: int) -> bytes:
    return struct.pack('<IHBBHBBB3x', logical, length, 0, 7, physical, 0, kind, 1)


def addresses(segment: Segment) -> None:
    for n in range(len(segment.escs)):
        one(segment, datagram(APWR, (-n & 0xFFFF, 0x0010), struct.pack('<H', 0x1001 + n)))


def to_preop(segment: Segment) -> None:
    addresses(segment)
    one(segment, datagram(BWR, (0, SM0), sm(0x1000, 128, 0x26) + sm(0x1080, 128, 0x22)))
    one(segment, datagram(BWR, (0, AL_CONTROL), struct.pack('<H', 0x12)))


def to_op(segment: Segment, now: float = 0.0) -> None:
    """PRE-OP, SAFE-OP, OP as SOEM does it; slave n's outputs at logical 5n, inputs at
    35 + 19n (the map ``ecx_config_map_group`` makes for 7 slaves)."""
    to_preop(segment)
    one(segment, datagram(BWR, (0, SM2), sm(0x1100, 5, 0x64) + sm(0x1180, 19, 0x20)))
    count = len(segment.escs)
    for n in range(count):
        one(segment, datagram(FPWR, (0x1001 + n, FMMU0),
                              fmmu(5 * n, 5, 0x1100, 2) + fmmu(5 * count + 19 * n, 19, 0x1180, 1)))
    one(segment, datagram(BWR, (0, AL_CONTROL), struct.pack('<H', 4)))
    segment.process(frame(datagram(LRW, 0, 24 * count)), now)
    one(segment, datagram(BWR, (0, AL_CONTROL), struct.pack('<H', 8)), now=now)


def states(segment: Segment) -> list[tuple[int, int]]:
    return [struct.unpack_from('<HxxH', esc.mem, AL_STATUS) for esc in segment.escs]


def test_working_counters_and_auto_increment_on_three_slaves() -> None:
    segment, _ = make_segment(3)
    addresses(segment)
    results = one(segment,
                  datagram(NOP, 0, 2),
                  datagram(APRD, (0xFFFF, 0x0010), 2),     # position 1
                  datagram(APWR, (0xFFFE, 0x0F80), b'\x11'),
                  datagram(APRW, (0, 0x0F80), b'\x22'),
                  datagram(FPRD, (0x1003, 0x0F80), 1),
                  datagram(FPWR, (0x1002, 0x0F81), b'\x33'),
                  datagram(FPRW, (0x1002, 0x0F81), b'\x44'),
                  datagram(BRD, (0, 0x0000), 1),
                  datagram(BWR, (0, 0x0F82), b'\x55'),
                  datagram(BRW, (0, 0x0F82), b'\x66'),
                  datagram(FPRD, (0x7777, 0x0010), 2))     # nobody
    assert [wkc for _, _, wkc in results] == [0, 1, 1, 3, 1, 1, 3, 3, 3, 9, 0]
    # Auto-increment and broadcast positions come back incremented by each slave.
    assert [adp for adp, _, _ in results][1:4] == [2, 1, 3]
    assert results[1][1] == b'\x02\x10'                    # slave 1's address
    assert results[3][1] == b'\x00' and results[4][1] == b'\x11'
    assert results[6][1] == b'\x33'                        # FPRW returns the old content
    assert results[7][1] == b'\x04'                        # BRD of the ESC type
    assert bytes(segment.escs[1].mem[0x0F81:0x0F82]) == b'\x44'
    # BRW: each slave writes what reaches it and ORs its old content into what goes on.
    assert [esc.mem[0x0F82] for esc in segment.escs] == [0x66, 0x77, 0x77]
    assert results[9][1] == b'\x77'


def test_broadcast_read_ors_the_slaves_data() -> None:
    segment, _ = make_segment(3)
    for n, esc in enumerate(segment.escs):
        esc.mem[0x0F90] = 1 << n
    assert one(segment, datagram(BRD, (0, 0x0F90), 1))[0][1:] == (b'\x07', 3)


def test_armw_and_frmw_read_at_the_addressed_slave_and_write_at_the_others() -> None:
    segment, _ = make_segment(3)
    addresses(segment)
    for n, esc in enumerate(segment.escs):
        esc.mem[0x0F80] = 0x10 + n
    assert one(segment, datagram(FRMW, (0x1002, 0x0F80), b'\x99'))[0][1:] == (b'\x11', 3)
    # Slave 0 wrote what the master sent, slave 2 what slave 1 read.
    assert [esc.mem[0x0F80] for esc in segment.escs] == [0x99, 0x11, 0x11]
    assert one(segment, datagram(ARMW, (0, 0x0F80), b'\x00'))[0][1:] == (b'\x99', 3)
    assert [esc.mem[0x0F80] for esc in segment.escs] == [0x99, 0x99, 0x99]


def test_topology_shows_a_line() -> None:
    segment, _ = make_segment(3)
    dl = [struct.unpack_from('<H', esc.mem, 0x0110)[0] for esc in segment.escs]
    assert [(s & 0x0300, s & 0x0C00) for s in dl] == [(0x0200, 0x0800)] * 2 + [(0x0200, 0x0400)]


def test_lrw_puts_outputs_at_their_physical_addresses_and_returns_inputs() -> None:
    segment, apps = make_segment(3)
    to_op(segment)
    outputs = b''.join(struct.pack('<Hbh', 0x0F, 10, 100 * n) for n in range(3))
    sent = outputs + bytes(57)
    (_, data, wkc), = one(segment, datagram(LRW, 0, sent), now=0.001)
    assert wkc == 9                                         # 3 x (+2 write, +1 read)
    for n, esc in enumerate(segment.escs):
        assert bytes(esc.mem[0x1100:0x1105]) == outputs[5 * n:5 * n + 5]
        assert esc.outputs() == outputs[5 * n:5 * n + 5]
    assert data[:15] == outputs                             # outputs come back as sent
    inputs = [struct.unpack(INPUT_FORMAT, data[15 + 19 * n:34 + 19 * n]) for n in range(3)]
    # The hook ran before the read: each slave's inputs echo this frame's outputs.
    assert [(i[1], i[4], i[5]) for i in inputs] == [(10, 100 * n, 0x0F) for n in range(3)]
    assert [i[3] for i in inputs] == [0, 1, 2]
    # LRD reads only (+1 each), LWR writes only (+1 each).
    assert one(segment, datagram(LRD, 15, 57))[0][2] == 3
    assert one(segment, datagram(LWR, 0, 15))[0][2] == 3
    assert apps[0].cycles == 3


def test_cycle_hook_runs_once_between_writes_and_reads() -> None:
    segment, _ = make_segment(2)
    to_op(segment)
    seen = []

    def hook(now: float) -> None:
        seen.append((now, [esc.outputs() for esc in segment.escs],
                     [esc.outputs_written for esc in segment.escs]))
        for esc in segment.escs:
            esc.set_inputs(bytes([0xAB]) * 19)

    segment.on_cycle = hook
    sent = bytes(range(1, 11)) + bytes(38)
    results = one(segment, datagram(FPRD, (0x1001, 0x0130), 2), datagram(LRW, 0, sent),
                  datagram(FRMW, (0x1001, 0x0910), 8), now=0.05)
    assert seen == [(0.05, [bytes(range(1, 6)), bytes(range(6, 11))], [True, True])]
    assert results[1][1][10:] == bytes([0xAB]) * 38 and results[1][2] == 6
    assert results[0][2] == 1 and results[2][2] == 2
    # A frame without a logical write is no cycle frame.
    one(segment, datagram(LRD, 10, 38))
    assert len(seen) == 1 and segment.cycle_frames == 2


def test_lost_frame_applies_nothing_but_runs_the_hook() -> None:
    lose = [False]
    segment, apps = make_segment(2, lose_frame=lambda: lose[0])
    to_op(segment)
    cycles = apps[0].cycles
    lose[0] = True
    before = bytes(segment.escs[0].mem)
    assert segment.process(frame(datagram(LRW, 0, b'\x01' * 48),
                                 datagram(FPWR, (0x1001, 0x0F80), b'\x01')), 1.0) is None
    assert apps[0].cycles == cycles + 1 and segment.lost_frames == 1
    assert segment.escs[0].outputs_written is False
    after = bytes(segment.escs[0].mem)
    assert after[0x1100:0x1105] == before[0x1100:0x1105] and after[0x0F80] == before[0x0F80]
    # Non-cycle frames are never lost.
    assert segment.process(frame(datagram(BRD, (0, 0), 1)), 1.0) is not None


def test_al_transitions_and_their_refusals() -> None:
    segment, apps = make_segment(1)
    addresses(segment)

    def request(value: int) -> tuple[int, int]:
        one(segment, datagram(FPWR, (0x1001, AL_CONTROL), struct.pack('<H', value)))
        return states(segment)[0]

    assert request(2) == (0x11, 0x0016)        # no mailbox SMs: invalid mailbox config
    assert request(2) == (0x11, 0x0016)        # no acknowledge: the error stays
    assert request(0x11) == (0x01, 0)           # acknowledged
    one(segment, datagram(FPWR, (0x1001, SM0), sm(0x1000, 128, 0x26) + sm(0x1080, 64, 0x22)))
    assert request(0x12) == (0x11, 0x0016)     # SM1 shorter than the SII says
    assert request(1) == (0x01, 0)             # INIT needs no acknowledge: the error clears
    one(segment, datagram(FPWR, (0x1001, SM0), sm(0x1000, 128, 0x26) + sm(0x1080, 128, 0x22)))
    assert request(0x18) == (0x11, 0x0011)     # INIT -> OP is no transition
    assert request(0x13) == (0x11, 0x0013)     # INIT -> BOOT: no bootstrap
    assert request(0x17) == (0x11, 0x0012)     # unknown state
    assert request(0x12) == (0x02, 0)
    assert request(0x13) == (0x12, 0x0011)     # BOOT from PRE-OP is no transition
    assert request(0x12) == (0x02, 0)          # acknowledged, the state stays
    one(segment, datagram(FPWR, (0x1001, SM2), sm(0x1100, 4, 0x64) + sm(0x1180, 19, 0x20)))
    assert request(4) == (0x12, 0x001D)        # 4 output bytes, the application takes 5
    one(segment, datagram(FPWR, (0x1001, SM2), sm(0x1100, 5, 0x64) + sm(0x1180, 19, 0x20, 0)))
    assert request(0x14) == (0x12, 0x001E)     # input SM not enabled
    one(segment, datagram(FPWR, (0x1001, SM2), sm(0x1100, 5, 0x64) + sm(0x1180, 19, 0x20)))
    assert request(0x14) == (0x04, 0)
    apps[0].refuse_op = 0x0024
    assert request(8) == (0x14, 0x0024)        # the application refuses
    assert request(2) == (0x14, 0x0024)        # without acknowledge only INIT is served
    assert request(0x12) == (0x02, 0)          # acknowledged and down to PRE-OP
    assert request(4) == (0x04, 0)
    assert request(8) == (0x14, 0x0024)
    assert request(1) == (0x01, 0)             # INIT without acknowledge, the error cleared
    assert apps[0].transitions[-1] == (AlState.SAFE_OP, AlState.INIT)
    apps[0].refuse_op = 0
    assert request(2) == (0x02, 0) and request(4) == (0x04, 0) and request(8) == (0x08, 0)
    assert request(0x13) == (0x18, 0x0011)     # BOOT from OP: refused, the slave stays in OP


def test_a_refused_request_in_op_keeps_the_outputs_live() -> None:
    segment, apps = make_segment(2, watchdog_time=0.25)
    to_op(segment, now=0.125)
    lrw = datagram(LRW, 0, b'\x07' * 10 + bytes(38))
    one(segment, datagram(FPWR, (0x1001, AL_CONTROL), struct.pack('<H', 0x03)), now=0.125)
    assert states(segment) == [(0x18, 0x0011), (0x08, 0)]
    esc = segment.escs[0]
    assert esc.operational and apps[0].transitions[-1] == (AlState.SAFE_OP, AlState.OP)
    assert one(segment, lrw, now=0.25)[0][2] == 6            # 2 x 3: outputs written
    assert esc.outputs() == b'\x07' * 5 and apps[0].last_outputs == b'\x07' * 5
    # Its watchdog still guards the live outputs; the trip goes to SAFE-OP, outputs zero.
    segment.tick(0.5)
    assert states(segment) == [(0x14, 0x001B)] * 2 and not esc.operational
    assert one(segment, lrw, now=0.5)[0][2] == 2             # 2 x 1: inputs only
    assert esc.outputs() == bytes(5) and apps[0].last_outputs == bytes(5)


def test_sm_watchdog_trips_at_exactly_its_time_and_zeroes_outputs() -> None:
    # Times are binary fractions, so the differences are exact.
    segment, apps = make_segment(2, watchdog_time=0.25)
    to_op(segment, now=0.125)
    lrw = datagram(LRW, 0, b'\x07' * 10 + bytes(38))
    one(segment, lrw, now=0.25)
    assert segment.escs[0].outputs() == b'\x07' * 5
    assert struct.unpack_from('<H', segment.escs[0].mem, 0x0420)[0] == 2500
    segment.tick(0.5 - 1e-9)
    assert states(segment) == [(0x08, 0)] * 2
    segment.tick(0.5)
    assert states(segment) == [(0x14, 0x001B)] * 2
    esc = segment.escs[0]
    assert (esc.watchdog_trips, esc.last_watchdog_trip, esc.last_watchdog_interval) \
        == (1, 0.5, 0.25)
    assert esc.outputs() == bytes(5) and esc.mem[0x0440] & 0x01 == 0
    assert apps[0].transitions[-1] == (AlState.OP, AlState.SAFE_OP)
    # Frames do not leave the safe state (inputs only: 1 per slave): the master acknowledges
    # and asks for OP again.
    assert one(segment, lrw, now=0.625)[0][2] == 2
    assert esc.outputs() == bytes(5)
    one(segment, datagram(BWR, (0, AL_CONTROL), struct.pack('<H', 0x18)), now=0.625)
    assert states(segment) == [(0x08, 0)] * 2 and esc.outputs() == b'\x07' * 5
    # A tolerance makes it trip that much earlier.
    one(segment, lrw, now=0.75)
    segment.watchdog_tolerance = 0.0625
    segment.tick(0.875)
    assert states(segment) == [(0x08, 0)] * 2
    segment.tick(0.9375)
    assert states(segment) == [(0x14, 0x001B)] * 2 and esc.last_watchdog_interval == 0.1875


def test_sm_watchdog_keeps_the_constructors_time_exactly() -> None:
    # 8 s is more than 16 bits of 100 us: the registers show it with the smallest divider that
    # fits ((3050 + 2) x 40 ns x 65531 = 8.000024 s); the ESC keeps 8 s.
    segment, _ = make_segment(1, watchdog_time=8.0)
    esc = segment.escs[0]
    assert struct.unpack_from('<H', esc.mem, 0x0400) + struct.unpack_from('<H', esc.mem, 0x0420) \
        == (3050, 65531)
    assert 0xFFFF * 3051 * 40e-9 < 8.0
    to_op(segment, now=0.125)
    one(segment, datagram(LRW, 0, 24), now=0.25)
    segment.tick(8.25 - 1e-6)
    assert states(segment) == [(0x08, 0)]
    segment.tick(8.25)
    assert states(segment) == [(0x14, 0x001B)] and esc.last_watchdog_interval == 8.0
    # 630 us is 6.3 units of 100 us: the registers show 6 (600 us), the ESC keeps 630 us.
    segment, _ = make_segment(1, watchdog_time=0.00063)
    assert struct.unpack_from('<H', segment.escs[0].mem, 0x0420)[0] == 6
    to_op(segment, now=0.0)
    segment.tick(0.00062)
    assert states(segment) == [(0x08, 0)]
    segment.tick(0.00063)
    assert states(segment) == [(0x14, 0x001B)]


@pytest.mark.parametrize(('register', 'value', 'trip'), [
    (0x0420, 6, 0.0006),                     # 6 x 100 us
    (0x0400, 498, 0.00012),                  # 6 units of (498 + 2) x 40 ns (20 us)
])
def test_sm_watchdog_follows_its_registers_once_the_master_writes_them(
        register: int, value: int, trip: float) -> None:
    segment, _ = make_segment(1, watchdog_time=0.00063)
    one(segment, datagram(BWR, (0, register), struct.pack('<H', value)))
    to_op(segment, now=0.0)
    segment.tick(trip * 0.99)
    assert states(segment) == [(0x08, 0)]
    segment.tick(trip)
    assert states(segment) == [(0x14, 0x001B)]


@pytest.mark.parametrize(('time_', 'registers'), [
    (0.0, (2498, 0)), (0.00004, (2498, 1)), (6.5535, (2498, 0xFFFF)), (10.0, (3813, 65531))])
def test_sm_watchdog_registers_at_power_on(time_: float, registers: tuple[int, int]) -> None:
    esc = make_segment(1, watchdog_time=time_)[0].escs[0]
    assert struct.unpack_from('<H', esc.mem, 0x0400) + struct.unpack_from('<H', esc.mem, 0x0420) \
        == registers


@pytest.mark.parametrize('time_', [-0.001, 10.001, float('nan')])
def test_sm_watchdog_time_outside_0_to_10_s_is_refused(time_: float) -> None:
    with pytest.raises(ValueError, match='outside 0..10 s'):
        make_segment(1, watchdog_time=time_)


def mailbox_exchange(segment: Segment, request: bytes, now: float = 0.0) -> tuple[bytes, int]:
    """Write a mailbox message to SM0 of slave 1, read SM1: (reply, wkc of the read)."""
    (_, _, wkc), = one(segment, datagram(FPWR, (0x1001, 0x1000), request.ljust(128, b'\0')))
    assert wkc == 1
    (_, status, _), = one(segment, datagram(FPRD, (0x1001, 0x080D), 1))
    assert status[0] & 0x08
    (_, reply, wkc), = one(segment, datagram(FPRD, (0x1001, 0x1080), 128))
    return reply, wkc


def test_mailbox_carries_an_sdo_and_empties_when_read() -> None:
    segment, _ = make_segment(1)
    to_preop(segment)
    # An empty SM1 cannot be read: no working counter.
    assert one(segment, datagram(FPRD, (0x1001, 0x1080), 128))[0][2] == 0
    coe = struct.pack('<HBHBI', 2 << 12, 0x40, 0x6072, 0, 0)
    reply, wkc = mailbox_exchange(segment, struct.pack('<HHBB', 10, 0, 0, 0x13) + coe)
    assert wkc == 1
    length, _, _, kind = struct.unpack_from('<HHBB', reply)
    assert (length, kind & 0x0F, kind >> 4) == (10, 3, 1)
    assert reply[6:16] == struct.pack('<HBHB', 3 << 12, 0x4B, 0x6072, 0) + b'\xe8\x03\0\0'
    assert one(segment, datagram(FPRD, (0x1001, 0x080D), 1))[0][1] == b'\x00'
    # SM0 cannot be read by the master, SM1 not written.
    assert one(segment, datagram(FPRD, (0x1001, 0x1000), 1))[0][2] == 0
    assert one(segment, datagram(FPWR, (0x1001, 0x1080), b'\x00'))[0][2] == 0


def test_mailbox_repeat_request_puts_the_last_reply_back() -> None:
    segment, _ = make_segment(1)
    to_preop(segment)
    coe = struct.pack('<HBHBI', 2 << 12, 0x40, 0x1000, 0, 0)
    first, _ = mailbox_exchange(segment, struct.pack('<HHBB', 10, 0, 0, 0x23) + coe)
    # The master toggles the repeat request (SM1 activate bit 1) as SOEM does.
    one(segment, datagram(FPWR, (0x1001, 0x080D), b'\x00\x03'))
    (_, pdi, _), = one(segment, datagram(FPRD, (0x1001, 0x080F), 1))
    assert pdi[0] & 0x02                                  # repeat acknowledged
    (_, again, wkc), = one(segment, datagram(FPRD, (0x1001, 0x1080), 128))
    assert wkc == 1 and again == first


def test_unknown_mailbox_type_gets_a_mailbox_error() -> None:
    segment, _ = make_segment(1)
    to_preop(segment)
    reply, _ = mailbox_exchange(segment, struct.pack('<HHBB', 4, 0, 0, 0x14) + bytes(4))
    assert reply[5] & 0x0F == 0 and struct.unpack_from('<HH', reply, 6) == (1, 2)


@pytest.mark.parametrize('sms', [
    sm(0x1000, 4, 0x26) + sm(0x1080, 128, 0x22),      # SM0 shorter than the mailbox header
    sm(0x1000, 15, 0x26) + sm(0x1080, 128, 0x22),     # SM0 too short for an SDO
    sm(0x1000, 128, 0x26) + sm(0x1FF0, 128, 0x22),    # SM1 runs past the memory
    sm(0x1000, 128, 0x26) + sm(0x0F80, 128, 0x22),    # SM1 starts below the process RAM
    sm(0x1000, 128, 0x26) + sm(0x1080, 15, 0x22),     # SM1 too short for an SDO
], ids=['sm0-4-bytes', 'sm0-15-bytes', 'sm1-past-memory', 'sm1-below-ram', 'sm1-15-bytes'])
def test_unusable_mailbox_sms_work_as_not_enabled(sms: bytes) -> None:
    segment, _ = make_segment(1)
    addresses(segment)
    esc = segment.escs[0]
    one(segment, datagram(FPWR, (0x1001, SM0), sms))
    assert bytes(esc.mem[SM0:SM0 + 16]) == sms                 # read back as written
    # An SDO request filling SM0's area and a repeat request on SM1: no reply shows up.
    request = struct.pack('<HHBB', 10, 0, 0, 0x13) + struct.pack('<HBHBI', 2 << 12, 0x40,
                                                                 0x1000, 0, 0)
    request = request.ljust(max(struct.unpack_from('<H', sms, 2)[0], 16), b'\0')
    assert one(segment, datagram(FPWR, (0x1001, 0x1000), request))[0][2] == 1
    one(segment, datagram(FPWR, (0x1001, 0x080E), b'\x03'))
    assert not one(segment, datagram(FPRD, (0x1001, 0x080D), 1))[0][1][0] & 0x08
    assert bytes(esc.mem[0x0F80:0x1000]) == bytes(128)
    assert bytes(esc.mem[0x1FF0:0x2000]) == bytes(16)
    # PRE-OP needs both mailboxes: refused with its AL status code.
    one(segment, datagram(FPWR, (0x1001, AL_CONTROL), struct.pack('<H', 2)))
    assert states(segment) == [(0x11, 0x0016)]


def test_an_sii_whose_mailbox_is_too_small_for_an_sdo_is_refused() -> None:
    sii = sii_image(ESI, alias=1, serial=1)
    at = sii.rindex(struct.pack('<HH', 0x1000, 128))        # SM0 in the SYNCM category
    small = sii[:at + 2] + struct.pack('<H', 15) + sii[at + 4:]
    assert parse_sii(small).sms[0].size == 15
    with pytest.raises(ValueError, match='mailboxes of 15/128 bytes are too small'):
        Esc(small, TestApplication(0))


def test_fmmus_map_only_the_part_of_their_range_inside_the_memory() -> None:
    segment, _ = make_segment(1)
    addresses(segment)
    esc = segment.escs[0]
    esc.mem[0x1FF0:0x2000] = bytes(range(1, 17))
    one(segment, datagram(FPWR, (0x1001, FMMU0), fmmu(0x100, 32, 0x1FF0, 1)
                          + fmmu(0x200, 8, 0xFFF8, 1) + fmmu(0x300, 16, 0x1FF8, 2)))
    assert one(segment, datagram(LRD, 0x100, 32))[0][1:] == (bytes(range(1, 17)) + bytes(16), 1)
    assert one(segment, datagram(LRD, 0x200, 8))[0][2] == 0    # wholly outside: ignored
    assert one(segment, datagram(LWR, 0x300, b'\xAA' * 16))[0][2] == 1
    assert bytes(esc.mem[0x1FF0:0x2000]) == bytes(range(1, 9)) + b'\xAA' * 8


def test_eeprom_reads_eight_bytes_per_command() -> None:
    segment, _ = make_segment(2)
    addresses(segment)
    (_, status, _), = one(segment, datagram(FPRD, (0x1002, 0x0502), 2))
    assert struct.unpack('<H', status)[0] & 0x0040          # 8-byte reads
    one(segment, datagram(FPWR, (0x1002, 0x0502), struct.pack('<HIH', 0x0100, 0x0008, 0)))
    (_, data, _), = one(segment, datagram(FPRD, (0x1002, 0x0508), 8))
    assert struct.unpack('<II', data) == (0xECA70000, 0x402)
    assert one(segment, datagram(FPRD, (0x1002, 0x0012), 2))[0][1] == b'\x02\x00'  # alias
    # Writes are refused with the command error bit.
    one(segment, datagram(FPWR, (0x1002, 0x0502), struct.pack('<HIH', 0x0201, 0x0040, 0)))
    (_, status, _), = one(segment, datagram(FPRD, (0x1002, 0x0502), 2))
    assert struct.unpack('<H', status)[0] & 0x2000


def test_dc_receive_times_show_the_hops() -> None:
    segment, _ = make_segment(3)
    addresses(segment)
    one(segment, datagram(BWR, (0, 0x0900), 4), now=2.0)
    times = [struct.unpack_from('<II', esc.mem, 0x0900) for esc in segment.escs]
    base = 2_000_000_000 & 0xFFFFFFFF
    assert times[0] == (base, base + 4 * HOP_NS)
    assert times[1] == (base + HOP_NS, base + 3 * HOP_NS)
    assert times[2][0] == base + 2 * HOP_NS
    one(segment, datagram(FPWR, (0x1002, 0x0920), struct.pack('<q', -2_000_000_000)))
    (_, data, _), = one(segment, datagram(FPRD, (0x1002, 0x0910), 8), now=2.5)
    assert struct.unpack('<Q', data)[0] == 500_000_000 + HOP_NS


def test_dropped_slave_is_bypassed() -> None:
    segment, _ = make_segment(3)
    addresses(segment)
    segment.escs[1].dropped = True
    (adp, _, wkc), = one(segment, datagram(BRD, (0, 0x0130), 2))
    assert (adp, wkc) == (2, 2)
    assert one(segment, datagram(FPRD, (0x1002, 0x0130), 2))[0][2] == 0
    assert one(segment, datagram(FPRD, (0x1003, 0x0130), 2))[0][2] == 1


@pytest.mark.parametrize(('data', 'message'), [
    (b'\x01', '2-byte header'),
    (struct.pack('<H', 0x2000 | 12) + bytes(12), 'type 2'),
    (struct.pack('<H', 0x1000 | 40) + bytes(12), 'says 40 bytes'),
    (struct.pack('<H', 0x1000 | 12) + datagram(APRD, 0, 4)[:12], 'runs past'),
    (struct.pack('<H', 0x1000 | 12) + bytes([20]) + bytes(11), 'unknown datagram command'),
])
def test_malformed_frames_are_malformed_frame_errors(data: bytes, message: str) -> None:
    segment, _ = make_segment(1)
    with pytest.raises(MalformedFrame, match=message):
        segment.process(data, 0.0)
    assert issubclass(MalformedFrame, ValueError)


def test_a_malformed_frame_applies_nothing() -> None:
    segment, apps = make_segment(1)
    good = frame(datagram(BWR, (0, 0x0F80), b'\x01'), datagram(LRW, 0, 24))
    runs_past = struct.pack('<H', struct.unpack_from('<H', good)[0] - 1) + good[2:-1]
    unknown = good[:15] + bytes([20]) + good[16:]   # the LRW (after 2 + 13 bytes) made 20
    for bad in (runs_past, unknown):
        with pytest.raises(MalformedFrame):
            segment.process(bad, 0.0)
    assert segment.escs[0].mem[0x0F80] == 0 and apps[0].cycles == 0
    assert (segment.frames, segment.cycle_frames) == (0, 0)
    assert segment.process(good, 0.0) is not None and segment.escs[0].mem[0x0F80] == 1


@pytest.mark.parametrize('hook', ['on_cycle', 'lose_frame'])
def test_errors_of_the_cycle_propagate_unchanged(hook: str) -> None:
    segment, _ = make_segment(1)
    to_op(segment)
    fault = ValueError('the plant diverged')

    def fail(*_: object) -> bool:
        raise fault

    setattr(segment, hook, fail)
    with pytest.raises(ValueError) as raised:
        segment.process(frame(datagram(LRW, 0, 24)), 0.001)
    assert raised.value is fault and not isinstance(raised.value, MalformedFrame)

