"""The wire hardware (a SOEM master of the emulated segment, ecat_arm.wire) against the
in-memory hardware, cycle by cycle on the same commands: the same states, and the same drive
states, fault codes, AL states and counters as the master sees them, through a servo that
stops sending (command timeout, stop-all, reset, enable) and a run of lost frames that trips
the sync-manager watchdog (docs/design.md §11)."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from ecat_arm.wire import WireHardware
from ecat_arm_core.hardware import ArmHardware

pytestmark = [pytest.mark.slow,
              pytest.mark.skipif(os.geteuid() != 0, reason='the wire needs root')]
FIELDS = ('q', 'dq', 'tau', 'qm', 'vm', 'tau_m', 'wrench', 'tool_position', 'friction',
          'contact_force')
#: What the master sees of each drive, and so what both must agree on.
SEEN = ('state', 'statusword', 'fault_code', 'fault_cause', 'al_state', 'al_status_code',
        'on_bus', 'working_counter', 'lost_frames', 'command_timeouts', 'watchdog_trips')
FRAME_COUNTERS = ('working_counter', 'lost_frames')


def _twins(params: dict) -> tuple[ArmHardware, WireHardware]:
    memory = ArmHardware(params)
    try:
        return memory, WireHardware({**params, 'bus': 'wire'})
    except BaseException:
        memory.close()
        raise


def _same(memory: ArmHardware, wire: WireHardware, cycle: int) -> None:
    a, b = memory.state(), wire.state()
    assert a.t == b.t
    for field in FIELDS:
        np.testing.assert_array_equal(getattr(a, field), getattr(b, field),
                                      err_msg=f'{field} at cycle {cycle}')
    # The in-memory diagnostics show the drives and ESCs themselves, the wire's what the master
    # read: after a lost frame it has not seen the last cycle (statusword bit 7, a watchdog
    # that tripped meanwhile) until the next frame comes back.
    keys = SEEN if memory.diagnostics()[0]['working_counter'] else FRAME_COUNTERS
    seen_a = [{k: d[k] for k in keys} for d in memory.diagnostics()]
    seen_b = [{k: d[k] for k in keys} for d in wire.diagnostics()]
    assert seen_a == seen_b, f'cycle {cycle}'
    if keys is SEEN:
        np.testing.assert_array_equal(memory.commanded_joints(), wire.commanded_joints())


def _step(twins: tuple[ArmHardware, WireHardware], command: np.ndarray,
          received: np.ndarray) -> None:
    for hw in twins:
        hw.step(command, received)
    _same(*twins, twins[0].cycle)


def test_a_silent_servo_trips_the_same_command_timeout_and_recovery() -> None:
    memory, wire = twins = _twins({})
    try:
        _same(memory, wire, 0)
        gravity = memory.world.gravity_torques()
        every = np.ones(7, dtype=bool)
        for _ in range(20):
            _step(twins, gravity, every)
        assert wire.commanded_joints().all()
        silent = every.copy()
        silent[3] = False
        for _ in range(15):
            _step(twins, gravity, silent)
        drives = wire.diagnostics()
        assert drives[3]['state'] == 'Fault' and drives[3]['fault_code'] == 0x8250
        assert drives[3]['command_timeouts'] == 1
        assert [d['state'] for i, d in enumerate(drives) if i != 3] == ['Quick stop active'] * 6
        assert drives[0]['cause'] == 'quick stop: joint4 faulted'
        for hw in twins:
            assert hw.reset_faults() == (True, 'resetting joint4: Switch on disabled after the '
                                               'fault reaction')
        for _ in range(3):
            _step(twins, gravity, every)
        for hw in twins:
            assert hw.enable()[0]
        for _ in range(10):
            _step(twins, gravity, every)
        assert wire.commanded_joints().all()
    finally:
        for hw in twins:
            hw.close()


def test_lost_frames_trip_the_same_sync_manager_watchdog() -> None:
    memory, wire = twins = _twins({'fault.frame_loss': 0.5, 'watchdog_timeout': 0.004,
                                   'command_timeout': 1.0, 'wire.frame_timeout': 0.001})
    try:
        gravity = memory.world.gravity_torques()
        every = np.ones(7, dtype=bool)
        for _ in range(150):
            _step(twins, gravity, every)
        drives = wire.diagnostics()
        assert drives[0]['lost_frames'] > 40
        assert all(d['al_state'] == 'SAFE-OP + ERR' and d['al_status_code'] == 0x001B
                   and d['watchdog_trips'] == 1 and d['state'] == 'Switch on disabled'
                   for d in drives)
        assert not wire.commanded_joints().any()
    finally:
        for hw in twins:
            hw.close()


def test_a_non_finite_command_is_not_sent_and_its_drive_is_disabled() -> None:
    wire = WireHardware({'bus': 'wire'})
    try:
        gravity = wire.state().tau.copy()
        every = np.ones(7, dtype=bool)
        for _ in range(10):
            wire.step(gravity, every)
        bad = gravity.copy()
        bad[3] = np.nan
        wire.step(bad, every)
        for _ in range(5):
            wire.step(gravity, every)
        drives = wire.diagnostics()
        assert drives[3]['rejected_commands'] == 1 and drives[3]['state'] == 'Switch on disabled'
        assert drives[3]['cause'] == 'non-finite target torque'
        assert all(d['state'] == 'Quick stop active' for i, d in enumerate(drives) if i != 3)
        assert np.all(wire.state().tau_m == 0.0)
    finally:
        wire.close()


def test_with_stop_all_off_the_others_run_on_as_in_memory() -> None:
    memory, wire = twins = _twins({'fault.stop_all_on_fault': False})
    try:
        gravity = memory.world.gravity_torques()
        every = np.ones(7, dtype=bool)
        silent = every.copy()
        silent[3] = False
        for received in [every] * 10 + [silent] * 15:
            _step(twins, gravity, received)
        drives = wire.diagnostics()
        assert drives[3]['state'] == 'Fault'
        assert [d['state'] for i, d in enumerate(drives) if i != 3] == ['Operation enabled'] * 6
    finally:
        for hw in twins:
            hw.close()


def test_a_long_watchdog_time_is_taken_exactly() -> None:
    # Beyond the 16 bits of 100 us of SM watchdog register 0x0420 (6.5535 s).
    memory, wire = twins = _twins({'watchdog_timeout': 8.0})
    try:
        gravity = memory.world.gravity_torques()
        for _ in range(10):
            _step(twins, gravity, np.ones(7, dtype=bool))
        assert wire.commanded_joints().all()
    finally:
        for hw in twins:
            hw.close()


KILLED_MASTER = """
import sys
from ecat_arm.wire import WireHardware
hw = WireHardware({'bus': 'wire'})
print(hw._slaves.pid, flush=True)
sys.stdin.read()
"""


def _namespaces_in_use() -> set[str]:
    """The network namespaces of every process (one that ends meanwhile is skipped)."""
    out = set()
    for pid in filter(str.isdigit, os.listdir('/proc')):
        try:
            out.add(os.readlink(f'/proc/{pid}/ns/net'))
        except OSError:
            pass
    return out


def test_a_killed_master_leaves_no_slaves_and_no_namespace_behind() -> None:
    master = subprocess.Popen([sys.executable, '-c', KILLED_MASTER], stdin=subprocess.PIPE,
                              stdout=subprocess.PIPE, text=True)
    try:
        assert master.stdout is not None
        slaves = int(master.stdout.readline())
        namespace = os.readlink(f'/proc/{slaves}/ns/net')
        assert namespace != os.readlink('/proc/self/ns/net')
        master.send_signal(signal.SIGKILL)
        master.wait()
        deadline = time.monotonic() + 10
        while os.path.exists(f'/proc/{slaves}') and time.monotonic() < deadline:
            time.sleep(0.05)
        # The slaves died with their master, and with the last process in it the namespace
        # (it has no name that would keep it).
        assert not os.path.exists(f'/proc/{slaves}')
        assert namespace not in _namespaces_in_use()
    finally:
        if master.poll() is None:
            master.kill()
