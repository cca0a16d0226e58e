"""A small slave application for the ESC tests: the drive's object dictionary (its PDO
mapping from the ESI), a few test objects, and process data that show each cycle.

Inputs (19 bytes, the TxPDO layout): statusword = cycle counter (16 bit), modes display =
modes of operation echoed, position = cycle counter, velocity = slave position, torque =
target torque echoed, sensor = controlword echoed, error code = 0.
"""
from __future__ import annotations

import struct
from collections.abc import Callable
from pathlib import Path

from ecat_arm_core.coe import Entry, ObjectDictionary
from ecat_arm_core.esc import AlState, Esc, Segment
from ecat_arm_core.sii import mapping_entries, read_esi, sii_image

REPO = Path(__file__).resolve().parents[1]
ESI = REPO / 'config' / 'ethercat' / 'ecat_arm_drive.xml'
#: A string longer than a 128-byte mailbox: its upload takes segments.
LONG_TEXT = ''.join(f'{n:03d}:' for n in range(60))  # 240 bytes
OUTPUT_FORMAT = '<Hbh'
INPUT_FORMAT = '<HbiihiH'


class TestApplication:
    """A SlaveApplication for tests: refuses a transition on demand, counts its cycles."""

    __test__ = False
    output_size = 5
    input_size = 19

    def __init__(self, position: int) -> None:
        device = read_esi(ESI)
        self.position = position
        self.dictionary = ObjectDictionary([
            Entry(0x1000, 0, 'Device type', 'UDINT', 'ro', 0x00020192),
            Entry(0x1008, 0, 'Device name', 'VISIBLE_STRING', 'ro', device.name),
            Entry(0x1018, 0, 'Identity', 'USINT', 'ro', 4),
            Entry(0x1018, 1, 'Vendor id', 'UDINT', 'ro', device.vendor_id),
            Entry(0x1018, 2, 'Product code', 'UDINT', 'ro', device.product_code),
            Entry(0x1018, 3, 'Revision', 'UDINT', 'ro', device.revision),
            Entry(0x1018, 4, 'Serial number', 'UDINT', 'ro', 1000 + position),
            *mapping_entries(device),
            Entry(0x6072, 0, 'Max torque', 'UINT', 'rw', 1000),
            Entry(0x2100, 0, 'Long text', 'VISIBLE_STRING', 'ro', LONG_TEXT),
            Entry(0x2101, 0, 'Note', 'VISIBLE_STRING', 'rw', ''),
            Entry(0x2102, 0, 'Enabled', 'BOOL', 'rw', 0),
        ])
        #: An AL status code to refuse SAFE-OP -> OP with (0 accepts).
        self.refuse_op = 0
        self.transitions: list[tuple[AlState, AlState]] = []
        self.cycles = 0
        self.last_outputs = bytes(self.output_size)

    def al_transition(self, current: AlState, requested: AlState) -> int:
        self.transitions.append((current, requested))
        if (current, requested) == (AlState.SAFE_OP, AlState.OP):
            return self.refuse_op
        return 0

    def inputs(self) -> bytes:
        control, mode, torque = struct.unpack(OUTPUT_FORMAT, self.last_outputs)
        return struct.pack(INPUT_FORMAT, self.cycles & 0xFFFF, mode, self.cycles,
                           self.position, torque, control, 0)


def make_segment(count: int = 7, *, watchdog_time: float = 0.1,
                 lose_frame: Callable[[], bool] | None = None
                 ) -> tuple[Segment, list[TestApplication]]:
    """``count`` ESCs with aliases 1..count and a cycle hook that steps each application."""
    apps = [TestApplication(n) for n in range(count)]
    escs = [Esc(sii_image(ESI, alias=n + 1, serial=1000 + n), app, watchdog_time=watchdog_time)
            for n, app in enumerate(apps)]
    for esc, app in zip(escs, apps):
        esc.set_inputs(app.inputs())

    def on_cycle(now: float) -> None:
        for esc, app in zip(escs, apps):
            app.cycles += 1
            app.last_outputs = esc.outputs()
            esc.set_inputs(app.inputs())

    return Segment(escs, on_cycle=on_cycle, lose_frame=lose_frame), apps
