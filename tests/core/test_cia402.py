"""CiA 402 state machine: the transition table row by row, statusword encodings, fault handling."""
from __future__ import annotations

import itertools

import pytest

from ecat_arm_core.cia402 import (
    FAULT_COMMAND_TIMEOUT,
    MODE_CST,
    STATUSWORD_PATTERN,
    SW_DRIVE_FOLLOWS_COMMAND,
    SW_REMOTE,
    SW_VOLTAGE_ENABLED,
    TRANSITIONS,
    Cia402Drive,
    Command,
    State,
    decode_command,
    state_from_statusword,
    statusword,
)

S = State

# Controlwords the master uses to reach each state from Switch on disabled.
_PATH = {
    S.SWITCH_ON_DISABLED: (),
    S.READY_TO_SWITCH_ON: (0x06,),
    S.SWITCHED_ON: (0x06, 0x07),
    S.OPERATION_ENABLED: (0x06, 0x07, 0x0F),
    S.QUICK_STOP_ACTIVE: (0x06, 0x07, 0x0F, 0x02),
}

# The standard's transitions written out independently of the module's table:
# (state, controlword, next state, (statusword mask, value) of the next state).
_ROWS = [
    (S.SWITCH_ON_DISABLED, 0x06, S.READY_TO_SWITCH_ON, 0x6F, 0x21),   # 2
    (S.SWITCH_ON_DISABLED, 0x0E, S.READY_TO_SWITCH_ON, 0x6F, 0x21),   # 2 (bit 3 is don't-care)
    (S.READY_TO_SWITCH_ON, 0x07, S.SWITCHED_ON, 0x6F, 0x23),          # 3
    (S.READY_TO_SWITCH_ON, 0x0F, S.OPERATION_ENABLED, 0x6F, 0x27),    # 3+4
    (S.READY_TO_SWITCH_ON, 0x00, S.SWITCH_ON_DISABLED, 0x4F, 0x40),   # 7 disable voltage
    (S.READY_TO_SWITCH_ON, 0x02, S.SWITCH_ON_DISABLED, 0x4F, 0x40),   # 7 quick stop
    (S.SWITCHED_ON, 0x0F, S.OPERATION_ENABLED, 0x6F, 0x27),           # 4
    (S.SWITCHED_ON, 0x06, S.READY_TO_SWITCH_ON, 0x6F, 0x21),          # 6
    (S.SWITCHED_ON, 0x00, S.SWITCH_ON_DISABLED, 0x4F, 0x40),          # 10 disable voltage
    (S.SWITCHED_ON, 0x02, S.SWITCH_ON_DISABLED, 0x4F, 0x40),          # 10 quick stop
    (S.OPERATION_ENABLED, 0x07, S.SWITCHED_ON, 0x6F, 0x23),           # 5
    (S.OPERATION_ENABLED, 0x06, S.READY_TO_SWITCH_ON, 0x6F, 0x21),    # 8
    (S.OPERATION_ENABLED, 0x00, S.SWITCH_ON_DISABLED, 0x4F, 0x40),    # 9
    (S.OPERATION_ENABLED, 0x0D, S.SWITCH_ON_DISABLED, 0x4F, 0x40),    # 9 (bit 1 low wins)
    (S.OPERATION_ENABLED, 0x02, S.QUICK_STOP_ACTIVE, 0x6F, 0x07),     # 11
    (S.OPERATION_ENABLED, 0x0B, S.QUICK_STOP_ACTIVE, 0x6F, 0x07),     # 11 (bit 2 low)
    (S.QUICK_STOP_ACTIVE, 0x00, S.SWITCH_ON_DISABLED, 0x4F, 0x40),    # 12
    (S.QUICK_STOP_ACTIVE, 0x0F, S.OPERATION_ENABLED, 0x6F, 0x27),     # 16
]


def _drive_in(state: State) -> Cia402Drive:
    drive = Cia402Drive('joint4')
    drive.step(0x00, MODE_CST)  # [1] Not ready to switch on -> Switch on disabled
    for word in _PATH[state]:
        drive.step(word, MODE_CST)
    assert drive.state is state
    return drive


def _faulted_drive() -> Cia402Drive:
    drive = _drive_in(S.OPERATION_ENABLED)
    drive.fault(FAULT_COMMAND_TIMEOUT, 'command timeout')
    drive.step(0x0F, MODE_CST)
    drive.step(0x0F, MODE_CST)
    assert drive.state is S.FAULT
    return drive


@pytest.mark.parametrize(('start', 'controlword', 'end', 'mask', 'value'), _ROWS)
def test_transition_row_reaches_state_and_statusword(start, controlword, end, mask, value):
    drive = _drive_in(start)
    assert drive.step(controlword, MODE_CST) is end
    assert drive.statusword & mask == value
    assert state_from_statusword(drive.statusword) is end


def test_module_table_matches_the_standard_rows():
    expected = {(start, decode_command(word)): end for start, word, end, _, _ in _ROWS}
    assert {key: nxt for key, (nxt, _) in TRANSITIONS.items()} == expected


@pytest.mark.parametrize('start', list(_PATH))
def test_commands_without_a_row_are_ignored(start):
    for word in (0x00, 0x02, 0x06, 0x07, 0x0F, 0x80, 0x8F, 0xFFFF):
        command = decode_command(word)
        if (start, command) in TRANSITIONS:
            continue
        drive = _drive_in(start)
        drive.step(word, MODE_CST)
        assert drive.state is start, f'0x{word:04X} must be ignored in {start.value}'


def test_command_decoding_masks():
    assert decode_command(0x06) is Command.SHUTDOWN
    assert decode_command(0x07) is Command.SWITCH_ON
    assert decode_command(0x0F) is Command.ENABLE_OPERATION
    assert decode_command(0x00) is Command.DISABLE_VOLTAGE
    assert decode_command(0x05) is Command.DISABLE_VOLTAGE
    assert decode_command(0x02) is Command.QUICK_STOP
    assert decode_command(0x03) is Command.QUICK_STOP
    assert decode_command(0x86) is None  # bit 7 masks every command


def _command_from_bits(word: int) -> Command | None:
    """The standard's command table read bit by bit (bits 0 so, 1 ev, 2 qs, 3 eo, 7 fr)."""
    so, ev, qs, eo, fr = (bool(word >> b & 1) for b in (0, 1, 2, 3, 7))
    if fr:
        return None
    if not ev:
        return Command.DISABLE_VOLTAGE
    if not qs:
        return Command.QUICK_STOP
    if not so:
        return Command.SHUTDOWN
    return Command.ENABLE_OPERATION if eo else Command.SWITCH_ON


def test_every_controlword_decodes_as_the_bit_table_says():
    for word in range(0x10000):
        assert decode_command(word) is _command_from_bits(word), hex(word)


def test_power_up_reports_not_ready_then_switch_on_disabled():
    drive = Cia402Drive('joint1')
    assert drive.statusword == 0x0000
    drive.step(0x06, MODE_CST)  # commands are ignored during the self-test
    assert drive.state is S.SWITCH_ON_DISABLED
    assert drive.statusword == 0x0240


def test_full_statusword_values_include_voltage_and_remote_bits():
    assert _drive_in(S.READY_TO_SWITCH_ON).statusword == 0x0231
    assert _drive_in(S.SWITCHED_ON).statusword == 0x0233
    assert _drive_in(S.OPERATION_ENABLED).statusword == 0x1237  # bit 12: follows the target
    assert _drive_in(S.QUICK_STOP_ACTIVE).statusword == 0x0217
    assert _faulted_drive().statusword == 0x0208
    assert _drive_in(S.OPERATION_ENABLED).statusword & (SW_REMOTE | SW_VOLTAGE_ENABLED) == 0x210


def test_statusword_bit_12_reads_drive_follows_the_command_value_only_in_cst_operation():
    assert statusword(S.OPERATION_ENABLED, MODE_CST) & SW_DRIVE_FOLLOWS_COMMAND
    assert statusword(S.OPERATION_ENABLED, 9) == 0x0237  # enabled, not in CST: no torque input
    for state in S:
        if state is not S.OPERATION_ENABLED:
            assert not statusword(state, MODE_CST) & SW_DRIVE_FOLLOWS_COMMAND, state


def test_fault_reaction_lasts_configured_cycles_then_fault():
    drive = Cia402Drive('joint2', fault_reaction_cycles=3)
    drive.step(0, MODE_CST)
    for word in _PATH[S.OPERATION_ENABLED]:
        drive.step(word, MODE_CST)
    drive.fault(FAULT_COMMAND_TIMEOUT, 'command timeout')
    seen = [drive.step(0x0F, MODE_CST) for _ in range(5)]
    assert seen == [S.FAULT_REACTION_ACTIVE] * 3 + [S.FAULT] * 2
    assert drive.fault_code == 0x8250
    assert drive.fault_cause == 'command timeout'
    assert not drive.torque_enabled and drive.brake_engaged


def test_fault_reaction_of_zero_cycles_faults_at_once():
    drive = _drive_in(S.SWITCHED_ON)
    drive.fault_reaction_cycles = 0
    drive.fault(0x7300, 'sensor')
    assert drive.state is S.FAULT
    assert drive.statusword & 0x4F == 0x08


def test_fault_reset_needs_a_rising_edge_of_bit7():
    drive = _faulted_drive()
    drive.step(0x80, MODE_CST)  # edge: reset
    assert drive.state is S.SWITCH_ON_DISABLED
    assert drive.fault_code == 0 and drive.fault_cause == ''
    drive.fault(FAULT_COMMAND_TIMEOUT, 'command timeout')
    for _ in range(4):  # bit 7 held high: no new edge, the second fault stays
        drive.step(0x80, MODE_CST)
    assert drive.state is S.FAULT
    drive.step(0x00, MODE_CST)
    assert drive.state is S.FAULT
    drive.step(0x80, MODE_CST)  # new rising edge
    assert drive.state is S.SWITCH_ON_DISABLED


def test_fault_reset_edge_during_fault_reaction_is_ignored():
    drive = _drive_in(S.OPERATION_ENABLED)
    drive.fault(FAULT_COMMAND_TIMEOUT, 'command timeout')
    drive.step(0x80, MODE_CST)
    assert drive.state is S.FAULT_REACTION_ACTIVE
    drive.step(0x80, MODE_CST)
    assert drive.state is S.FAULT  # the edge was consumed while reacting


def test_commands_in_fault_are_ignored_and_first_fault_is_kept():
    drive = _faulted_drive()
    drive.fault(0x7300, 'other')
    for word in (0x06, 0x07, 0x0F, 0x00, 0x02):
        drive.step(word, MODE_CST)
        assert drive.state is S.FAULT
    assert drive.fault_cause == 'command timeout'


@pytest.mark.parametrize('state', list(_PATH))
def test_torque_and_brake_gating_per_state(state):
    drive = _drive_in(state)
    enabled = state is S.OPERATION_ENABLED
    assert drive.torque_enabled is enabled
    # Quick stop active (option 6): the brake stays open while the torque ramps down.
    assert drive.brake_engaged is not (enabled or state is S.QUICK_STOP_ACTIVE)
    drive.quick_stop_done()
    assert drive.brake_engaged is not enabled


@pytest.mark.parametrize(('code', 'ramps', 'after'), [
    (0, False, S.SWITCH_ON_DISABLED), (1, True, S.SWITCH_ON_DISABLED),
    (2, True, S.SWITCH_ON_DISABLED), (3, False, S.SWITCH_ON_DISABLED),
    (4, False, S.SWITCH_ON_DISABLED), (5, True, S.QUICK_STOP_ACTIVE),
    (6, True, S.QUICK_STOP_ACTIVE), (7, False, S.QUICK_STOP_ACTIVE),
    (8, False, S.QUICK_STOP_ACTIVE)])
def test_quick_stop_follows_its_option_code(code, ramps, after):
    drive = Cia402Drive('joint4', quick_stop_option=code)
    drive.step(0x00, MODE_CST)
    for word in _PATH[S.OPERATION_ENABLED]:
        drive.step(word, MODE_CST)
    assert drive.step(0x02, MODE_CST) is S.QUICK_STOP_ACTIVE  # [11]
    assert drive.quick_stopping is ramps and drive.brake_engaged is not ramps
    if ramps:
        for _ in range(3):  # the ramp runs as long as the torque is not zero
            assert drive.step(0x02, MODE_CST) is S.QUICK_STOP_ACTIVE and drive.quick_stopping
        drive.quick_stop_done()
        assert drive.brake_engaged and not drive.quick_stopping
    assert [drive.step(0x02, MODE_CST) for _ in range(3)] == [after] * 3
    assert drive.brake_engaged and not drive.torque_enabled
    if after is S.QUICK_STOP_ACTIVE:
        assert drive.step(0x0F, MODE_CST) is S.OPERATION_ENABLED  # [16]


def test_leaving_quick_stop_active_ends_its_ramp():
    drive = _drive_in(S.QUICK_STOP_ACTIVE)
    assert drive.quick_stopping
    assert drive.step(0x00, MODE_CST) is S.SWITCH_ON_DISABLED  # [12] mid-ramp
    assert not drive.quick_stopping and drive.brake_engaged
    drive = _drive_in(S.QUICK_STOP_ACTIVE)
    drive.fault(FAULT_COMMAND_TIMEOUT, 'command timeout')
    assert not drive.quick_stopping and drive.brake_engaged


@pytest.mark.parametrize('code', [-1, 9, True, 6.0])
def test_quick_stop_option_code_must_be_0_to_8(code):
    with pytest.raises(ValueError, match='quick stop option code'):
        Cia402Drive('joint4', quick_stop_option=code)


def test_torque_only_in_cst_mode():
    drive = _drive_in(S.OPERATION_ENABLED)
    drive.step(0x0F, 8)  # cyclic synchronous position: not emulated, no torque
    assert drive.state is S.OPERATION_ENABLED
    assert drive.mode_display == 8 and not drive.torque_enabled
    drive.step(0x0F, MODE_CST)
    assert drive.torque_enabled


def test_statusword_patterns_identify_exactly_one_state():
    for state, word in itertools.product(State, range(0x80)):
        mask, value = STATUSWORD_PATTERN[state]
        others = [s for s, (m, v) in STATUSWORD_PATTERN.items() if word & m == v]
        if word & mask == value:
            assert others == [state]


def test_bad_controlword_and_mode_raise_value_error():
    drive = Cia402Drive('joint3')
    with pytest.raises(ValueError, match='joint3: controlword must be a uint16'):
        drive.step(0x10000, MODE_CST)
    with pytest.raises(ValueError, match='int8'):
        drive.step(0x06, 300)
    with pytest.raises(ValueError, match='fault_reaction_cycles'):
        Cia402Drive('j', fault_reaction_cycles=-1)
    with pytest.raises(ValueError, match='encodes no CiA 402 state'):
        state_from_statusword(0x0001)


def test_refusals_name_the_drive_and_the_value_exactly():
    drive = Cia402Drive('joint3')
    with pytest.raises(ValueError, match=r'^joint3: controlword must be a uint16, got 65536$'):
        drive.step(0x10000, MODE_CST)
    with pytest.raises(ValueError, match=r'^joint3: controlword must be a uint16, got -1$'):
        drive.step(-1, MODE_CST)
    with pytest.raises(ValueError, match=r'^joint3: modes of operation must be an int8, got 128$'):
        drive.step(0x06, 128)
    with pytest.raises(ValueError, match=r'^joint3: modes of operation must be an int8, got -129$'):
        drive.step(0x06, -129)
    # The range edges are accepted.
    drive.step(0xFFFF, 127)
    drive.step(0x0000, -128)
    with pytest.raises(ValueError, match=r'^j: fault_reaction_cycles must be an integer >= 0, '
                                         r'got -1$'):
        Cia402Drive('j', fault_reaction_cycles=-1)
    with pytest.raises(ValueError, match=r'^j: fault_reaction_cycles must be an integer >= 0, '
                                         r'got True$'):
        Cia402Drive('j', fault_reaction_cycles=True)
    with pytest.raises(ValueError, match=r'^j: fault_reaction_cycles must be an integer >= 0, '
                                         r'got 1\.0$'):
        Cia402Drive('j', fault_reaction_cycles=1.0)
    with pytest.raises(ValueError, match=r'^j: quick stop option code must be one of 0\.\.8, '
                                         r'got 9$'):
        Cia402Drive('j', quick_stop_option=9)
    with pytest.raises(ValueError, match=r'^statusword 0x0001 encodes no CiA 402 state$'):
        state_from_statusword(0x0001)
    assert Cia402Drive().name == 'drive'
    assert Cia402Drive().fault_reaction_cycles == 1 and Cia402Drive().quick_stop_option == 6
    for code in range(9):
        assert Cia402Drive('j', quick_stop_option=code).quick_stop_option == code


def test_a_settled_controlword_is_not_re_evaluated_until_something_changes():
    drive = _drive_in(S.SWITCHED_ON)
    assert not drive.holds(0x07, MODE_CST)  # the word that brought it here changed the state
    drive.step(0x07, MODE_CST)
    assert drive.holds(0x07, MODE_CST) and not drive.holds(0x07, 8) \
        and not drive.holds(0x0F, MODE_CST)
    drive.step(0x07, 8)                      # a new mode is evaluated
    assert drive.mode_display == 8
    drive.fault(FAULT_COMMAND_TIMEOUT, 'command timeout')
    assert not drive.holds(0x07, 8)
    assert drive.fault_code == FAULT_COMMAND_TIMEOUT and drive.fault_cause == 'command timeout'
    # In the automatic states a repeated word is evaluated every cycle.
    drive.step(0x07, 8)
    assert drive.state is S.FAULT_REACTION_ACTIVE and not drive.holds(0x07, 8)
    drive.step(0x07, 8)
    assert drive.state is S.FAULT
    drive.step(0x07, 8)
    assert drive.holds(0x07, 8)
    drive.step(0x87, 8)                      # the reset edge
    assert drive.state is S.SWITCH_ON_DISABLED
    assert drive.fault_code == 0 and drive.fault_cause == ''


def test_quick_stopping_reads_false_after_the_ramp_and_outside_quick_stop():
    drive = _drive_in(S.OPERATION_ENABLED)
    assert drive.quick_stopping is False
    drive.quick_stop_done()                  # not quick-stopping: nothing happens
    assert drive.state is S.OPERATION_ENABLED and drive.quick_stopping is False
    assert drive.step(0x02, MODE_CST) is S.QUICK_STOP_ACTIVE and drive.quick_stopping is True
    drive.quick_stop_done()
    assert drive.quick_stopping is False and drive.brake_engaged is True


def test_a_fresh_drive_is_not_ready_with_its_brake_closed_and_nothing_pending():
    drive = Cia402Drive('joint1')
    assert drive.state is S.NOT_READY_TO_SWITCH_ON and drive.mode_display == 0
    assert drive.statusword == 0x0000
    assert drive.quick_stopping is False and drive.brake_engaged is True
    assert (drive.fault_code, drive.fault_cause) == (0, '')
    assert not drive.torque_enabled and not drive.faulted
