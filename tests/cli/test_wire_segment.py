"""SOEM (through pysoem), a master written elsewhere, against the emulated segment of 7
drives on a veth pair in a network namespace of its own (tests/wire_segment.py)."""
from __future__ import annotations

import os
import struct
import time
from collections.abc import Iterator

import pysoem
import pytest
from wire_app import INPUT_FORMAT, LONG_TEXT
from wire_segment import WireSegment, wire_segment

from ecat_arm.ethernet import entered_namespace
from ecat_arm.wire import patient_soem

pytestmark = pytest.mark.skipif(os.geteuid() != 0,
                                reason='the wire needs root for its network namespace')


patient_soem()  # the segment is a Python process: SOEM's 2 ms assume an ESC's µs
#: µs to wait for a frame that must come back (a loaded machine may deschedule the segment).
PATIENT = 100_000


@pytest.fixture
def wire(request: pytest.FixtureRequest) -> Iterator[WireSegment]:
    """The served segment; its SM watchdog time (s) by indirect parametrization, else 0.1."""
    with wire_segment(getattr(request, 'param', 0.1)) as served:
        yield served


def open_master(wire: WireSegment) -> pysoem.Master:
    with entered_namespace(wire.namespace):
        master = pysoem.Master()
        master.open(wire.master)
    return master


@pytest.fixture
def master(wire: WireSegment) -> Iterator[pysoem.Master]:
    master = open_master(wire)
    try:
        yield master
    finally:
        master.close()


def to_op(master: pysoem.Master) -> None:
    assert master.config_init() == 7
    assert master.config_map() == 7 * (5 + 19)
    assert master.state_check(pysoem.SAFEOP_STATE, 50000) == pysoem.SAFEOP_STATE
    # In SAFE-OP a cycle frame reads the inputs and writes no outputs: 1 per slave.
    master.send_processdata()
    assert master.receive_processdata(PATIENT) == 7
    master.state = pysoem.OP_STATE
    master.write_state()
    assert master.state_check(pysoem.OP_STATE, 50000) == pysoem.OP_STATE


def cycle(master: pysoem.Master) -> int:
    master.send_processdata()
    wkc: int = master.receive_processdata(PATIENT)
    return wkc


def test_config_init_finds_seven_slaves_with_their_sii_identity(
        master: pysoem.Master) -> None:
    assert master.config_init() == 7
    for n, slave in enumerate(master.slaves):
        assert (slave.name, slave.man, slave.id, slave.rev) == (
            'ecat_arm joint drive', 0xECA70000, 0x402, 0x00010000)
        assert struct.unpack('<H', slave._fprd(0x0012, 2))[0] == n + 1   # station alias
    assert master.read_state() == pysoem.PREOP_STATE


def test_config_map_reads_the_pdo_mapping_with_complete_access(
        wire: WireSegment, master: pysoem.Master) -> None:
    master.config_init()
    assert master.config_map() == 168
    assert [(len(s.output), len(s.input)) for s in master.slaves] == [(5, 19)] * 7
    assert master.expected_wkc == 7 * 3
    # Per slave: 0x1C00, 0x1C12, 0x1600, 0x1C13, 0x1A00, each one complete access upload.
    assert wire.stats()['coe'] == {'upload_complete': 7 * 5}


def test_state_machine_up_down_and_a_refused_request(master: pysoem.Master) -> None:
    to_op(master)
    slave = master.slaves[2]
    # BOOT from OP is no transition: the error flag, but the slave stays in OP, outputs live.
    slave.state = pysoem.BOOT_STATE
    slave.write_state()
    master.read_state()
    assert (slave.state, slave.al_status) == (pysoem.OP_STATE | 0x10, 0x0011)
    assert cycle(master) == master.expected_wkc
    # INIT needs no acknowledge: down, the error cleared.
    slave.state = pysoem.INIT_STATE
    slave.write_state()
    assert slave.state_check(pysoem.INIT_STATE, 50000) == pysoem.INIT_STATE
    # INIT -> OP is not a transition: the error flag with AL status code 0x0011.
    slave.state = pysoem.OP_STATE
    slave.write_state()
    slave.state_check(pysoem.OP_STATE, 20000)
    master.read_state()
    assert (slave.state, slave.al_status) == (pysoem.INIT_STATE | 0x10, 0x0011)
    slave.state = pysoem.INIT_STATE | pysoem.STATE_ACK
    slave.write_state()
    master.read_state()
    assert (slave.state, slave.al_status) == (pysoem.INIT_STATE, 0)
    master.state = pysoem.INIT_STATE
    master.write_state()
    assert master.state_check(pysoem.INIT_STATE, 50000) == pysoem.INIT_STATE


def test_sdo_expedited_normal_segmented_and_aborts(master: pysoem.Master) -> None:
    master.config_init()
    slave = master.slaves[0]
    assert slave.sdo_read(0x2101, 0) == b''                         # empty: size 0
    assert slave.sdo_read(0x6072, 0) == struct.pack('<H', 1000)
    slave.sdo_write(0x6072, 0, struct.pack('<H', 1234))
    assert slave.sdo_read(0x6072, 0) == struct.pack('<H', 1234)
    assert master.slaves[1].sdo_read(0x6072, 0) == struct.pack('<H', 1000)
    assert slave.sdo_read(0x1008, 0) == b'ecat_arm joint drive'
    assert slave.sdo_read(0x2100, 0).decode() == LONG_TEXT          # segmented upload
    note = ''.join(chr(65 + n % 26) for n in range(300)).encode()
    slave.sdo_write(0x2101, 0, note)                                 # segmented download
    assert slave.sdo_read(0x2101, 0, size=400) == note
    assert slave.sdo_read(0x1C12, 0, ca=True) == b'\x01\x00\x00\x16'
    assert struct.unpack('<I', slave.sdo_read(0x1018, 4))[0] == 1000
    with pytest.raises(pysoem.SdoError) as missing:
        slave.sdo_read(0x7777, 0)
    assert missing.value.abort_code == 0x06020000
    with pytest.raises(pysoem.SdoError) as read_only:
        slave.sdo_write(0x1000, 0, bytes(4))
    assert read_only.value.abort_code == 0x06010002


def test_two_seconds_of_cyclic_exchange(wire: WireSegment, master: pysoem.Master) -> None:
    to_op(master)
    counters, cycles = [], 0
    started = time.monotonic()
    while time.monotonic() - started < 2.0:
        torque = cycles % 1000
        for n, slave in enumerate(master.slaves):
            slave.output = struct.pack('<Hbh', 0x000F, 10, torque - n)
        assert cycle(master) == master.expected_wkc
        cycles += 1
        inputs = [struct.unpack(INPUT_FORMAT, s.input) for s in master.slaves]
        counters.append(inputs[0][2])
        # The hook ran between the frame's writes and reads: this cycle's outputs come back.
        assert [(i[4], i[5], i[3]) for i in inputs] == [(torque - n, 0x000F, n) for n in range(7)]
    assert cycles > 1000, f'{cycles} cycles in 2 s'
    assert all(b - a == 1 for a, b in zip(counters, counters[1:]))


def test_config_dc_and_sync0(master: pysoem.Master) -> None:
    master.config_init()
    master.config_map()
    assert master.config_dc()
    for slave in master.slaves:
        slave.dc_sync(True, 1_000_000)
    assert all(s._fprd(0x0981, 1) == b'\x03' for s in master.slaves)
    assert struct.unpack('<I', master.slaves[3]._fprd(0x09A0, 4))[0] == 1_000_000
    assert struct.unpack('<I', master.slaves[3]._fprd(0x0928, 4))[0] == 3 * 500  # 3 hops
    assert cycle(master) == 7                       # SAFE-OP: the inputs only
    # The frame's FRMW carried the reference clock's system time, close to the master's.
    now = (time.time() - 946684800) * 1e9
    assert abs(master.dc_time - now) < 5e9


@pytest.mark.parametrize('wire', [0.2], indirect=True)
def test_sm_watchdog_trips_when_the_master_stops_cycling(wire: WireSegment,
                                                         master: pysoem.Master) -> None:
    to_op(master)
    for _ in range(50):
        assert cycle(master) == master.expected_wkc
    time.sleep(0.5)
    master.read_state()
    assert [(s.state, s.al_status) for s in master.slaves] == [
        (pysoem.SAFEOP_STATE | 0x10, 0x001B)] * 7
    stats = wire.stats()
    assert stats['watchdog_trips'] == [1] * 7
    assert all(0.2 <= t < 0.7 for t in stats['watchdog_intervals'])


# The lost frame is waited for PATIENT µs: a watchdog longer than that stays quiet.
@pytest.mark.parametrize('wire', [1.0], indirect=True)
def test_a_lost_frame_is_one_short_cycle(wire: WireSegment, master: pysoem.Master) -> None:
    to_op(master)
    assert [cycle(master) for _ in range(5)] == [master.expected_wkc] * 5
    wire.lose_next()
    results = [cycle(master) for _ in range(3)]
    # The lost frame does not come back: SOEM's EC_NOFRAME.
    assert results == [-1] + [master.expected_wkc] * 2
    assert wire.stats()['lost_frames'] == 1
