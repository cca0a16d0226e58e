"""The arm behind an EtherCAT wire: seven CiA 402 drive slaves in a line, and the plant.

:class:`ArmSegment` is what a master on the other end of the cable talks to: one
:class:`~ecat_arm_core.esc.Esc` per joint (SII image from the ESI file
``config/ethercat/ecat_arm_drive.xml``, station alias = joint number), each in front of a
:class:`DriveApplication` (its CoE object dictionary), and behind them one
:class:`~ecat_arm_core.hardware.ArmHardware` whose drives take their RxPDOs from the frames
(:meth:`~ecat_arm_core.hardware.ArmHardware.step_outputs`) instead of an in-memory master.

The cycle (the segment's SYNC0, :meth:`ArmSegment.on_cycle`) is the process data frame: a frame
that writes the outputs (LRW) first lands each drive's RxPDO in its SM2, then the drives and the
plant advance one bus cycle ``h`` (t_k -> t_{k+1}), then the frame reads each drive's TxPDO of
the new state. So a master that writes the commands of state k in its cycle-k frame reads state
k+1 back, exactly the in-memory bus's order (docs/design.md §3, §11). The plant starts with the
first process data frame after a slave reached OP; before that (SAFE-OP) a frame reads state 0
and nothing moves. A frame lost on the way (``fault.frame_loss``, one draw per cycle from the
bus's generator as in memory) writes and reads nothing, but is still the cycle: the drives keep
their buffers and the plant advances. ``fault.dropout_joint`` makes that slave's ESC stop
taking part in frames at ``fault.dropout_time``.

RxPDO (5 bytes) and TxPDO (19 bytes) are those of :mod:`ecat_arm_core.pdo`. Controlword bits 5-6
(operation mode specific, unused in CST) may carry a 2-bit command counter: with object 0x2011
set to 1 a target counts as a new command only when the counter moved (so the drive's command
timeout sees a master that keeps sending the last target of a silent controller); with 0 (the
default, for any master) every frame that writes the outputs brings a new command.
"""
from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from pathlib import Path

from ecat_arm_core.cia402 import MODE_CST
from ecat_arm_core.coe import ABORT_RANGE, Entry, ObjectDictionary, SdoAbort
from ecat_arm_core.config import config_dir
from ecat_arm_core.esc import AlState, Esc, Segment
from ecat_arm_core.hardware import ArmHardware
from ecat_arm_core.parameters import Value
from ecat_arm_core.pdo import RXPDO, TXPDO
from ecat_arm_core.sii import Device, mapping_entries, read_esi, sii_image

#: CiA 402 device type 0x1000: a servo drive (profile 402).
DEVICE_TYPE = 0x00020192
#: The manufacturer objects: the joint torque sensor (TxPDO) and the command counter switch.
TORQUE_SENSOR_OBJECT = 0x2010
COMMAND_COUNTER_OBJECT = 0x2011
#: Controlword bits 5-6: the master's command counter (see the module docstring).
COMMAND_COUNTER_SHIFT = 5
COMMAND_COUNTER_MASK = 0x3 << COMMAND_COUNTER_SHIFT
#: The objects of the RxPDO and TxPDO, in the order of pdo.RXPDO/TXPDO (the ESI must agree).
RXPDO_OBJECTS = ((0x6040, 0, 16), (0x6060, 0, 8), (0x6071, 0, 16))
TXPDO_OBJECTS = ((0x6041, 0, 16), (0x6061, 0, 8), (0x6064, 0, 32), (0x606C, 0, 32),
                 (0x6077, 0, 16), (TORQUE_SENSOR_OBJECT, 0, 32), (0x603F, 0, 16))


def esi_path() -> Path:
    """The ESI file of the drive (EtherCATInfo XML)."""
    return config_dir() / 'ethercat' / 'ecat_arm_drive.xml'


def check_device(device: Device) -> None:
    """ValueError unless the ESI's fixed PDOs are the drive's process data (pdo.RXPDO/TXPDO)."""
    for pdos, objects, what in ((device.rx_pdos, RXPDO_OBJECTS, 'RxPDO'),
                                (device.tx_pdos, TXPDO_OBJECTS, 'TxPDO')):
        mapped = tuple((e.index, e.subindex, e.bit_length) for p in pdos for e in p.entries)
        if mapped != objects:
            raise ValueError(f'{esi_path()}: the {what} maps {mapped}, the drive exchanges '
                             f'{objects}')


class DriveApplication:
    """What runs behind one drive's ESC: its object dictionary (CoE) and its AL checks.

    Objects: 0x1000 device type, 0x1008 device name, 0x1018 identity, 0x1C00 SM types,
    0x1600/0x1A00 the fixed PDO mappings, 0x1C12/0x1C13 their assignment, 0x603F error code,
    0x6040 controlword, 0x6041 statusword, 0x6060/0x6061 modes of operation (display), 0x6064
    position actual, 0x606C velocity actual, 0x6071 target torque, 0x6072 max torque (rw, per
    mille of rated: the drive clamps its target there from the next cycle), 0x6076 rated torque
    (mNm), 0x6077 torque actual, 0x605A quick stop option code, 0x6087 torque slope, 0x2010 the
    joint torque sensor (counts), 0x2011 the command counter switch (rw, 0 or 1). The process
    values read what the drive last exchanged.
    """

    output_size = RXPDO.size
    input_size = TXPDO.size

    def __init__(self, segment: ArmSegment, index: int, device: Device) -> None:
        self._segment = segment
        self.index = index
        bus = segment.hardware.bus
        values = segment.hardware.parameters
        entries = [
            Entry(0x1000, 0, 'Device type', 'UDINT', 'ro', DEVICE_TYPE),
            Entry(0x1008, 0, 'Device name', 'VISIBLE_STRING', 'ro', device.name),
            Entry(0x1018, 0, 'Identity', 'USINT', 'ro', 4),
            Entry(0x1018, 1, 'Vendor ID', 'UDINT', 'ro', device.vendor_id),
            Entry(0x1018, 2, 'Product code', 'UDINT', 'ro', device.product_code),
            Entry(0x1018, 3, 'Revision', 'UDINT', 'ro', device.revision),
            Entry(0x1018, 4, 'Serial number', 'UDINT', 'ro', index + 1),
            *mapping_entries(device),
            Entry(0x603F, 0, 'Error code', 'UINT', 'ro', 0),
            Entry(0x6040, 0, 'Controlword', 'UINT', 'ro', 0),
            Entry(0x6041, 0, 'Statusword', 'UINT', 'ro', 0),
            Entry(0x605A, 0, 'Quick stop option code', 'INT', 'ro',
                  int(values['quick_stop.option_code'])),
            Entry(0x6060, 0, 'Modes of operation', 'SINT', 'ro', MODE_CST),
            Entry(0x6061, 0, 'Modes of operation display', 'SINT', 'ro', 0),
            Entry(0x6064, 0, 'Position actual value', 'DINT', 'ro', 0),
            Entry(0x606C, 0, 'Velocity actual value', 'DINT', 'ro', 0),
            Entry(0x6071, 0, 'Target torque', 'INT', 'ro', 0),
            Entry(0x6072, 0, 'Max torque', 'UINT', 'rw', int(bus.max_torque[index])),
            Entry(0x6076, 0, 'Motor rated torque', 'UDINT', 'ro',
                  int(round(float(bus.scaling.rated_torque[index]) * 1000.0))),
            Entry(0x6077, 0, 'Torque actual value', 'INT', 'ro', 0),
            Entry(0x6087, 0, 'Torque slope', 'UDINT', 'ro',
                  int(round(float(values['quick_stop.torque_slope'])))),
            Entry(TORQUE_SENSOR_OBJECT, 0, 'Joint torque sensor', 'DINT', 'ro', 0),
            Entry(COMMAND_COUNTER_OBJECT, 0, 'Command counter in controlword bits 5-6',
                  'USINT', 'rw', 0),
        ]
        self._objects = _DriveDictionary(entries)
        self._objects.on_write = self._on_write
        self.dictionary: ObjectDictionary = self._objects
        #: 0x2011: targets are new only when the command counter moves.
        self.counts_commands = False

    def _on_write(self, entry: Entry, value: int | str) -> None:
        if entry.index == 0x6072:
            if not isinstance(value, int) or not 1 <= value <= 32767:
                raise SdoAbort(ABORT_RANGE, f'max torque {value!r} not in 1..32767')
            self._segment.hardware.bus.set_max_torque(self.index, value)
        elif entry.index == COMMAND_COUNTER_OBJECT:
            if value not in (0, 1):
                raise SdoAbort(ABORT_RANGE, f'command counter switch {value!r} not 0 or 1')
            self.counts_commands = value == 1

    def al_transition(self, current: AlState, requested: AlState) -> int:
        """Every transition the ESC allows (its SM checks) is fine with the drive."""
        return 0

    def exchanged(self, outputs: bytes | None, inputs: bytes) -> None:
        """The process data of the cycle: the RxPDO the frame wrote (None: none) and the TxPDO
        the drive wrote back. The process objects read them when an SDO asks."""
        if outputs is not None:
            self._objects.outputs = outputs
        self._objects.inputs = inputs


class _DriveDictionary(ObjectDictionary):
    """The drive's objects; the process values (0x6040/0x6060/0x6071 of the last RxPDO, the
    TxPDO objects of the last TxPDO) are decoded when read, not every cycle."""

    _OUTPUTS = tuple((index, subindex) for index, subindex, _ in RXPDO_OBJECTS)
    _INPUTS = tuple((index, subindex) for index, subindex, _ in TXPDO_OBJECTS)

    def __init__(self, entries: list[Entry]) -> None:
        super().__init__(entries)
        self.outputs = RXPDO.pack(0, MODE_CST, 0)
        self.inputs = TXPDO.pack(0, 0, 0, 0, 0, 0, 0)

    def _refresh(self) -> None:
        for key, value in zip(self._OUTPUTS, RXPDO.unpack(self.outputs), strict=True):
            self.set_value(*key, value)
        for key, value in zip(self._INPUTS, TXPDO.unpack(self.inputs), strict=True):
            self.set_value(*key, value)

    def read(self, index: int, subindex: int) -> bytes:
        self._refresh()
        return super().read(index, subindex)

    def read_complete(self, index: int, subindex: int) -> bytes:
        self._refresh()
        return super().read_complete(index, subindex)


class ArmSegment:
    """Seven drive slaves and the arm (see the module docstring).

    ``params``: hardware parameters by flat dotted name (as :class:`ArmHardware`; the drives are
    enabled by the master, so ``auto_enable`` is ignored). :attr:`segment` is the
    :class:`~ecat_arm_core.esc.Segment` to serve; ``now`` of its frames is the caller's clock.
    """

    def __init__(self, params: Mapping[str, Value],
                 after_cycle: Callable[[], None] | None = None) -> None:
        device = read_esi(esi_path())
        check_device(device)
        self.hardware = hw = ArmHardware({**params, 'auto_enable': False})
        try:
            self.applications = [DriveApplication(self, i, device) for i in range(hw.n)]
            self.escs = [Esc(sii_image(esi_path(), alias=i + 1, serial=i + 1), app,
                             watchdog_time=float(hw.parameters['watchdog_timeout']))
                         for i, app in enumerate(self.applications)]
        except BaseException:
            hw.close()
            raise
        self.segment = Segment(self.escs, on_cycle=self.on_cycle, lose_frame=self._lose_frame)
        # The lock-step's watchdog is checked at cycle times t_k; half a cycle keeps the trip
        # in the cycle the in-memory bus trips (docs/design.md §3).
        self.segment.watchdog_tolerance = 0.5 * hw.cycle_time
        self.after_cycle = after_cycle
        joint = str(hw.parameters['fault.dropout_joint'])
        self._dropout = (hw.joint_names.index(joint), float(hw.parameters['fault.dropout_time'])
                         ) if joint else None
        self.running = False
        #: Seconds spent in on_cycle: the drives, the plant step and the new inputs.
        self.cycle_seconds = 0.0
        self._counters = [0] * hw.n
        self._set_inputs()

    @property
    def t(self) -> float:
        """The plant's time t_k (s)."""
        return self.hardware.cycle * self.hardware.cycle_time

    def _started(self) -> bool:
        if not self.running:
            self.running = any(esc.state is AlState.OP for esc in self.escs)
        return self.running

    def _lose_frame(self) -> bool:
        """The frame-level faults of the cycle frame about to be processed: a drive whose
        dropout time has come takes no part in it (nor in any later frame), and the frame is
        lost with ``fault.frame_loss``."""
        if not self._started():
            return False
        if self._dropout is not None and self.t >= self._dropout[1]:
            self.escs[self._dropout[0]].dropped = True
        return self.hardware.bus.draw_frame_loss()

    def on_cycle(self, now: float) -> None:
        """The segment's SYNC0: the drives take the outputs this frame wrote, the plant advances
        one cycle and the drives' inputs are the new state's."""
        if not self._started():
            return
        started = time.perf_counter()
        buffers: list[tuple[int, int, float] | None] = []
        written_data: list[bytes | None] = []
        fresh: list[bool] = []
        op: list[bool] = []
        for i, (esc, app) in enumerate(zip(self.escs, self.applications, strict=True)):
            in_op = esc.operational
            written = in_op and esc.outputs_written
            new = written
            data = esc.outputs() if written else None
            written_data.append(data)
            if data is not None:
                word, mode, target = RXPDO.unpack(data)
                counter = word & COMMAND_COUNTER_MASK
                if app.counts_commands:
                    new = counter != self._counters[i]
                self._counters[i] = counter
                buffers.append((word & ~COMMAND_COUNTER_MASK, mode, float(target)))
            else:
                buffers.append(None)
            fresh.append(new)
            op.append(in_op)
        self.hardware.step_outputs(buffers, fresh, op)
        self._set_inputs(written_data)
        self.cycle_seconds += time.perf_counter() - started
        if self.after_cycle is not None:
            self.after_cycle()

    def _set_inputs(self, outputs: list[bytes | None] | None = None) -> None:
        for i, (esc, app, data) in enumerate(zip(self.escs, self.applications,
                                                 self.hardware.drive_inputs(), strict=True)):
            esc.set_inputs(data)
            app.exchanged(None if outputs is None else outputs[i], data)

    def close(self) -> None:
        self.hardware.close()
