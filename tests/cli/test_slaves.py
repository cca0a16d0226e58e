"""``ecat-arm slaves``: the emulated segment with its arm, served on one end of a veth pair, and
SOEM (through pysoem), a master no one here wrote, on the other: it lists the slaves, reads
their PDO map, reads and writes the max torque 0x6072 by SDO, takes the segment to OP, enables
joint 4 through the CiA 402 controlword and cycles 2 s; the sync-manager watchdog drops the
slaves to SAFE-OP with AL status 0x001B once the master stops (docs/design.md §11)."""
from __future__ import annotations

import os
import struct
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pysoem
import pytest

from ecat_arm.ethernet import entered_namespace, veth_namespace
from ecat_arm.wire import patient_soem
from ecat_arm_core.cia402 import MODE_CST, State, state_from_statusword
from ecat_arm_core.pdo import RXPDO, TXPDO

pytestmark = [pytest.mark.slow,
              pytest.mark.skipif(os.geteuid() != 0, reason='the wire needs root')]
JOINT4 = 3
#: Joint 4's rated torque 0x6076 (the actuator table's torque limit), mNm.
JOINT4_RATED_MNM = 176_000
#: The controlword a master writes towards Operation enabled from each state.
ENABLE = {State.SWITCH_ON_DISABLED: 0x06, State.READY_TO_SWITCH_ON: 0x07,
          State.SWITCHED_ON: 0x0F, State.OPERATION_ENABLED: 0x0F}


class Served:
    """An ``ecat-arm slaves`` process on one end of a fresh veth pair; the master end."""

    def __init__(self, namespace: str, master_end: str, process: subprocess.Popen,
                 log: Path) -> None:
        self.namespace, self.master_end, self.process, self.log = (
            namespace, master_end, process, log)

    def open_master(self) -> pysoem.Master:
        with entered_namespace(self.namespace):
            master = pysoem.Master()
            master.open(self.master_end)
        return master


patient_soem()  # the segment is a Python process: SOEM's 2 ms assume an ESC's µs


@pytest.fixture
def served(request, tmp_path) -> Iterator[Served]:
    extra = getattr(request, 'param', [])
    with veth_namespace('ecst') as (namespace, master_end, segment_end):
        log = tmp_path / 'slaves.log'
        with log.open('w') as out:
            process = subprocess.Popen(
                [sys.executable, '-m', 'ecat_arm.cli', 'slaves', segment_end, '--netns',
                 namespace, '--experiment', 'torque_step_rigid', *extra], stderr=out)
        try:
            deadline = time.monotonic() + 60
            while 'Ctrl-C stops' not in log.read_text():
                assert process.poll() is None, log.read_text()
                assert time.monotonic() < deadline, 'the slaves did not start'
                time.sleep(0.05)
            yield Served(namespace, master_end, process, log)
        finally:
            process.terminate()
            process.wait(10)


def _to_op(master: pysoem.Master) -> None:
    master.state = pysoem.SAFEOP_STATE
    master.write_state()
    assert master.state_check(pysoem.SAFEOP_STATE, 2_000_000) == pysoem.SAFEOP_STATE
    master.send_processdata()  # in SAFE-OP a frame reads the inputs only: 1 per slave
    assert master.receive_processdata(100_000) == 7
    master.state = pysoem.OP_STATE
    master.write_state()
    assert master.state_check(pysoem.OP_STATE, 2_000_000) == pysoem.OP_STATE


def _cycle(master: pysoem.Master, words: list[tuple[int, int]]) -> list[tuple[int, ...]]:
    """One LRW with each drive's (controlword, target torque); every drive's TxPDO."""
    for slave, (word, target) in zip(master.slaves, words, strict=True):
        slave.output = RXPDO.pack(word, MODE_CST, target)
    master.send_processdata()
    assert master.receive_processdata(100_000) == master.expected_wkc
    return [TXPDO.unpack(slave.input) for slave in master.slaves]


def test_soem_lists_maps_configures_and_cycles_the_emulated_arm(served) -> None:
    master = served.open_master()
    try:
        assert master.config_init() == 7
        for i, slave in enumerate(master.slaves):
            assert slave.name == 'ecat_arm joint drive'
            assert (slave.man, slave.id, slave.rev) == (0xECA70000, 0x402, 0x00010000)
            assert struct.unpack('<H', slave._fprd(0x0012, 2))[0] == i + 1  # station alias
        slave = master.slaves[JOINT4]
        assert struct.unpack('<H', slave.sdo_read(0x6072, 0))[0] == 2000
        assert struct.unpack('<I', slave.sdo_read(0x6076, 0))[0] == JOINT4_RATED_MNM
        assert struct.unpack('<I', slave.sdo_read(0x1000, 0))[0] == 0x00020192
        slave.sdo_write(0x6072, 0, struct.pack('<H', 1500))
        assert struct.unpack('<H', slave.sdo_read(0x6072, 0))[0] == 1500
        with pytest.raises(pysoem.SdoError) as refused:
            slave.sdo_write(0x6072, 0, struct.pack('<H', 0))
        assert refused.value.abort_code == 0x06090030
        with pytest.raises(pysoem.SdoError) as read_only:
            slave.sdo_write(0x6076, 0, struct.pack('<I', 1))
        assert read_only.value.abort_code == 0x06010002
        # The PDO map, read over CoE (complete access to 0x1C12/0x1C13).
        assert master.config_map() == 7 * (RXPDO.size + TXPDO.size)
        assert all((len(s.output), len(s.input)) == (RXPDO.size, TXPDO.size)
                   for s in master.slaves)
        assert master.expected_wkc == 7 * 3
        _to_op(master)

        # Joint 4 through the CiA 402 state machine, then a target above its max torque.
        idle = [(0x00, 0)] * 7
        seen = state_from_statusword(_cycle(master, idle)[JOINT4][0])  # the drives' power-up
        assert seen is State.SWITCH_ON_DISABLED
        states, words, torques = [], [], []
        started = time.monotonic()
        while time.monotonic() - started < 2.0:
            command = list(idle)
            command[JOINT4] = (ENABLE[seen], 1800 if seen is State.OPERATION_ENABLED else 0)
            pdo = _cycle(master, command)[JOINT4]
            seen = state_from_statusword(pdo[0])
            states.append(seen)
            words.append(pdo[0])
            torques.append(pdo[4])
        assert len(states) > 500
        assert states[:3] == [State.READY_TO_SWITCH_ON, State.SWITCHED_ON,
                              State.OPERATION_ENABLED]
        assert all(s is State.OPERATION_ENABLED for s in states[2:])
        # Operation enabled in CST: voltage enabled, remote, drive follows the command value;
        # bit 11 (internal limit active) once the 1800 per mille target is clamped at 1500.
        assert words[-1] == 0x1237 | 0x0800
        assert torques[-1] == 1500
        # The other joints stayed where the master left them: Switch on disabled.
        last = _cycle(master, idle)
        assert all(state_from_statusword(last[i][0]) is State.SWITCH_ON_DISABLED
                   for i in range(7) if i != JOINT4)

        # Down and up again.
        for state in (pysoem.SAFEOP_STATE, pysoem.PREOP_STATE, pysoem.INIT_STATE):
            master.state = state
            master.write_state()
            assert master.state_check(state, 2_000_000) == state
    finally:
        master.close()


@pytest.mark.parametrize('served', [['--set', 'hardware.watchdog_timeout=0.3']], indirect=True)
def test_sm_watchdog_drops_the_slaves_to_safe_op_and_disables_the_drive(served) -> None:
    master = served.open_master()
    try:
        assert master.config_init() == 7
        master.config_map()
        _to_op(master)
        idle = [(0x00, 0)] * 7
        seen = state_from_statusword(_cycle(master, idle)[JOINT4][0])
        started = time.monotonic()
        while time.monotonic() - started < 0.5:  # every cycle well inside the watchdog time
            command = list(idle)
            command[JOINT4] = (ENABLE[seen], 0)
            seen = state_from_statusword(_cycle(master, command)[JOINT4][0])
        assert seen is State.OPERATION_ENABLED
        time.sleep(1.0)  # the master stops cycling
        master.read_state()
        for slave in master.slaves:
            assert slave.state == pysoem.SAFEOP_STATE | pysoem.STATE_ERROR
            assert slave.al_status == 0x001B
        # The next frame is the drives' next cycle: their outputs have their safe value, so
        # joint 4 goes to Switch on disabled (torque off, brake closed) whatever the frame
        # carries; the slaves in SAFE-OP only read (working counter 1 each).
        command = list(idle)
        command[JOINT4] = (0x0F, 500)
        for slave, (word, target) in zip(master.slaves, command, strict=True):
            slave.output = RXPDO.pack(word, MODE_CST, target)
        master.send_processdata()
        assert master.receive_processdata(100_000) == 7
        word, _, _, _, torque, _, _ = TXPDO.unpack(master.slaves[JOINT4].input)
        assert state_from_statusword(word) is State.SWITCH_ON_DISABLED and torque == 0
    finally:
        master.close()


@pytest.mark.parametrize('args, message', [
    (['no-such-if0'], 'no-such-if0: cannot open a raw socket'),
    (['lo', '--netns', 'no-such-namespace'], "no network namespace 'no-such-namespace'"),
    (['lo', '--set', 'hardware.no_such_parameter=1'], 'no_such_parameter'),
])
def test_bad_input_is_one_line_and_exit_2(args, message) -> None:
    result = subprocess.run([sys.executable, '-m', 'ecat_arm.cli', 'slaves', *args],
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], result.stderr


@pytest.mark.parametrize('command, message', [
    (['run', 'torque_step_rigid', '--inprocess', '--set', 'hardware.bus=wire'],
     'ecat-arm run: hardware.bus=wire: the EtherCAT wire needs CAP_NET_ADMIN, CAP_NET_RAW, '
     'CAP_SYS_ADMIN (root) for its network namespace and raw sockets; missing: CAP_NET_ADMIN, '
     'CAP_NET_RAW'),
    (['slaves', 'lo'], 'ecat-arm slaves: lo: a raw EtherCAT socket needs CAP_NET_RAW'),
])
def test_without_the_network_capabilities_it_is_one_line_and_exit_2(command, message,
                                                                    tmp_path) -> None:
    # Root without CAP_NET_ADMIN and CAP_NET_RAW, as in a container that drops them (CAP_SYS_ADMIN
    # alone is tested below).
    result = subprocess.run(['setpriv', '--bounding-set=-net_admin,-net_raw', sys.executable,
                             '-m', 'ecat_arm.cli', *command], capture_output=True, text=True,
                            timeout=60, cwd=tmp_path)
    assert result.returncode == 2, result.stderr
    assert result.stderr.strip().splitlines()[-1].startswith(message), result.stderr
    assert len(result.stderr.strip().splitlines()) == 1, result.stderr


def test_without_cap_sys_admin_the_wire_is_one_line_and_exit_2(tmp_path) -> None:
    # docker --cap-add NET_ADMIN gives CAP_NET_ADMIN, not the CAP_SYS_ADMIN of setns/unshare.
    result = subprocess.run(['setpriv', '--bounding-set=-sys_admin', sys.executable, '-m',
                             'ecat_arm.cli', 'run', 'torque_step_rigid', '--inprocess', '--set',
                             'hardware.bus=wire'], capture_output=True, text=True, timeout=60,
                            cwd=tmp_path)
    assert result.returncode == 2, result.stderr
    assert result.stderr.strip().splitlines() == [
        'ecat-arm run: hardware.bus=wire: the EtherCAT wire needs CAP_NET_ADMIN, CAP_NET_RAW, '
        'CAP_SYS_ADMIN (root) for its network namespace and raw sockets; missing: '
        'CAP_SYS_ADMIN'], result.stderr
