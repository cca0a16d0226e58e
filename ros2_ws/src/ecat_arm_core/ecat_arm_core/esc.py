"""EtherCAT slave controllers (ESCs) and the line segment they form, as a master sees them.

Modelled after ETG.1000.4 (data link layer: frames, datagrams, addressing, working counter,
the ESC register map, FMMUs, SyncManagers, distributed clocks) and ETG.1000.6 (application
layer: the AL state machine and its status codes, the mailbox, the SII EEPROM interface).
The behaviour is what SOEM (``ecx_config_init``, ``ecx_config_map_group``, ``ecx_configdc``,
the mailbox and EEPROM routines) relies on; register addresses are ETG.1000.4's.

:class:`Esc` is one slave: 8 KiB of memory (registers 0x0000-0x0FFF, process RAM
0x1000-0x1FFF), the SII EEPROM (built by ``sii.py``), the AL state machine, the mailbox
(SM0 master -> slave, SM1 slave -> master, with the repeat request/acknowledge toggle), CoE
handed to ``coe.py``, the process data watchdog of the SyncManagers and enough of the
distributed clock for ``ecx_configdc``. What runs behind the PDI (a :class:`SlaveApplication`)
takes its outputs with :meth:`Esc.outputs` and gives its inputs with :meth:`Esc.set_inputs`.

:class:`Segment` is a line of ESCs, position 0 next to the master, that processes one
EtherCAT frame at a time (:meth:`Segment.process`). The emulation choices a master can see:

- A frame with a logical datagram that writes (LWR/LRW) is a *cycle frame*. Its logical
  writes are applied first, then ``on_cycle(now)`` runs once (the SYNC0 event of the
  emulated segment: the applications latch their outputs, step, and set new inputs), then
  its logical reads are done, so the frame returns the inputs of this very cycle. Other
  datagrams of the frame are processed in frame order in the write pass. This keeps
  lock-step runs deterministic.
- ``lose_frame()`` (asked once per cycle frame) loses a cycle frame: nothing of it is
  applied, ``on_cycle`` still runs (SYNC0 still fires), and :meth:`Segment.process` returns
  None, as no frame comes back. An ESC it marks dropped is out of that frame already.
- A dropped ESC (``esc.dropped = True``) is bypassed: the frame passes it untouched, no
  access, no working counter, no auto-increment (as if a bypass switch took it out of the
  line; the line stays closed). Its SM watchdog still runs on the segment's clock, so its
  outputs fall to the safe state as those of a slave that no longer hears the master.
- The working counter of a logical datagram is counted per ESC, as an ESC does: +1 if any
  of its FMMUs read, +2 if any wrote. (SOEM expects one per FMMU, the same for the one
  output and one input FMMU per slave that SOEM programs here.)
- Time comes from the caller (``now`` in seconds, the segment's clock). Each hop (ESC and
  cable) delays the frame by :data:`HOP_NS` each way, which the DC port receive times show,
  so ``ecx_configdc`` measures propagation delays of HOP_NS per slave.
- :meth:`Segment.process` raises :class:`MalformedFrame` (a ValueError) if the frame is not
  well formed, before anything of it is applied; errors of the application's cycle
  (``on_cycle``, ``lose_frame``) propagate unchanged, so a server can drop bad frames without
  hiding its own faults.
- The output SM takes logical writes only in OP (:attr:`Esc.operational`, the AL state
  alone): below OP (and so after a watchdog trip, which goes to SAFE-OP) a slave's outputs are
  not written and count nothing, so a cycle frame gives it working counter 1 (its inputs
  read), as the master expects of a slave in SAFE-OP. Its watchdog starts when it enters OP.
- The AL state machine behaves as the Beckhoff SSC's: a refused request sets the error
  indication and leaves the state as it was (in OP the outputs stay live); BOOT is refused with
  0x0013 from INIT and is an invalid state change (0x0011) from any other state. While the
  error indication is set, a request with acknowledge clears it and is then served; a request
  for INIT without acknowledge is served too (it goes to INIT, clearing the error), any other
  request without acknowledge is ignored.
- A master's SyncManager settings cannot upset the ESC: an SM whose area is not inside the
  process RAM (starts below 0x1000 or runs past 0x1FFF), or a mailbox SM shorter than 16 bytes
  (the 6-byte mailbox header and the shortest SDO), works as if it were not enabled (its
  registers read back as written), so the state that needs it is refused with its AL status
  code. The part of an FMMU's physical range past the memory (0x1FFF) is ignored.
- The SM watchdog time is the constructor's ``watchdog_time`` exactly (0 to 10 s, 0: off) until
  the master writes the watchdog divider (0x0400) or the SM watchdog time (0x0420); from then on
  it is (divider + 2) x 40 ns x SM watchdog time, as an ESC counts it. At power-on the two
  registers show the closest representation of ``watchdog_time``: the reset divider 2498
  (100 us units) if it fits in 16 bits of those, else the smallest divider that makes it fit
  (a time above 0 shows at least 1 unit, never "off").
- FMMUs are byte oriented (ESC feature register 0x0008 bit 0 set): their start/stop bits are
  ignored.
"""
from __future__ import annotations

import math
import struct
from collections import deque
from collections.abc import Callable, Sequence
from enum import IntEnum
from typing import Final, Protocol

from ecat_arm_core.coe import CoeServer, ObjectDictionary
from ecat_arm_core.sii import WORD_ALIAS, parse_sii


class AlState(IntEnum):
    """AL states (ETG.1000.6 Table 99)."""
    INIT = 1
    PRE_OP = 2
    BOOT = 3
    SAFE_OP = 4
    OP = 8


#: AL status codes (ETG.1000.6 Table 11).
AL_OK: Final = 0x0000
AL_INVALID_STATE_CHANGE: Final = 0x0011
AL_UNKNOWN_STATE: Final = 0x0012
AL_BOOTSTRAP_NOT_SUPPORTED: Final = 0x0013
AL_INVALID_MAILBOX_CONFIG: Final = 0x0016
AL_SM_WATCHDOG: Final = 0x001B
AL_INVALID_OUTPUT_CONFIG: Final = 0x001D
AL_INVALID_INPUT_CONFIG: Final = 0x001E

#: Datagram commands (ETG.1000.4 Table 16).
NOP, APRD, APWR, APRW, FPRD, FPWR, FPRW, BRD, BWR, BRW, LRD, LWR, LRW, ARMW, FRMW = range(15)

#: Delay of one hop (ESC through-delay and cable), each way, in ns.
HOP_NS: Final = 500

# Register addresses (ETG.1000.4 Table 31 onwards).
_REG_STATION: Final = 0x0010
_REG_ALIAS: Final = 0x0012
_REG_DL_CONTROL_ALIAS: Final = 0x0103
_REG_DL_STATUS: Final = 0x0110
_REG_AL_CONTROL: Final = 0x0120
_REG_AL_STATUS: Final = 0x0130
_REG_AL_CODE: Final = 0x0134
_REG_ERROR_COUNTERS: Final = (0x0300, 0x0314)
_REG_WD_DIVIDER: Final = 0x0400
_REG_WD_PDI: Final = 0x0410
_REG_WD_SM: Final = 0x0420
_REG_WD_STATUS: Final = 0x0440
_REG_WD_COUNTERS: Final = (0x0442, 0x0444)
_REG_EEPROM: Final = (0x0500, 0x0510)
_REG_EEP_CONTROL: Final = 0x0502
_REG_EEP_ADDRESS: Final = 0x0504
_REG_EEP_DATA: Final = 0x0508
_REG_FMMU: Final = (0x0600, 0x0700)
_REG_SM: Final = (0x0800, 0x0880)
_REG_DC_RECEIVE: Final = 0x0900
_REG_DC_SYSTEM_TIME: Final = 0x0910
_REG_DC_RECEIVE_PU: Final = 0x0918
_REG_DC_OFFSET: Final = 0x0920
_REG_DC_DELAY: Final = 0x0928
_REG_DC_DIFF: Final = 0x092C
_REG_SYNC_PULSE: Final = 0x0982
_MEMORY: Final = 0x2000
_RAM: Final = 0x1000

# Watchdog clock: 40 ns steps (25 MHz), (divider + 2) steps per unit; the reset divider makes
# 100 us units. Constructor times up to 10 s (the project's watchdog_timeout range).
_WD_STEP_NS: Final = 40
_WD_RESET_DIVIDER: Final = 2498
_WD_MAX_TIME: Final = 10.0

# EEPROM control/status (0x0502): 8-byte reads, command field, error bits.
_EEP_READ64: Final = 0x0040
_EEP_COMMAND: Final = 0x0700
_EEP_ERROR_COMMAND: Final = 0x2000
_EEP_ERRORS: Final = 0x7800

# SyncManager control byte: mode (bits 0-1, 2 = mailbox), direction (bits 2-3, 1 = written
# by the master), watchdog trigger (bit 6); status byte bit 3: mailbox full.
_SM_MAILBOX: Final = 0x02
_SM_WATCHDOG: Final = 0x40
_SM_FULL: Final = 0x08
_SM_REPEAT: Final = 0x02

_MBX_COE: Final = 0x03
_MBX_ERROR: Final = 0x00
# Mailbox error details (ETG.1000.6 Table 30).
_MBXERR_UNSUPPORTED_PROTOCOL: Final = 0x0002
_MBXERR_INVALID_SIZE: Final = 0x0008
# The shortest usable mailbox SM: the mailbox header and an SDO (CoE header, command, index,
# subindex, 4 data bytes).
_MIN_MAILBOX: Final = 6 + 10


class MalformedFrame(ValueError):
    """The frame is not a well-formed EtherCAT frame (nothing of it was applied)."""


def _writable_mask() -> bytes:
    """Which register bits the master may write (the others read back as the ESC set them)."""
    mask = bytearray(0x1000)

    def rw(start: int, end: int, bits: int = 0xFF) -> None:
        mask[start:end] = bytes([bits]) * (end - start)

    rw(0x0010, 0x0012)            # configured station address
    rw(0x0100, 0x0104)            # DL control
    rw(0x0120, 0x0122)            # AL control
    rw(0x0200, 0x0202)            # ECAT event mask
    rw(*_REG_ERROR_COUNTERS)      # error counters (a write clears them)
    rw(0x0400, 0x0402)            # watchdog divider
    rw(0x0410, 0x0412)            # PDI watchdog time
    rw(0x0420, 0x0422)            # process data watchdog time
    rw(*_REG_WD_COUNTERS)         # watchdog counters (a write clears them)
    rw(0x0500, 0x0501, 0x03)      # EEPROM configuration: PDI offered / force ECAT
    rw(0x0502, 0x0503, 0x01)      # EEPROM write enable
    rw(0x0503, 0x0504, 0x07)      # EEPROM command
    rw(0x0504, 0x0510)            # EEPROM address and data
    rw(*_REG_FMMU)
    for sm in range(_REG_SM[0], _REG_SM[1], 8):
        rw(sm, sm + 5)            # start, length, control
        rw(sm + 6, sm + 7, 0xC3)  # activate: enable, repeat request, latch events
    rw(0x0920, 0x092C)            # system time offset and delay
    rw(0x0930, 0x0932)            # speed counter start
    rw(0x0934, 0x0936)            # system time difference filter depth
    rw(0x0980, 0x0982)            # cyclic unit control, SYNC activation
    rw(0x0990, 0x0998)            # start time of cyclic operation
    rw(0x09A0, 0x09A8)            # SYNC0 / SYNC1 cycle times
    rw(0x09A8, 0x09AA)            # latch control
    rw(0x0F80, 0x1000)            # user RAM
    return bytes(mask)


_WRITABLE: Final = _writable_mask()


def _watchdog_registers(time: float) -> tuple[int, int]:
    """(divider, SM watchdog time) that show ``time`` s best (see the module docstring)."""
    units = round(time / ((_WD_RESET_DIVIDER + 2) * _WD_STEP_NS * 1e-9))
    divider = _WD_RESET_DIVIDER
    if units > 0xFFFF:
        divider = math.ceil(time * 1e9 / (_WD_STEP_NS * 0xFFFF)) - 2
        units = round(time * 1e9 / ((divider + 2) * _WD_STEP_NS))
    return divider, max(units, 1) if time > 0 else 0


class SlaveApplication(Protocol):
    """What runs behind one ESC's process data interface."""
    dictionary: ObjectDictionary
    output_size: int
    input_size: int

    def al_transition(self, current: AlState, requested: AlState) -> int:
        """0 to accept the transition, else the AL status code that refuses it."""
        ...


class Esc:
    """One slave's ESC with its SII and the application behind it.

    ``watchdog_time`` (s, 0 to 10) is the process data watchdog's time until the master
    writes its registers (see the module docstring); 0 disables it.
    """

    def __init__(self, sii: bytes, application: SlaveApplication, *,
                 watchdog_time: float = 0.1) -> None:
        self.info = parse_sii(sii)
        self._sii = bytes(sii)
        self.application = application
        if not 0 <= watchdog_time <= _WD_MAX_TIME:
            raise ValueError(f'watchdog time {watchdog_time} s is outside 0..{_WD_MAX_TIME:g} s')
        sms = self.info.sms
        try:
            self._sii_mailbox = (sms[0], sms[1])
            self._sii_out = next(sm for sm in sms if sm.type == 3)
            self._sii_in = next(sm for sm in sms if sm.type == 4)
        except (IndexError, StopIteration):
            raise ValueError('the SII needs SM0/SM1 mailboxes and an output and an input SM') \
                from None
        if min(sms[0].size, sms[1].size) < _MIN_MAILBOX:
            raise ValueError(f'the SII mailboxes of {sms[0].size}/{sms[1].size} bytes are too '
                             f'small (at least {_MIN_MAILBOX})')
        self.coe = CoeServer(application.dictionary, sms[1].size)
        self.mem = bytearray(_MEMORY)
        self._view = memoryview(self.mem)
        #: Bypassed: takes no part in frames (see the module docstring).
        self.dropped = False
        #: True once a frame wrote the output SM; the segment clears it at every cycle frame.
        self.outputs_written = False
        #: Watchdog trips: count, time of the last trip and the interval it measured (s).
        self.watchdog_trips = 0
        self.last_watchdog_trip: float | None = None
        self.last_watchdog_interval: float | None = None
        self.state = AlState.INIT
        self.error = False
        self.status_code = AL_OK
        self._position = 0
        self._last_in_line = True
        self._now = 0.0
        self._frame_ns = 0
        self._return_ns = 0
        self._last_output_write: float | None = None
        self._watchdog_s = float(watchdog_time)
        self._mailbox_in_full = False
        self._mailbox_queue: deque[bytes] = deque()
        self._mailbox_last = b''
        self._mailbox_counter = 0
        self._sm: list[tuple[int, int, int, bool]] = [(0, 0, 0, False)] * 8
        self._fmmu_read: list[tuple[int, int, int, bool]] = []
        self._fmmu_write: list[tuple[int, int, int, bool, bool | None]] = []
        self._power_on()

    # -- power-on and registers ---------------------------------------------------------

    def _power_on(self) -> None:
        words = self.info.words
        struct.pack_into('<BBHBBBBH', self.mem, 0x0000,
                         0x04,   # type: an EtherCAT IP core
                         0x01, 0x0001,  # revision, build
                         8, 8,   # FMMUs, SyncManagers
                         4,      # process RAM in KiB
                         0x0F,   # ports 0 and 1: MII; 2 and 3: not implemented
                         0x000D)  # byte-oriented FMMUs, DC, 64-bit DC
        struct.pack_into('<H', self.mem, _REG_ALIAS, words[WORD_ALIAS])
        self._load_pdi_configuration()
        struct.pack_into('<H', self.mem, _REG_SYNC_PULSE, words[2])
        divider, units = _watchdog_registers(self._watchdog_s)
        struct.pack_into('<HHH', self.mem, _REG_WD_DIVIDER, divider, 0, 0)
        struct.pack_into('<H', self.mem, _REG_WD_PDI, 1000)
        struct.pack_into('<H', self.mem, _REG_WD_SM, units)
        struct.pack_into('<H', self.mem, _REG_EEP_CONTROL, _EEP_READ64)
        struct.pack_into('<HxxH', self.mem, 0x0930, 0x1000, 0x0C00)
        self._set_al(AlState.INIT, False, AL_OK)
        self._update_dl_status()

    def _load_pdi_configuration(self) -> None:
        # SII words 0, 1, 3: PDI control/ESC configuration, PDI configuration, extended PDI
        # configuration (the alias is loaded at power-on only).
        words = self.info.words
        struct.pack_into('<H', self.mem, 0x0140, words[0])
        struct.pack_into('<HH', self.mem, 0x0150, words[1], words[3])

    def _update_dl_status(self) -> None:
        # PDI operational, PDI watchdog fine; port 0 link and communication; port 1 the same
        # unless this is the end of the line (loop closed there); ports 2/3 closed.
        status = 0x0003 | 0x0010 | 0x0200 | 0x5000
        status |= 0x0400 if self._last_in_line else 0x0020 | 0x0800
        struct.pack_into('<H', self.mem, _REG_DL_STATUS, status)

    def _u16(self, address: int) -> int:
        return self.mem[address] | self.mem[address + 1] << 8

    @property
    def station_address(self) -> int:
        return self._u16(_REG_STATION)

    @property
    def alias(self) -> int:
        return self._u16(_REG_ALIAS)

    @property
    def identity(self) -> tuple[int, int, int]:
        """(vendor id, product code, revision) from the SII."""
        return self.info.vendor_id, self.info.product_code, self.info.revision

    @property
    def operational(self) -> bool:
        """In OP (with or without the error indication of a refused request): the outputs are
        live."""
        return self.state is AlState.OP

    def _addressed(self, address: int) -> bool:
        if self._u16(_REG_STATION) == address:
            return True
        return bool(self.mem[_REG_DL_CONTROL_ALIAS] & 0x01) and self._u16(_REG_ALIAS) == address

    # -- AL state machine ---------------------------------------------------------------

    def _set_al(self, state: AlState, error: bool, code: int) -> None:
        self.state, self.error, self.status_code = state, error, code
        struct.pack_into('<HHH', self.mem, _REG_AL_STATUS, state | (0x10 if error else 0), 0,
                         code)

    def _al_control(self) -> None:
        control = self._u16(_REG_AL_CONTROL)
        requested, acknowledge = control & 0x0F, bool(control & 0x10)
        if self.error:
            if not acknowledge and requested != AlState.INIT:
                return  # only INIT goes without acknowledge while the error is set (as the SSC)
            self._set_al(self.state, False, AL_OK)
        if requested == self.state:
            return
        try:
            target = AlState(requested)
        except ValueError:
            self._set_al(self.state, True, AL_UNKNOWN_STATE)
            return
        code = self._transition_check(target)
        if code:
            self._set_al(self.state, True, code)
            return
        if target < self.state:
            # Going down is always allowed: the application is told, it cannot refuse.
            self.application.al_transition(self.state, target)
        else:
            code = self.application.al_transition(self.state, target)
            if code:
                self._set_al(self.state, True, code)
                return
        if target is AlState.OP:
            self._last_output_write = self._now  # the output SM opens: its watchdog starts
        self._set_al(target, False, AL_OK)

    def _transition_check(self, target: AlState) -> int:
        if target is AlState.BOOT:
            # BOOT is entered from INIT only (the ETG.1000.6 state machine); not offered here.
            return AL_BOOTSTRAP_NOT_SUPPORTED if self.state is AlState.INIT \
                else AL_INVALID_STATE_CHANGE
        if target < self.state:
            return AL_OK
        upward = {(AlState.INIT, AlState.PRE_OP), (AlState.PRE_OP, AlState.SAFE_OP),
                  (AlState.SAFE_OP, AlState.OP)}
        if (self.state, target) not in upward:
            return AL_INVALID_STATE_CHANGE
        if target is AlState.PRE_OP:
            for n, expected in enumerate(self._sii_mailbox):
                start, length, control, enabled = self._sm[n]
                if (not enabled or start != expected.start or length != expected.size
                        or control & 0x0F != expected.control & 0x0F):
                    return AL_INVALID_MAILBOX_CONFIG
        elif target is AlState.SAFE_OP:
            for expected, size, code in (
                    (self._sii_out, self.application.output_size, AL_INVALID_OUTPUT_CONFIG),
                    (self._sii_in, self.application.input_size, AL_INVALID_INPUT_CONFIG)):
                n = self.info.sms.index(expected)
                start, length, control, enabled = self._sm[n]
                if (not enabled or start != expected.start or length != size
                        or control & 0x0F != expected.control & 0x0F):
                    return code
        return AL_OK

    # -- process data and watchdog ------------------------------------------------------

    def outputs(self) -> bytes:
        """The output SM's bytes as last written; zeros unless in OP."""
        size = self.application.output_size
        if self.operational:
            start = self._sii_out.start
            return bytes(self.mem[start:start + size])
        return bytes(size)

    def set_inputs(self, data: bytes) -> None:
        """The application's inputs, read by the master through the input SM."""
        if len(data) != self.application.input_size:
            raise ValueError(f'inputs of {len(data)} bytes for an input SM of '
                             f'{self.application.input_size}')
        start = self._sii_in.start
        self.mem[start:start + len(data)] = data

    def _update_watchdog_time(self) -> None:
        # The master set the watchdog: from now on its registers rule, as in an ESC.
        divider = self._u16(_REG_WD_DIVIDER)
        self._watchdog_s = self._u16(_REG_WD_SM) * (divider + 2) * _WD_STEP_NS / 1e9

    def _watchdog_armed(self) -> bool:
        return any(enabled and control & _SM_WATCHDOG for _, _, control, enabled in self._sm)

    def _output_written(self, watchdog: bool) -> None:
        self.outputs_written = True
        if watchdog:
            self._last_output_write = self._now
            self.mem[_REG_WD_STATUS] |= 0x01

    def check_watchdog(self, now: float, tolerance: float = 0.0) -> bool:
        """Trip the process data watchdog if it expired at ``now``; True if it tripped.

        It runs from the last write of a watchdog-triggering SM and trips in OP only (also with
        the error indication of a refused request: the outputs are still live): the slave
        falls to SAFE-OP with the error indication and AL status code 0x001B, and its outputs
        read as zeros.
        """
        if self.state is not AlState.OP or self._watchdog_s <= 0:
            return False
        if not self._watchdog_armed():
            return False
        last = self._last_output_write
        if last is not None and now - last < self._watchdog_s - tolerance:
            return False
        self.watchdog_trips += 1
        self.last_watchdog_trip = now
        self.last_watchdog_interval = None if last is None else now - last
        self.mem[_REG_WD_STATUS] &= 0xFE
        self.mem[_REG_WD_COUNTERS[0]] = min(self.mem[_REG_WD_COUNTERS[0]] + 1, 0xFF)
        self.application.al_transition(self.state, AlState.SAFE_OP)
        self._set_al(AlState.SAFE_OP, True, AL_SM_WATCHDOG)
        return True

    # -- physical access ----------------------------------------------------------------

    def read(self, address: int, length: int) -> bytes | None:
        """What a physical read by the master returns; None if the ESC refuses it."""
        end = address + length
        if end > _MEMORY:
            return None
        if address < 0x0920 and end > _REG_DC_SYSTEM_TIME:
            self._latch_system_time()
        if end > _RAM:
            for n, (start, size, control, enabled) in enumerate(self._sm):
                if not enabled or control & 0x03 != _SM_MAILBOX:
                    continue
                if address < start + size and end > start:
                    # Only a full slave -> master mailbox can be read; reading its last byte
                    # empties it.
                    if control & 0x0C or not self._mailbox_in_full:
                        return None
                    data = bytes(self.mem[address:end])
                    if end >= start + size:
                        self._mailbox_emptied(n)
                    return data
        return bytes(self.mem[address:end])

    def write(self, address: int, data: bytes | memoryview) -> bool:
        """Apply a physical write by the master; False if the ESC refuses it."""
        end = address + len(data)
        if end > _MEMORY:
            return False
        if end > _RAM:
            mailbox = None
            for start, size, control, enabled in self._sm:
                if not enabled or not address < start + size or not end > start:
                    continue
                if control & 0x03 == _SM_MAILBOX:
                    # Only the master -> slave mailbox can be written (it is always empty
                    # again once written: its message is handled at once).
                    if not control & 0x04:
                        return False
                    mailbox = (start, size) if end >= start + size else None
                elif control & 0x04:
                    self._output_written(bool(control & _SM_WATCHDOG))
            low = max(address, _RAM)
            self.mem[low:end] = data[low - address:]
            if mailbox is not None:
                self._mailbox_received(*mailbox)
        if address < _RAM:
            self._write_registers(address, bytes(data[:min(end, _RAM) - address]))
        return True

    def _write_registers(self, address: int, data: bytes) -> None:
        mem, mask = self.mem, _WRITABLE
        for i, value in enumerate(data):
            bits = mask[address + i]
            if bits:
                mem[address + i] = (mem[address + i] & ~bits & 0xFF) | (value & bits)
        end = address + len(data)

        def touches(low: int, high: int) -> bool:
            return address < high and end > low

        if touches(_REG_AL_CONTROL, _REG_AL_CONTROL + 2):
            self._al_control()
        if touches(*_REG_ERROR_COUNTERS):
            low, high = max(address, _REG_ERROR_COUNTERS[0]), min(end, _REG_ERROR_COUNTERS[1])
            mem[low:high] = bytes(high - low)
        if touches(*_REG_WD_COUNTERS):
            low, high = max(address, _REG_WD_COUNTERS[0]), min(end, _REG_WD_COUNTERS[1])
            mem[low:high] = bytes(high - low)
        if touches(_REG_WD_DIVIDER, _REG_WD_DIVIDER + 2) or touches(_REG_WD_SM, _REG_WD_SM + 2):
            self._update_watchdog_time()
        if touches(_REG_EEP_CONTROL + 1, _REG_EEP_CONTROL + 2):
            self._eeprom_command()
        if touches(*_REG_SM):
            self._sm_written(address, end)
        if touches(*_REG_FMMU):
            self._update_fmmus()
        if touches(_REG_DC_RECEIVE, _REG_DC_RECEIVE + 4):
            self._latch_receive_times()
        if touches(_REG_DC_SYSTEM_TIME, _REG_DC_SYSTEM_TIME + 8):
            self._system_time_written(data, address)

    # -- SII EEPROM interface -----------------------------------------------------------

    def _eeprom_command(self) -> None:
        control = self._u16(_REG_EEP_CONTROL)
        command = (control & _EEP_COMMAND) >> 8
        status = control & ~_EEP_COMMAND
        if command == 0:
            status &= ~_EEP_ERRORS  # a NOP clears the error bits
        elif command == 1:
            word = struct.unpack_from('<I', self.mem, _REG_EEP_ADDRESS)[0]
            data = self._sii[word * 2:word * 2 + 8].ljust(8, b'\xff')
            self.mem[_REG_EEP_DATA:_REG_EEP_DATA + 8] = data
        elif command in (3, 4):  # reload (SOEM's EC_ECMD_RELOAD is 0x0300, the ESC's 0x0400)
            self._load_pdi_configuration()
        else:
            # Writes (command 2) are refused: the emulated EEPROM is write-protected.
            status |= _EEP_ERROR_COMMAND
        struct.pack_into('<H', self.mem, _REG_EEP_CONTROL, status & 0xFFFF)

    # -- SyncManagers, FMMUs and the mailbox --------------------------------------------

    def _sm_written(self, address: int, end: int) -> None:
        for n in range(8):
            base = _REG_SM[0] + 8 * n
            if not (address < base + 8 and end > base):
                continue
            start, length, control = struct.unpack_from('<HHB', self.mem, base)
            activate = self.mem[base + 6]
            mailbox = control & 0x03 == _SM_MAILBOX
            # An area outside the process RAM, or a mailbox too short for its header and an
            # SDO, works as not enabled (see the module docstring).
            enabled = bool(activate & 0x01) and start >= _RAM and start + length <= _MEMORY \
                and (length >= _MIN_MAILBOX or not mailbox)
            was_enabled = self._sm[n][3]
            self._sm[n] = (start, length, control, enabled)
            if mailbox and not control & 0x04:
                if not enabled:
                    self._mailbox_in_full = False
                    self._mailbox_queue.clear()
                    self.mem[base + 5] &= ~_SM_FULL & 0xFF
                elif was_enabled and (activate ^ self.mem[base + 7]) & _SM_REPEAT:
                    self._mailbox_repeat(n)
        self._update_fmmus()

    def _update_fmmus(self) -> None:
        reads, writes = [], []
        mailboxes = [(s, s + size) for s, size, control, enabled in self._sm
                     if enabled and control & 0x03 == _SM_MAILBOX]
        outputs = [(s, s + size, bool(control & _SM_WATCHDOG))
                   for s, size, control, enabled in self._sm
                   if enabled and control & 0x03 != _SM_MAILBOX and control & 0x04]
        for base in range(_REG_FMMU[0], _REG_FMMU[1], 16):
            logical, length, _, _, physical, _, kind, active = struct.unpack_from(
                '<IHBBHBBB', self.mem, base)
            # The part of the physical range past the memory is ignored.
            length = min(length, _MEMORY - physical)
            if not active & 0x01 or length <= 0:
                continue
            end = physical + length
            # A plain range is process RAM outside the mailboxes: copied without checks.
            plain = physical >= _RAM and not any(
                physical < high and end > low for low, high in mailboxes)
            if kind & 0x01:
                reads.append((logical, logical + length, physical, plain))
            if kind & 0x02:
                hits = [watchdog for low, high, watchdog in outputs
                        if physical < high and end > low]
                # None: no output SM written through this FMMU; else whether one has a watchdog.
                writes.append((logical, logical + length, physical, plain,
                               any(hits) if hits else None))
        self._fmmu_read, self._fmmu_write = reads, writes

    def _mailbox_received(self, start: int, size: int) -> None:
        message = bytes(self.mem[start:start + size])
        length, _, _, kind = struct.unpack_from('<HHBB', message)
        kind &= 0x0F
        if length > size - 6:
            self._post_mailbox(_MBX_ERROR, struct.pack('<HH', 0x0001, _MBXERR_INVALID_SIZE))
        elif kind == _MBX_COE:
            reply = self.coe.handle(message[6:6 + length])
            if reply is not None:
                self._post_mailbox(_MBX_COE, reply)
        else:
            self._post_mailbox(_MBX_ERROR, struct.pack('<HH', 0x0001,
                                                       _MBXERR_UNSUPPORTED_PROTOCOL))

    def _post_mailbox(self, kind: int, payload: bytes) -> None:
        self._mailbox_counter = self._mailbox_counter % 7 + 1  # 1..7, 0 is "no counter"
        message = struct.pack('<HHBB', len(payload), 0, 0, kind | self._mailbox_counter << 4)
        self._mailbox_queue.append(message + payload)
        self._mailbox_fill()

    def _mailbox_fill(self) -> None:
        n = 1
        enabled = self._sm[n][3]
        if not enabled or self._mailbox_in_full or not self._mailbox_queue:
            return
        message = self._mailbox_queue.popleft()
        self._mailbox_last = message
        self._mailbox_put(n, message)

    def _mailbox_put(self, n: int, message: bytes) -> None:
        start, size, _, _ = self._sm[n]
        self.mem[start:start + size] = message[:size].ljust(size, b'\x00')
        self._mailbox_in_full = True
        self.mem[_REG_SM[0] + 8 * n + 5] |= _SM_FULL

    def _mailbox_emptied(self, n: int) -> None:
        self._mailbox_in_full = False
        self.mem[_REG_SM[0] + 8 * n + 5] &= ~_SM_FULL & 0xFF
        self._mailbox_fill()

    def _mailbox_repeat(self, n: int) -> None:
        # The master lost the last message: put it back, then acknowledge by making the PDI
        # control's repeat bit equal the request bit (ETG.1000.6 5.5, mailbox repeat).
        base = _REG_SM[0] + 8 * n
        if self._mailbox_last:
            self._mailbox_put(n, self._mailbox_last)
        self.mem[base + 7] = (self.mem[base + 7] & ~_SM_REPEAT & 0xFF) | (
            self.mem[base + 6] & _SM_REPEAT)

    # -- distributed clock --------------------------------------------------------------

    def _offset(self) -> int:
        offset: int = struct.unpack_from('<q', self.mem, _REG_DC_OFFSET)[0]
        return offset

    def _latch_system_time(self) -> None:
        system = (self._frame_ns + self._offset()) & 0xFFFFFFFFFFFFFFFF
        struct.pack_into('<Q', self.mem, _REG_DC_SYSTEM_TIME, system)

    def _latch_receive_times(self) -> None:
        port1 = 0 if self._last_in_line else self._return_ns
        struct.pack_into('<IIII', self.mem, _REG_DC_RECEIVE, self._frame_ns & 0xFFFFFFFF,
                         port1 & 0xFFFFFFFF, 0, 0)
        struct.pack_into('<Q', self.mem, _REG_DC_RECEIVE_PU, self._frame_ns)

    def _system_time_written(self, data: bytes, address: int) -> None:
        # A written system time is compared with the own one (ETG.1000.4 DC time control):
        # the difference goes to 0x092C as sign (bit 31) and magnitude.
        buffer = bytearray(self.mem[_REG_DC_SYSTEM_TIME:_REG_DC_SYSTEM_TIME + 8])
        low = max(address, _REG_DC_SYSTEM_TIME)
        high = min(address + len(data), _REG_DC_SYSTEM_TIME + 8)
        buffer[low - _REG_DC_SYSTEM_TIME:high - _REG_DC_SYSTEM_TIME] = \
            data[low - address:high - address]
        written = int.from_bytes(buffer[:4], 'little')
        delay = struct.unpack_from('<I', self.mem, _REG_DC_DELAY)[0]
        own = (self._frame_ns + self._offset()) & 0xFFFFFFFF
        diff = (written + delay - own + 0x80000000) % 0x100000000 - 0x80000000
        value = min(abs(diff), 0x7FFFFFFF) | (0x80000000 if diff < 0 else 0)
        struct.pack_into('<I', self.mem, _REG_DC_DIFF, value)


class Segment:
    """A line of ESCs (position 0 next to the master) that processes EtherCAT frames.

    ``on_cycle(now)`` runs once per cycle frame between its logical writes and reads;
    ``lose_frame()`` is asked once per cycle frame and loses it when True (see the module
    docstring). ``watchdog_tolerance`` (s) is passed to every watchdog check.
    """

    def __init__(self, escs: Sequence[Esc], on_cycle: Callable[[float], None] | None = None,
                 lose_frame: Callable[[], bool] | None = None) -> None:
        if not escs:
            raise ValueError('a segment needs at least one ESC')
        self.escs = list(escs)
        self.on_cycle = on_cycle
        self.lose_frame = lose_frame
        self.watchdog_tolerance = 0.0
        #: Frames processed, cycle frames among them, cycle frames lost.
        self.frames = 0
        self.cycle_frames = 0
        self.lost_frames = 0
        for n, esc in enumerate(self.escs):
            esc._position = n
            esc._last_in_line = n == len(self.escs) - 1
            esc._update_dl_status()

    def tick(self, now: float) -> None:
        """Check every ESC's process data watchdog at ``now``."""
        for esc in self.escs:
            esc.check_watchdog(now, self.watchdog_tolerance)

    def process(self, frame: bytes, now: float) -> bytes | None:
        """Pass one frame (the Ethernet payload: EtherCAT header and datagrams) through the
        segment; the returned frame (same length), or None if it is lost.

        MalformedFrame if the frame is not well formed (nothing is applied); errors of the
        application's cycle (``on_cycle``, ``lose_frame``) propagate.
        """
        datagrams = _parse(frame)
        self.tick(now)
        self.frames += 1
        buffer = bytearray(frame)
        base_ns = int(now * 1e9)
        last = len(self.escs) - 1
        for esc in self.escs:
            esc._now = now
            esc._frame_ns = base_ns + esc._position * HOP_NS
            esc._return_ns = base_ns + (2 * last - esc._position) * HOP_NS
        if not any(command in (LWR, LRW) for _, command, _ in datagrams):
            active = [esc for esc in self.escs if not esc.dropped]
            for offset, command, length in datagrams:
                _datagram(buffer, offset, command, length, active, 0)
            return bytes(buffer)
        self.cycle_frames += 1
        for esc in self.escs:
            esc.outputs_written = False
        if self.lose_frame is not None and self.lose_frame():
            self.lost_frames += 1
            if self.on_cycle is not None:
                self.on_cycle(now)
            return None
        # After lose_frame, which may drop a slave from this frame on (fault injection).
        active = [esc for esc in self.escs if not esc.dropped]
        for offset, command, length in datagrams:
            _datagram(buffer, offset, command, length, active, _WRITE_PASS)
        if self.on_cycle is not None:
            self.on_cycle(now)
        for offset, command, length in datagrams:
            if command in (LRD, LRW):
                _datagram(buffer, offset, command, length, active, _READ_PASS)
        return bytes(buffer)


_WRITE_PASS: Final = 1
_READ_PASS: Final = 2


def _parse(frame: bytes) -> list[tuple[int, int, int]]:
    """(offset, command, data length) of each datagram; MalformedFrame if malformed."""
    if len(frame) < 2:
        raise MalformedFrame('an EtherCAT frame needs its 2-byte header')
    header = frame[0] | frame[1] << 8
    if header >> 12 != 1:
        raise MalformedFrame(f'EtherCAT frame type {header >> 12} is not 1 (datagrams)')
    end = 2 + (header & 0x07FF)
    if end > len(frame):
        raise MalformedFrame(f'EtherCAT header says {end - 2} bytes, the frame has '
                             f'{len(frame) - 2}')
    datagrams, offset = [], 2
    while True:
        if offset + 12 > end:
            raise MalformedFrame(f'datagram at byte {offset} runs past the frame')
        command = frame[offset]
        length_field = frame[offset + 6] | frame[offset + 7] << 8
        length = length_field & 0x07FF
        if command > FRMW:
            raise MalformedFrame(f'unknown datagram command {command}')
        if offset + 12 + length > end:
            raise MalformedFrame(f'datagram at byte {offset} runs past the frame')
        datagrams.append((offset, command, length))
        offset += 12 + length
        if not length_field & 0x8000:  # no more datagrams follow
            return datagrams


def _datagram(buffer: bytearray, offset: int, command: int, length: int,
              escs: list[Esc], phase: int) -> None:
    """Process one datagram through the ESCs; ``phase`` splits logical ones (cycle frames)."""
    if command == NOP:
        return
    data = offset + 10
    wkc_at = data + length
    wkc = buffer[wkc_at] | buffer[wkc_at + 1] << 8
    if command >= LRD and command <= LRW:
        logical = struct.unpack_from('<I', buffer, offset + 2)[0]
        view = memoryview(buffer)[data:data + length]
        do_write = command != LRD and phase != _READ_PASS
        do_read = command != LWR and phase != _WRITE_PASS
        for esc in escs:
            if do_write and _logical_write(esc, logical, view, length):
                wkc += 2 if command == LRW else 1
            if do_read and _logical_read(esc, logical, view, length):
                wkc += 1
        view.release()
        struct.pack_into('<H', buffer, wkc_at, wkc & 0xFFFF)
        return
    position, address = struct.unpack_from('<HH', buffer, offset + 2)
    auto = command in (APRD, APWR, APRW, ARMW)
    broadcast = command in (BRD, BWR, BRW)
    for esc in escs:
        if auto:
            hit = position == 0
            position = (position + 1) & 0xFFFF
        elif broadcast:
            hit = True
            position = (position + 1) & 0xFFFF
        else:
            hit = esc._addressed(position)
        if command in (ARMW, FRMW):
            # The addressed slave reads, every other one writes what the datagram carries.
            if hit:
                value = esc.read(address, length)
                if value is not None:
                    buffer[data:data + length] = value
                    wkc += 1
            elif esc.write(address, bytes(buffer[data:data + length])):
                wkc += 1
            continue
        if not hit:
            continue
        if command in (APRD, FPRD, BRD):
            value = esc.read(address, length)
            if value is not None:
                if broadcast:  # every slave's data is ORed into the datagram
                    value = (int.from_bytes(value, 'little') | int.from_bytes(
                        buffer[data:data + length], 'little')).to_bytes(length, 'little')
                buffer[data:data + length] = value
                wkc += 1
        elif command in (APWR, FPWR, BWR):
            if esc.write(address, bytes(buffer[data:data + length])):
                wkc += 1
        else:  # APRW, FPRW, BRW: read the old content, write the datagram's
            value = esc.read(address, length)
            if esc.write(address, bytes(buffer[data:data + length])):
                wkc += 2
            if value is not None:
                if broadcast:
                    value = (int.from_bytes(value, 'little') | int.from_bytes(
                        buffer[data:data + length], 'little')).to_bytes(length, 'little')
                buffer[data:data + length] = value
                wkc += 1
    if auto or broadcast:
        struct.pack_into('<H', buffer, offset + 2, position)
    struct.pack_into('<H', buffer, wkc_at, wkc & 0xFFFF)


def _logical_write(esc: Esc, logical: int, view: memoryview, length: int) -> bool:
    hit = False
    end = logical + length
    for low, high, physical, plain, watched in esc._fmmu_write:
        start, stop = max(low, logical), min(high, end)
        if start >= stop or (watched is not None and not esc.operational):
            continue  # the output SM takes writes in OP only (below, its PDI holds it off)
        target = physical + start - low
        chunk = view[start - logical:stop - logical]
        if plain:
            esc.mem[target:target + stop - start] = chunk
            if watched is not None:
                esc._output_written(watched)
            hit = True
        elif esc.write(target, bytes(chunk)):
            hit = True
    return hit


def _logical_read(esc: Esc, logical: int, view: memoryview, length: int) -> bool:
    hit = False
    end = logical + length
    for low, high, physical, plain in esc._fmmu_read:
        start, stop = max(low, logical), min(high, end)
        if start >= stop:
            continue
        source = physical + start - low
        if plain:
            view[start - logical:stop - logical] = esc._view[source:source + stop - start]
            hit = True
        else:
            value = esc.read(source, stop - start)
            if value is not None:
                view[start - logical:stop - logical] = value
                hit = True
    return hit
