"""CiA 402 (IEC 61800-7-201) power drive state machine of one servo drive.

The drive is commanded by the controlword (object 0x6040) and reports its state in the
statusword (0x6041). Device control commands are decoded from the controlword bits
(0 switch on, 1 enable voltage, 2 quick stop - active low, 3 enable operation, 7 fault reset)
under the standard's masks::

    command                     mask   value   e.g.
    Shutdown                    0x87   0x06    0x06
    Switch on / Disable op.     0x8F   0x07    0x07
    Enable operation            0x8F   0x0F    0x0F
    Disable voltage             0x82   0x00    0x00
    Quick stop                  0x86   0x02    0x02
    Fault reset                 rising edge 0 -> 1 of bit 7 (0x80)

The state transitions (the standard's numbers in brackets) are the rows of :data:`TRANSITIONS`;
a command that has no row for the current state is ignored, as the standard requires::

    Not ready to switch on --(automatic, first cycle) [1]--> Switch on disabled
    Switch on disabled --Shutdown [2]--> Ready to switch on
    Ready to switch on --Switch on [3]--> Switched on
    Ready to switch on --Enable operation [3+4]--> Operation enabled
    Ready to switch on --Disable voltage | Quick stop [7]--> Switch on disabled
    Switched on --Enable operation [4]--> Operation enabled
    Switched on --Shutdown [6]--> Ready to switch on
    Switched on --Disable voltage | Quick stop [10]--> Switch on disabled
    Operation enabled --Disable operation [5]--> Switched on
    Operation enabled --Shutdown [8]--> Ready to switch on
    Operation enabled --Disable voltage [9]--> Switch on disabled
    Operation enabled --Quick stop [11]--> Quick stop active
    Quick stop active --Disable voltage [12]--> Switch on disabled
    Quick stop active --Enable operation [16]--> Operation enabled
    any state --fault [13]--> Fault reaction active --(automatic) [14]--> Fault
    Fault --Fault reset edge [15]--> Switch on disabled

Quick stop [11] runs the quick stop function of the quick stop option code 0x605A
(:data:`QUICK_STOP_OPTIONS`); for a torque drive slowing down is a torque ramp to zero::

    code  stop                                         then
    0     disable drive function: torque off at once   Switch on disabled [12, automatic]
    1, 2  slow-down / quick-stop ramp: torque ramp      Switch on disabled [12, automatic]
    3, 4  current / voltage limit: torque off at once   Switch on disabled [12, automatic]
    5, 6  slow-down / quick-stop ramp: torque ramp      stay in Quick stop active
    7, 8  current / voltage limit: torque off at once   stay in Quick stop active

The ramp itself (its slope, the torque it starts from) is run by whoever applies the torque
(the bus), which calls :meth:`Cia402Drive.quick_stop_done` when the torque is zero; a code
without ramp is done in the cycle of [11]. From the cycle after the stop is done the drive is in
Switch on disabled (codes 0-4), or it stays in Quick stop active until the master sends Disable
voltage [12] or Enable operation [16] (codes 5-8; these leave a running ramp too). The fault
reaction stops the drive at once and lasts ``fault_reaction_cycles`` cycles, then the drive is
in Fault.

The holding brake follows the standard's automatic brake control: it is released in Operation
enabled and while a quick stop ramp still produces torque, and closes in every other state
(the fault reaction included). The target torque is used only in Operation enabled with modes
of operation display
(0x6061) = Cyclic synchronous torque (CST, 10); there statusword bit 12 reads 1, "drive follows
the command value" (the target torque is the torque loop's input), and 0 in every other state.

Fault codes are CiA 301 emergency error codes as reported in the error code object 0x603F.
"""
from __future__ import annotations

import enum
from typing import Final


class State(enum.Enum):
    """The eight CiA 402 power states."""

    NOT_READY_TO_SWITCH_ON = 'Not ready to switch on'
    SWITCH_ON_DISABLED = 'Switch on disabled'
    READY_TO_SWITCH_ON = 'Ready to switch on'
    SWITCHED_ON = 'Switched on'
    OPERATION_ENABLED = 'Operation enabled'
    QUICK_STOP_ACTIVE = 'Quick stop active'
    FAULT_REACTION_ACTIVE = 'Fault reaction active'
    FAULT = 'Fault'


class Command(enum.Enum):
    """Device control commands carried by the controlword (bit 7 low)."""

    SHUTDOWN = 'Shutdown'
    SWITCH_ON = 'Switch on / Disable operation'
    ENABLE_OPERATION = 'Enable operation'
    DISABLE_VOLTAGE = 'Disable voltage'
    QUICK_STOP = 'Quick stop'


#: Controlword values the master sends for each command (the canonical encodings).
CONTROLWORD: Final[dict[Command, int]] = {
    Command.SHUTDOWN: 0x06,
    Command.SWITCH_ON: 0x07,
    Command.ENABLE_OPERATION: 0x0F,
    Command.DISABLE_VOLTAGE: 0x00,
    Command.QUICK_STOP: 0x02,
}
CW_FAULT_RESET: Final = 0x80

# (mask, value) that identifies each command; the five patterns are mutually exclusive.
_COMMAND_PATTERNS: Final = (
    (Command.DISABLE_VOLTAGE, 0x82, 0x00),
    (Command.QUICK_STOP, 0x86, 0x02),
    (Command.SHUTDOWN, 0x87, 0x06),
    (Command.SWITCH_ON, 0x8F, 0x07),
    (Command.ENABLE_OPERATION, 0x8F, 0x0F),
)

#: Statusword pattern of each state: (mask, value) as in the standard.
STATUSWORD_PATTERN: Final[dict[State, tuple[int, int]]] = {
    State.NOT_READY_TO_SWITCH_ON: (0x4F, 0x00),
    State.SWITCH_ON_DISABLED: (0x4F, 0x40),
    State.READY_TO_SWITCH_ON: (0x6F, 0x21),
    State.SWITCHED_ON: (0x6F, 0x23),
    State.OPERATION_ENABLED: (0x6F, 0x27),
    State.QUICK_STOP_ACTIVE: (0x6F, 0x07),
    State.FAULT_REACTION_ACTIVE: (0x4F, 0x0F),
    State.FAULT: (0x4F, 0x08),
}

SW_VOLTAGE_ENABLED: Final = 1 << 4
SW_WARNING: Final = 1 << 7
SW_REMOTE: Final = 1 << 9
SW_INTERNAL_LIMIT_ACTIVE: Final = 1 << 11
#: Bit 12 in the cyclic synchronous modes: the drive follows the command value (its target
#: torque is the input of the torque loop); 0 while it ignores the target.
SW_DRIVE_FOLLOWS_COMMAND: Final = 1 << 12

# States in which the power stage is supplied (statusword bit 4).
_VOLTAGE_STATES: Final = frozenset({
    State.READY_TO_SWITCH_ON, State.SWITCHED_ON, State.OPERATION_ENABLED,
    State.QUICK_STOP_ACTIVE, State.FAULT_REACTION_ACTIVE,
})

#: Full statusword of each state: the pattern plus bit 4 voltage enabled and bit 9 remote.
STATUSWORD_VALUE: Final[dict[State, int]] = {
    state: value | (SW_VOLTAGE_ENABLED if state in _VOLTAGE_STATES else 0)
    | (SW_REMOTE if state is not State.NOT_READY_TO_SWITCH_ON else 0)
    for state, (_, value) in STATUSWORD_PATTERN.items()}

#: Transition table: (state, command) -> (next state, the standard's transition number).
TRANSITIONS: Final[dict[tuple[State, Command], tuple[State, str]]] = {
    (State.SWITCH_ON_DISABLED, Command.SHUTDOWN): (State.READY_TO_SWITCH_ON, '2'),
    (State.READY_TO_SWITCH_ON, Command.SWITCH_ON): (State.SWITCHED_ON, '3'),
    (State.READY_TO_SWITCH_ON, Command.ENABLE_OPERATION): (State.OPERATION_ENABLED, '3+4'),
    (State.READY_TO_SWITCH_ON, Command.DISABLE_VOLTAGE): (State.SWITCH_ON_DISABLED, '7'),
    (State.READY_TO_SWITCH_ON, Command.QUICK_STOP): (State.SWITCH_ON_DISABLED, '7'),
    (State.SWITCHED_ON, Command.ENABLE_OPERATION): (State.OPERATION_ENABLED, '4'),
    (State.SWITCHED_ON, Command.SHUTDOWN): (State.READY_TO_SWITCH_ON, '6'),
    (State.SWITCHED_ON, Command.DISABLE_VOLTAGE): (State.SWITCH_ON_DISABLED, '10'),
    (State.SWITCHED_ON, Command.QUICK_STOP): (State.SWITCH_ON_DISABLED, '10'),
    (State.OPERATION_ENABLED, Command.SWITCH_ON): (State.SWITCHED_ON, '5'),
    (State.OPERATION_ENABLED, Command.SHUTDOWN): (State.READY_TO_SWITCH_ON, '8'),
    (State.OPERATION_ENABLED, Command.DISABLE_VOLTAGE): (State.SWITCH_ON_DISABLED, '9'),
    (State.OPERATION_ENABLED, Command.QUICK_STOP): (State.QUICK_STOP_ACTIVE, '11'),
    (State.QUICK_STOP_ACTIVE, Command.DISABLE_VOLTAGE): (State.SWITCH_ON_DISABLED, '12'),
    (State.QUICK_STOP_ACTIVE, Command.ENABLE_OPERATION): (State.OPERATION_ENABLED, '16'),
}

# States the drive leaves without a command.
_AUTOMATIC_STATES: Final = frozenset({State.NOT_READY_TO_SWITCH_ON, State.FAULT_REACTION_ACTIVE})

#: Quick stop option code 0x605A -> (the torque ramps to zero, Switch on disabled afterwards);
#: the codes without a ramp remove the torque at once (see the module docstring).
QUICK_STOP_OPTIONS: Final[dict[int, tuple[bool, bool]]] = {
    0: (False, True), 1: (True, True), 2: (True, True), 3: (False, True), 4: (False, True),
    5: (True, False), 6: (True, False), 7: (False, False), 8: (False, False),
}

MODE_CST: Final = 10  # modes of operation 0x6060: cyclic synchronous torque

# CiA 301 emergency error codes (0x603F) of the faults the emulation raises.
FAULT_COMMAND_TIMEOUT: Final = 0x8250        # RPDO timeout: no new target torque in time
FAULT_NON_FINITE_TARGET: Final = 0xFF01      # device specific: invalid target torque
FAULT_DRIVE_DROPPED_OUT: Final = 0x8100      # communication, generic
FAULT_NON_FINITE_FEEDBACK: Final = 0x7300    # sensor, generic


def statusword(state: State, mode_display: int) -> int:
    """The statusword of a drive in ``state`` with modes of operation display
    ``mode_display``: :data:`STATUSWORD_VALUE`, plus bit 12 (:data:`SW_DRIVE_FOLLOWS_COMMAND`)
    when it applies its target torque (Operation enabled in CST)."""
    follows = state is State.OPERATION_ENABLED and mode_display == MODE_CST
    return STATUSWORD_VALUE[state] | (SW_DRIVE_FOLLOWS_COMMAND if follows else 0)


def decode_command(controlword: int) -> Command | None:
    """The device control command in ``controlword``, or None if it encodes none (e.g. bit 7
    set, which is the fault-reset bit and masks every other command)."""
    for command, mask, value in _COMMAND_PATTERNS:
        if controlword & mask == value:
            return command
    return None


def state_from_statusword(statusword: int) -> State:
    """The state a statusword reports (the inverse of :data:`STATUSWORD_PATTERN`)."""
    for state, (mask, value) in STATUSWORD_PATTERN.items():
        if statusword & mask == value:
            return state
    raise ValueError(f'statusword 0x{statusword:04X} encodes no CiA 402 state')


class Cia402Drive:
    """One drive's CiA 402 state machine, fault record and brake/torque gating.

    Call :meth:`step` once per bus cycle with the controlword and modes of operation the drive
    holds in its process data buffer (the last ones received: a drive re-evaluates its buffer
    every cycle, so a repeated controlword is harmless and produces no second fault-reset edge).
    :meth:`fault` is called by whoever detects a fault (watchdog, invalid data, lost drive)
    before that cycle's :meth:`step`; the statusword then shows Fault reaction active for
    ``fault_reaction_cycles`` cycles (0: Fault at once) and Fault afterwards.
    """

    def __init__(self, name: str = 'drive', fault_reaction_cycles: int = 1,
                 quick_stop_option: int = 6) -> None:
        if isinstance(fault_reaction_cycles, bool) or not isinstance(fault_reaction_cycles, int) \
                or fault_reaction_cycles < 0:
            raise ValueError(f'{name}: fault_reaction_cycles must be an integer >= 0, '
                             f'got {fault_reaction_cycles!r}')
        if isinstance(quick_stop_option, bool) or not isinstance(quick_stop_option, int) \
                or quick_stop_option not in QUICK_STOP_OPTIONS:
            raise ValueError(f'{name}: quick stop option code must be one of 0..8, '
                             f'got {quick_stop_option!r}')
        self.name = name
        self.fault_reaction_cycles = fault_reaction_cycles
        self.quick_stop_option = quick_stop_option
        #: The quick stop ramps the torque (else it removes it at once), see 0x605A.
        self.quick_stop_ramps, self._disable_after_stop = QUICK_STOP_OPTIONS[quick_stop_option]
        self.state = State.NOT_READY_TO_SWITCH_ON
        self.mode_display = 0
        self.fault_code = 0
        self.fault_cause = ''
        self._reaction_cycles_left = 0
        self._fault_reset_bit = False
        self._settled_controlword: int | None = None
        # In Quick stop active: the quick stop function still produces torque (ramp running).
        self._stopping = False
        # In Quick stop active: the stop is done and the option code disables the drive.
        self._disable_pending = False

    def step(self, controlword: int, mode_of_operation: int) -> State:
        """Advance one cycle with the buffered RxPDO; returns the new state.

        Raises ValueError if ``controlword`` is not a uint16 or ``mode_of_operation`` not an int8.
        """
        if controlword == self._settled_controlword and mode_of_operation == self.mode_display:
            return self.state  # already evaluated in this state without effect
        if not 0 <= controlword <= 0xFFFF:
            raise ValueError(f'{self.name}: controlword must be a uint16, got {controlword!r}')
        if not -128 <= mode_of_operation <= 127:
            raise ValueError(f'{self.name}: modes of operation must be an int8, '
                             f'got {mode_of_operation!r}')
        self.mode_display = int(mode_of_operation)
        reset_bit = bool(controlword & CW_FAULT_RESET)
        reset_edge = reset_bit and not self._fault_reset_bit
        self._fault_reset_bit = reset_bit
        state = self.state
        if state is State.NOT_READY_TO_SWITCH_ON:
            self.state = State.SWITCH_ON_DISABLED  # [1] self-test done
        elif state is State.FAULT_REACTION_ACTIVE:
            if self._reaction_cycles_left > 0:
                self._reaction_cycles_left -= 1
            else:
                self.state = State.FAULT  # [14]
        elif state is State.FAULT:
            if reset_edge:
                self.state = State.SWITCH_ON_DISABLED  # [15]
                self.fault_code = 0
                self.fault_cause = ''
        elif self._disable_pending:
            self.state = State.SWITCH_ON_DISABLED  # [12] the quick stop is done
        else:
            command = decode_command(int(controlword))
            if command is not None:
                self.state = TRANSITIONS.get((state, command), (state, ''))[0]
        if self.state is not state:
            # [11] starts the quick stop function: a ramp runs until quick_stop_done(), a stop
            # at once is done now.
            stops = self.state is State.QUICK_STOP_ACTIVE
            self._stopping = stops and self.quick_stop_ramps
            self._disable_pending = stops and not self.quick_stop_ramps \
                and self._disable_after_stop
        # A word that changed nothing changes nothing when repeated (no edge, no command row),
        # except where the drive moves on its own.
        settles = self.state is state and state not in _AUTOMATIC_STATES
        self._settled_controlword = int(controlword) if settles else None
        return self.state

    def quick_stop_done(self) -> None:
        """The quick stop ramp has brought the torque to zero: the brake closes now, and codes
        1 and 2 take the drive to Switch on disabled at the next :meth:`step`. (A code without
        ramp is done in the cycle of [11] itself.)"""
        if self.state is State.QUICK_STOP_ACTIVE and self._stopping:
            self._stopping = False
            self._disable_pending = self._disable_after_stop
            self._settled_controlword = None

    def holds(self, controlword: int, mode_of_operation: int) -> bool:
        """True when :meth:`step` with this buffer would change nothing: the drive already
        evaluated it in its current state without effect."""
        return controlword == self._settled_controlword \
            and mode_of_operation == self.mode_display

    def fault(self, code: int, cause: str) -> None:
        """Raise a fault [13]: Fault reaction active (torque off, brake closing), then Fault.

        A drive already reacting to or holding a fault keeps its first code and cause.
        """
        if self.state in (State.FAULT_REACTION_ACTIVE, State.FAULT):
            return
        self.state = State.FAULT_REACTION_ACTIVE
        self._settled_controlword = None
        self._stopping = self._disable_pending = False
        self.fault_code = int(code)
        self.fault_cause = cause
        # The step() of the cycle that raised the fault counts as the first reaction cycle.
        self._reaction_cycles_left = self.fault_reaction_cycles
        if self._reaction_cycles_left == 0:
            self.state = State.FAULT

    @property
    def statusword(self) -> int:
        """Statusword 0x6041: the state's pattern, bit 4 voltage enabled, bit 9 remote, bit 12
        drive follows the command value (Operation enabled in CST, see :func:`statusword`).

        Bits 7 (warning) and 11 (internal limit active) depend on the process data and are
        added by the bus (see :data:`SW_WARNING`, :data:`SW_INTERNAL_LIMIT_ACTIVE`).
        """
        return statusword(self.state, self.mode_display)

    @property
    def torque_enabled(self) -> bool:
        """True when the target torque is applied: Operation enabled in CST mode."""
        return self.state is State.OPERATION_ENABLED and self.mode_display == MODE_CST

    @property
    def quick_stopping(self) -> bool:
        """True in Quick stop active while the quick stop function still produces torque."""
        return self._stopping

    @property
    def brake_engaged(self) -> bool:
        """True when the holding brake is closed: every state but Operation enabled and a
        running quick stop ramp."""
        return self.state is not State.OPERATION_ENABLED and not self._stopping

    @property
    def faulted(self) -> bool:
        """True in Fault reaction active and Fault."""
        return self.state in (State.FAULT_REACTION_ACTIVE, State.FAULT)
