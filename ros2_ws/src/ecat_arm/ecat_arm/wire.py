"""``hardware.bus: wire``: the hardware as a real EtherCAT master of the emulated segment
(docs/design.md §11).

:class:`WireHardware` has the interface of :class:`~ecat_arm_core.hardware.ArmHardware` (what
:class:`~ecat_arm.nodes.hardware_cycle.HardwareCycle` drives), but its bus is a wire:

- a network namespace of its own with a veth pair in it (:mod:`ecat_arm.ethernet`; needs
  CAP_NET_ADMIN);
- on one end the emulated segment, :class:`~ecat_arm_core.drive_slave.ArmSegment` (seven CiA
  402 drive slaves and the arm behind them), served by ``ecat-arm slaves`` in a process of its
  own (pysoem holds the GIL in most of its calls, so a server thread here would stall);
- on the other end SOEM, through pysoem, as the master: ``config_init`` (7 slaves, their
  identity checked against the ESI), the command counter switched on by SDO (0x2011),
  ``config_map`` (PDO assignment read over CoE), SAFE-OP (one frame reads state 0), OP, then one
  LRW per cycle.

The master's CiA 402 device control is the in-memory bus's (:func:`~ecat_arm_core.bus.
next_controlword`, :func:`~ecat_arm_core.bus.stop_all`), fed from the statuswords it reads. What
it publishes is what a master knows: the TxPDOs decoded (motor position and velocity, torque
actual, joint torque sensor), the AL states and the working counter. The link-side encoders,
the F/T sensor and the ground truth are not on the segment (as in memory, the link encoder is
not in the TxPDO): the slaves' process hands them over in shared memory (:class:`PlantSignals`).
Diagnostics come from the master's view: state and error code from the statusword and 0x603F,
``al_state``/``al_status_code`` from the AL status registers, the counters counted by the
master.

Lock-step: the segment steps its plant on the cycle's frame and the master waits until the
slaves are done with it, so a wire run gives the same joint data as the in-memory bus. A frame
the segment loses is not answered: the master counts it lost and keeps its input image.
"""
from __future__ import annotations

import contextlib
import math
import os
import select
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator, Mapping
from multiprocessing import resource_tracker, shared_memory
from pathlib import Path

import numpy as np
import pysoem
from numpy.typing import ArrayLike

from ecat_arm.ethernet import WireError, entered_namespace
from ecat_arm_core.bus import (
    AL_STATUS_SM_WATCHDOG,
    FAULT_CAUSES,
    WKC_PER_DRIVE,
    WKC_READ_ONLY,
    Goal,
    disable_reply,
    enable_reply,
    encode_target,
    next_controlword,
    reset_reply,
    stop_all,
)
from ecat_arm_core.cia402 import (
    FAULT_COMMAND_TIMEOUT,
    FAULT_NON_FINITE_TARGET,
    MODE_CST,
    State,
    state_from_statusword,
)
from ecat_arm_core.config import dump_parameters
from ecat_arm_core.drive_slave import COMMAND_COUNTER_OBJECT, COMMAND_COUNTER_SHIFT, esi_path
from ecat_arm_core.hardware import JOINTS, HardwareState, resolve_parameters
from ecat_arm_core.parameters import Value
from ecat_arm_core.pdo import RXPDO, TXPDO, PdoScaling
from ecat_arm_core.sii import read_esi

_FAULTED = (State.FAULT_REACTION_ACTIVE, State.FAULT)
#: How long the master waits for an AL state change (SOEM's state_check), us.
_STATE_TIMEOUT_US = 2_000_000
#: How long the slaves' process may take to start (imports, plant) and to stop, s.
_START_TIMEOUT = 60.0
_STOP_TIMEOUT = 5.0
#: How long a lock-step master waits for the slaves to finish a cycle before it gives up, s.
_CYCLE_TIMEOUT = 60.0
#: The veth pair of the slaves' namespace: the master's end and the segment's.
MASTER_END, SEGMENT_END = 'ecat-master', 'ecat-segment'


def patient_soem() -> None:
    """Give SOEM's datagrams, EEPROM and safe waits 1 s instead of 2-20 ms: the segment is a
    Python process that a loaded machine can deschedule for milliseconds, where SOEM's timeouts
    assume an ESC's microseconds, and a lock-step run must not take a late answer for a slave
    off the bus. The segment loses only cycle frames (``fault.frame_loss``), which the master
    does not wait for this way. Process-wide (pysoem's settings)."""
    timeouts = pysoem.settings.timeouts
    timeouts.ret = max(timeouts.ret, 1_000_000)
    timeouts.safe = max(timeouts.safe, 1_000_000)
    timeouts.eeprom = max(timeouts.eeprom, 1_000_000)


class PlantSignals:
    """What the slaves' process hands the master besides the frames: the plant's signals that
    are not on the segment (link encoders, F/T sensor, ground truth) and its counters, in shared
    memory.

    Float64 slots: ready, the cycle whose frame the slaves are done with, frames, cycle frames,
    lost frames, seconds spent processing frames, the longest, the seconds of the cycle frames,
    the seconds of their applications' cycle (drives and plant); then q, dq (n each), wrench
    (6), tool position (3), friction (n), contact force (3). The slaves write a cycle's values
    before they answer its frame, and its number once they did (or lost it), so a master that
    waits for the number reads the values of the cycle it just exchanged, and its frame is in
    its socket by then unless it was lost.
    """

    _HEADER = 9

    def __init__(self, memory: shared_memory.SharedMemory, n: int, done_fd: int = -1) -> None:
        self._memory = memory
        self.n = n
        #: The read end (the master's) or the write end (the slaves') of the cycle pipe.
        self.done_fd = done_fd
        #: The master's copy of the write end until the slaves' process has it (pass_fds).
        self.write_fd = -1
        self.slots = np.ndarray((self._HEADER + 5 * n + 12,), dtype=np.float64,
                                buffer=memory.buf)
        ends = np.cumsum([self._HEADER, n, n, 6, 3, n, 3]).tolist()
        self._fields = tuple(slice(a, b) for a, b in zip(ends[:-1], ends[1:]))

    @property
    def name(self) -> str:
        return self._memory.name

    @classmethod
    @contextlib.contextmanager
    def create(cls, n: int) -> Iterator[PlantSignals]:
        """A new block for n joints, removed on exit (the master's side)."""
        memory = shared_memory.SharedMemory(create=True, size=8 * (cls._HEADER + 5 * n + 12))
        read_end, write_end = os.pipe()
        signals = cls(memory, n, read_end)
        signals.write_fd = write_end
        try:
            signals.slots[:] = 0.0
            yield signals
        finally:
            del signals.slots
            memory.close()
            memory.unlink()
            os.close(read_end)
            signals.close_write_end()

    @classmethod
    def attach(cls, name: str, n: int, done_fd: int) -> PlantSignals:
        """The master's block and the write end of its pipe (the slaves' side; the master owns
        and removes them)."""
        memory = shared_memory.SharedMemory(name=name)
        # Python 3.11 tracks an attached block as if created here and would remove it at exit.
        resource_tracker.unregister(memory._name, 'shared_memory')  # type: ignore[attr-defined]
        return cls(memory, n, done_fd)

    def publish(self, state: HardwareState, counters: tuple[float, ...]) -> None:
        """The slaves' side, after each cycle: the plant's signals and the counters."""
        slots = self.slots
        for field, values in zip(self._fields, (state.q, state.dq, state.wrench,
                                                state.tool_position, state.friction,
                                                state.contact_force), strict=True):
            slots[field] = values
        slots[2:self._HEADER] = counters

    def done(self, cycle: int) -> None:
        """The slaves' side: the frame of the cycle that led to ``cycle`` is answered (or
        lost), and its signals are published; wakes the master."""
        self.slots[1] = cycle
        os.write(self.done_fd, b'.')

    def close_write_end(self) -> None:
        """The master's side, once the slaves' process holds the write end."""
        if self.write_fd >= 0:
            os.close(self.write_fd)
            self.write_fd = -1

    def set_ready(self) -> None:
        self.slots[0] = 1.0

    def wait_ready(self, process: subprocess.Popen, timeout: float) -> None:
        """Wait for the slaves' process to serve (WireError if it ends or takes too long)."""
        deadline = time.monotonic() + timeout
        while not self.slots[0]:
            if process.poll() is not None:
                raise WireError(f'wire: the slaves\' process ended ({process.returncode}) '
                                'before it served')
            if time.monotonic() > deadline:
                raise WireError(f'wire: the slaves\' process did not serve within {timeout:g} s')
            time.sleep(0.01)

    def wait(self, cycle: int, process: subprocess.Popen, timeout: float) -> bool:
        """The master's side: wait until the slaves are done with ``cycle``'s frame (True), for
        at most ``timeout`` s. The slaves write a byte to :attr:`done_fd` after each cycle
        frame: the master sleeps in the kernel."""
        deadline = time.monotonic() + timeout
        while self.slots[1] < cycle:
            left = min(1.0, deadline - time.monotonic())
            if left <= 0.0:
                return False
            if select.select([self.done_fd], [], [], left)[0]:
                os.read(self.done_fd, 4096)
            elif process.poll() is not None:
                raise WireError(f'wire: the slaves\' process ended ({process.returncode})')
        return True

    def read(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                            np.ndarray]:
        """The master's side: copies of q, dq, wrench, tool position, friction and contact
        force as last published."""
        q, dq, wrench, tool, friction, contact = (self.slots[f].copy() for f in self._fields)
        return q, dq, wrench, tool, friction, contact

    @property
    def counters(self) -> dict[str, float]:
        """The slaves' frames, cycle frames, lost frames and processing seconds (total, longest,
        of the cycle frames, of the drives and plant in them)."""
        return dict(zip(('frames', 'cycle_frames', 'lost_frames', 'process_seconds',
                         'max_process_seconds', 'cycle_process_seconds', 'plant_seconds'),
                        self.slots[2:self._HEADER].tolist()))


class WireHardware:
    """The arm behind a real EtherCAT master (see the module docstring); ``params`` as for
    :class:`~ecat_arm_core.hardware.ArmHardware`, plus ``wire.frame_timeout`` (s)."""

    def __init__(self, params: Mapping[str, Value]) -> None:
        self._stack = contextlib.ExitStack()
        try:
            self._open(params)
        except BaseException:
            self._stack.close()
            raise

    def _open(self, params: Mapping[str, Value]) -> None:
        # The master's own copy of the plant parameters (scaling, limits, braked joints); the
        # plant itself runs behind the segment, in the slaves' process.
        values = resolve_parameters(params)
        self.parameters = values
        self._frame_timeout_us = int(float(values['wire.frame_timeout']) * 1e6)
        self.joint_names = JOINTS
        self.n = n = len(JOINTS)
        self.cycle_time = float(values['cycle_time'])
        self._lockstep = values['mode'] == 'lockstep'
        self.cycle = 0
        self.scaling = PdoScaling([float(values[f'{j}.torque_limit']) for j in JOINTS],
                                  int(values['encoder_resolution']),
                                  float(values['torque_sensor_resolution']))
        self.plant = self._stack.enter_context(PlantSignals.create(n))
        directory = Path(self._stack.enter_context(tempfile.TemporaryDirectory()))
        params_file = directory / 'hardware.yaml'
        params_file.write_text(dump_parameters({'hardware': dict(params)}))
        # The slaves make a network namespace of their own with the veth pair: it goes with
        # the last process or socket in it, so a killed run leaves no namespace behind.
        self._slaves = subprocess.Popen(
            [sys.executable, '-m', 'ecat_arm.cli', 'slaves', SEGMENT_END, '--veth', MASTER_END,
             '--params-file', str(params_file), '--plant-memory', self.plant.name,
             '--plant-fd', str(self.plant.write_fd), '--clock', 'plant'],
            pass_fds=(self.plant.write_fd,))
        self.plant.close_write_end()
        self._stack.callback(self._stop_slaves)
        self.plant.wait_ready(self._slaves, _START_TIMEOUT)
        patient_soem()
        with entered_namespace(f'/proc/{self._slaves.pid}/ns/net'):
            self.master = master = pysoem.Master()
            master.open(MASTER_END)
        self._stack.callback(master.close)

        self._braked = [j in values['braked_joints'] for j in JOINTS]
        self._stop_all_on_fault = bool(values['fault.stop_all_on_fault'])
        self._max_torque = [float(values[f'{j}.max_torque']) for j in JOINTS]
        self._goal = [Goal.DISABLED] * n
        self._word = [0] * n            # controlword written last (without the counter)
        self._target = [0.0] * n        # target torque written last, per mille
        self._counter = [0] * n
        self._seen_state = [State.NOT_READY_TO_SWITCH_ON] * n
        self._seen_word = [0] * n
        self._seen_mode = [0] * n
        self._seen_error = [0] * n
        self._al_state = ['OP'] * n
        self._al_code = [0] * n
        self._on_bus = [True] * n
        self._wkc = [0] * n
        self._stop_cause = [''] * n
        # The input image: position, velocity, torque actual, sensor counts per drive.
        self._inputs_counts = [[0.0] * 4 for _ in range(n)]
        self._lost = 0
        self._exchange_seconds = 0.0
        self._missed = [0] * n
        self._clamped = [0] * n
        self._rejected = [0] * n
        self._watchdog_trips = [0] * n
        self._command_timeouts = [0] * n
        self._version = 0
        self._signature: tuple = ()
        self._bring_up()
        if values['auto_enable']:
            self.enable()

    # -- bring-up ----------------------------------------------------------------------------

    def _bring_up(self) -> None:
        master = self.master
        found = master.config_init()
        if found != self.n:
            raise WireError(f'wire: config_init found {found} slaves, expected {self.n}')
        device = read_esi(esi_path())
        vendor, product, revision = device.vendor_id, device.product_code, device.revision
        for slave in master.slaves:
            if (slave.man, slave.id, slave.rev) != (vendor, product, revision):
                raise WireError(f'wire: slave {slave.name!r} is 0x{slave.man:08X}/0x{slave.id:08X}'
                                f'/0x{slave.rev:08X}, expected the ESI\'s 0x{vendor:08X}/'
                                f'0x{product:08X}/0x{revision:08X}')
            slave.sdo_write(COMMAND_COUNTER_OBJECT, 0, bytes([1]))
        master.config_map()
        for slave in master.slaves:
            if (len(slave.output), len(slave.input)) != (RXPDO.size, TXPDO.size):
                raise WireError(f'wire: {slave.name!r} maps {len(slave.output)} output and '
                                f'{len(slave.input)} input bytes, expected {RXPDO.size} and '
                                f'{TXPDO.size}')
        self._request(pysoem.SAFEOP_STATE)
        # In SAFE-OP a frame reads the drives' inputs and moves nothing: state 0.
        master.send_processdata()
        if master.receive_processdata(timeout=pysoem.settings.timeouts.ret) <= 0:
            raise WireError('wire: no process data returned in SAFE-OP')
        self._read_inputs(range(self.n))
        self._request(pysoem.OP_STATE)
        self._expected_wkc = master.expected_wkc
        self._state = self._compose_state()

    def _request(self, state: int) -> None:
        master = self.master
        master.state = state
        master.write_state()
        if master.state_check(state, _STATE_TIMEOUT_US) != state:
            master.read_state()
            stuck = [f'{s.name} in 0x{s.state:02X} (AL status 0x{s.al_status:04X})'
                     for s in master.slaves if s.state != state]
            raise WireError(f'wire: slaves did not reach state 0x{state:02X}: '
                            + ', '.join(stuck))

    # -- device control ----------------------------------------------------------------------

    def enable(self) -> tuple[bool, str]:
        """Bring every drive to Operation enabled (refused while one is faulted or its slave is
        not in OP)."""
        blocked = [f'{name} in {s.value}' for name, s in zip(self.joint_names, self._seen_state)
                   if s in _FAULTED]
        blocked += [f'{name} in {al} (AL status 0x{code:04X})' for name, al, code in zip(
            self.joint_names, self._al_state, self._al_code) if al != 'OP']
        if blocked:
            return enable_reply(blocked, self.n, False)
        self._goal = [Goal.ENABLED] * self.n
        self._stop_cause = [''] * self.n
        return enable_reply([], self.n, all(s is State.OPERATION_ENABLED
                                            for s in self._seen_state))

    def disable(self) -> tuple[bool, str]:
        """Disable voltage on every drive (brakes close)."""
        self._goal = [Goal.RESET if g is Goal.RESET else Goal.DISABLED for g in self._goal]
        self._stop_cause = [''] * self.n
        return disable_reply(self.n)

    def reset_faults(self) -> tuple[bool, str]:
        """Fault reset of the faulted drives on the bus, and OP with acknowledge for the slaves
        whose AL status shows an error."""
        unreachable = [name for name, on in zip(self.joint_names, self._on_bus) if not on]
        resetting = [i for i, s in enumerate(self._seen_state) if s in _FAULTED
                     and self._on_bus[i]]
        for i in resetting:
            self._goal[i] = Goal.RESET
        acknowledging = [i for i, al in enumerate(self._al_state)
                         if al != 'OP' and self._on_bus[i]]
        for i in acknowledging:
            slave = self.master.slaves[i]
            slave.state = pysoem.OP_STATE | pysoem.STATE_ACK
            slave.write_state()
            if slave.state_check(pysoem.OP_STATE, _STATE_TIMEOUT_US) == pysoem.OP_STATE:
                self._al_state[i], self._al_code[i] = 'OP', 0
        return reset_reply(unreachable, [self.joint_names[i] for i in
                                         sorted(set(resetting) | set(acknowledging))])

    def commanded_joints(self) -> np.ndarray:
        """bool (n,): joints whose command the lock-step waits for (Operation enabled in CST as
        the master last read them, not braked)."""
        return np.array([s is State.OPERATION_ENABLED and m == MODE_CST and not b
                         for s, m, b in zip(self._seen_state, self._seen_mode, self._braked)])

    # -- the cycle ---------------------------------------------------------------------------

    def state(self) -> HardwareState:
        return self._state

    def step(self, command: ArrayLike, received: ArrayLike) -> None:
        """One cycle: the outputs of every drive (controlword towards the master's goal, the
        target of a received command, a fresh one with the command counter moved), one LRW, the
        inputs read back (the segment's plant advanced one cycle on it)."""
        commands = np.asarray(command, dtype=float).tolist()
        fresh = np.asarray(received, dtype=bool).tolist()
        if len(commands) != self.n or len(fresh) != self.n:
            raise ValueError(f'step: command and received must have shape ({self.n},)')
        culprit = -1
        enabled = [s is State.OPERATION_ENABLED for s in self._seen_state]
        new = [False] * self.n
        for i, slave in enumerate(self.master.slaves):
            if self._braked[i]:
                commands[i], fresh[i] = 0.0, True
            seen = self._seen_state[i]
            if self._goal[i] is Goal.ENABLED and seen is State.OPERATION_ENABLED:
                word = 0x0F
            else:
                word, self._goal[i] = next_controlword(self._goal[i], seen, self._word[i])
            self._word[i] = word
            x = commands[i]
            if fresh[i] and math.isfinite(x):
                self._target[i], clamped = encode_target(x, self.scaling.torque_fields[i],
                                                         self._max_torque[i])
                self._clamped[i] += clamped
                self._counter[i] = (self._counter[i] + 1) & 0x3
            elif fresh[i]:
                # Not sendable: the master disables the drive (brake closes) and stops the rest.
                self._rejected[i] += 1
                self._target[i] = 0.0
                self._goal[i] = Goal.DISABLED
                self._stop_cause[i] = FAULT_CAUSES[FAULT_NON_FINITE_TARGET]
                culprit = i if culprit < 0 else culprit
            elif seen is not State.OPERATION_ENABLED:
                self._target[i] = 0.0
            new[i] = fresh[i] and math.isfinite(x)
            slave.output = RXPDO.pack(word | self._counter[i] << COMMAND_COUNTER_SHIFT,
                                      MODE_CST, int(self._target[i]))
        sent = time.perf_counter()
        self.master.send_processdata()
        # Lock-step: the slaves take as long as they take (deterministic); after they are
        # done, a frame not back within the timeout was lost. Real time: the timeout is all.
        done = self.plant.wait(self.cycle + 1, self._slaves, _CYCLE_TIMEOUT if self._lockstep
                               else self._frame_timeout_us * 1e-6)
        if not done and self._lockstep:
            raise WireError(f'wire: the slaves did not finish cycle {self.cycle} within '
                            f'{_CYCLE_TIMEOUT:g} s')
        # Done: the frame is back unless lost. In real time, late is lost: only SOEM's clean-up.
        wkc = self.master.receive_processdata(timeout=self._frame_timeout_us if done else 1)
        self._exchange_seconds += time.perf_counter() - sent
        self.cycle += 1
        delivered = wkc > 0
        self._missed = [m + (e and not (delivered and c)) for m, e, c in
                        zip(self._missed, enabled, new)]
        if wkc == self._expected_wkc:
            self._wkc = [WKC_PER_DRIVE] * self.n
            culprit = self._read_inputs(range(self.n), culprit)
        elif wkc <= 0:
            self._lost += 1
            self._wkc = [0] * self.n
        else:
            culprit = self._read_partial(culprit)
        if culprit >= 0 and self._stop_all_on_fault and Goal.ENABLED in self._goal:
            eligible = [s not in _FAULTED and al == 'OP'
                        for s, al in zip(self._seen_state, self._al_state)]
            for i in stop_all(self._goal, eligible):
                self._stop_cause[i] = f'quick stop: {self.joint_names[culprit]} faulted'
        self._state = self._compose_state()

    def _read_partial(self, culprit: int) -> int:
        """A working counter below the expected: which slaves answered, in which AL state."""
        master = self.master
        master.read_state()
        answering = []
        for i, slave in enumerate(master.slaves):
            if slave.state == pysoem.NONE_STATE:
                self._on_bus[i] = False
                self._wkc[i] = 0
                self._al_state[i] = 'off the bus'
                culprit = i if culprit < 0 else culprit
                continue
            answering.append(i)
            operational = slave.state & 0x0F == pysoem.OP_STATE  # OP, error flag or not
            self._wkc[i] = WKC_PER_DRIVE if operational else WKC_READ_ONLY
            if not operational and self._al_state[i] == 'OP':
                self._al_state[i] = 'SAFE-OP + ERR' if slave.state & pysoem.STATE_ERROR \
                    else f'0x{slave.state:02X}'
                self._al_code[i] = slave.al_status
                if slave.al_status == AL_STATUS_SM_WATCHDOG:
                    self._watchdog_trips[i] += 1
                self._goal[i] = Goal.DISABLED
                culprit = i if culprit < 0 else culprit
        return self._read_inputs(answering, culprit)

    def _read_inputs(self, drives: range | list[int], culprit: int = -1) -> int:
        """Decode the TxPDOs of ``drives``; returns the first drive seen faulted (or culprit)."""
        for i in drives:
            slave = self.master.slaves[i]
            word, mode, position, velocity, torque, sensor, error = TXPDO.unpack(slave.input)
            state = state_from_statusword(word)
            if state in _FAULTED and self._seen_state[i] not in _FAULTED:
                if error == FAULT_COMMAND_TIMEOUT:
                    self._command_timeouts[i] += 1
                culprit = i if culprit < 0 else culprit
            self._seen_state[i], self._seen_word[i] = state, word
            self._seen_mode[i], self._seen_error[i] = mode, error
            self._inputs_counts[i] = [float(position), float(velocity), float(torque),
                                      float(sensor)]
        return culprit

    def _compose_state(self) -> HardwareState:
        """The master's input image decoded, with the plant's link encoders, F/T sensor and
        ground truth of the same cycle."""
        q, dq, wrench, tool, friction, contact = self.plant.read()
        counts = list(zip(*self._inputs_counts))
        scaling = self.scaling
        return HardwareState(
            self.cycle * self.cycle_time, q, dq,
            np.array(scaling.counts_to_sensor_torque(counts[3])),
            np.array(scaling.counts_to_angle(counts[0])),
            np.array(scaling.counts_to_angle(counts[1])),
            np.array(scaling.counts_to_torque(counts[2])), wrench, tool, friction, contact)

    def _stop_slaves(self) -> None:
        """SIGINT (the slaves' process prints its counters and exits), then SIGKILL."""
        if self._slaves.poll() is None:
            self._slaves.send_signal(signal.SIGINT)
            try:
                self._slaves.wait(_STOP_TIMEOUT)
            except subprocess.TimeoutExpired:
                self._slaves.kill()
                self._slaves.wait()

    def bus_statistics(self) -> dict[str, object]:
        """The wire's figures: the master's cycle frames, lost frames and mean exchange time
        (send to receive, the slaves' processing included), the slaves' frames served and their
        processing time per cycle frame (datagrams, drives and plant step) and the drives' and
        plant's share of it."""
        slaves = self.plant.counters
        cycle_frames = max(slaves['cycle_frames'], 1.0)
        return {'bus': 'wire', 'wire_cycles': self.cycle, 'wire_lost_frames': self._lost,
                'wire_exchange_us': 1e6 * self._exchange_seconds / max(self.cycle, 1),
                'wire_slave_frames': int(slaves['frames']),
                'wire_slave_cycle_frames': int(slaves['cycle_frames']),
                'wire_slave_us_per_cycle_frame':
                    1e6 * slaves['cycle_process_seconds'] / cycle_frames,
                'wire_slave_plant_us_per_cycle_frame': 1e6 * slaves['plant_seconds'] / cycle_frames,
                'wire_slave_max_us': 1e6 * slaves['max_process_seconds']}

    # -- diagnostics -------------------------------------------------------------------------

    def diagnostics(self) -> list[dict]:
        """Per drive, what the master knows (the keys of ArmHardware.diagnostics)."""
        out = []
        for i, name in enumerate(self.joint_names):
            state, error, al = self._seen_state[i], self._seen_error[i], self._al_state[i]
            cause = FAULT_CAUSES.get(error, f'error code 0x{error:04X}') \
                if state in _FAULTED and error else ''
            watchdog = 'sync manager watchdog' if self._al_code[i] == AL_STATUS_SM_WATCHDOG \
                else (f'AL status 0x{self._al_code[i]:04X}' if al != 'OP' else '')
            out.append({
                'name': name,
                'state': state.value,
                'statusword': self._seen_word[i],
                'mode_of_operation': self._seen_mode[i],
                'fault_code': error if state in _FAULTED else 0,
                'fault_cause': cause,
                'cause': cause or watchdog or self._stop_cause[i],
                'al_state': al,
                'al_status_code': self._al_code[i],
                'on_bus': self._on_bus[i],
                'brake_engaged': state is not State.OPERATION_ENABLED,
                'working_counter': self._wkc[i],
                'lost_frames': self._lost,
                'missed_commands': self._missed[i],
                'clamped_commands': self._clamped[i],
                'rejected_commands': self._rejected[i],
                'watchdog_trips': self._watchdog_trips[i],
                'command_timeouts': self._command_timeouts[i],
                'fault': cause or watchdog,
                'braked': self._braked[i],
            })
        return out

    @property
    def diagnostics_version(self) -> int:
        """Grows by one whenever what :meth:`diagnostics` returns changed."""
        signature = (tuple(self._seen_state), tuple(self._seen_word), tuple(self._seen_error),
                     tuple(self._al_state), tuple(self._al_code), tuple(self._on_bus),
                     tuple(self._wkc), self._lost, tuple(self._missed), tuple(self._clamped),
                     tuple(self._rejected), tuple(self._stop_cause))
        if signature != self._signature:
            self._signature = signature
            self._version += 1
        return self._version

    def close(self) -> None:
        """Stop the segment, close the master, remove the namespace."""
        self._stack.close()

