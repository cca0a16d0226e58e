"""The EtherCAT master's cyclic process data exchange with n CiA 402 torque drives.

One :class:`EthercatBus` owns the drives (:class:`~ecat_arm_core.cia402.Cia402Drive`), the
process data images (:mod:`ecat_arm_core.pdo`) and the master's device control. Per bus cycle
``k`` at time ``t_k`` its owner calls, in this order::

    q_m, v_m, tau_m, tau_s = bus.feedback(qm, vm, tau_m, tau_sensor)   # TxPDO, as the master
    ...                                                                # sees it (quantised)
    tau_applied = bus.exchange(t_k, command_nm, received)              # RxPDO, state machines
    ...                                                                # integrate with tau_applied

I/O delay: the target torque a frame writes in cycle ``k`` is latched by the drive at the SYNC0
of cycle ``k + d`` (``d = io_delay_cycles``, 0..4) and acts over ``[t_{k+d}, t_{k+d+1}]``:
:meth:`exchange` at ``t_k`` returns the target of cycle ``k - d``. Each drive keeps a FIFO of
the ``d`` targets in flight (what its RxPDO buffer held in each of the last ``d`` cycles; a
lost frame leaves the buffer, hence the FIFO entry, at the previous target). While a drive
does not produce torque (any state but Operation enabled in CST: enabling, quick stop, fault)
its FIFO holds the hold value 0, so the first ``d`` cycles after (re-)entering Operation
enabled apply zero torque and no target queued before it left Operation enabled is ever
applied. The controlword and the state machine are not delayed. ``d = 0``: the target acts in
the cycle it arrives.

Device control: :meth:`enable`, :meth:`disable` and :meth:`reset_faults` set the master's goal
and return at once; the master then writes the controlword sequence over the next cycles, one
step per cycle as it reads each drive's statusword back (as an EtherCAT master's CiA 402 driver
does)::

    enable:        Switch on disabled -0x06-> Ready -0x07-> Switched on -0x0F-> Operation enabled
    disable:       0x00 (Disable voltage) -> Switch on disabled
    reset_faults:  0x80 rising edge (after a 0x00 if bit 7 was high) -> Switch on disabled

so a freshly built bus reaches Operation enabled in the 4th :meth:`exchange` after
:meth:`enable` (the first cycle is the drives' power-up self-test) and a drive in Switch on
disabled in the 3rd. A faulted drive drops the enable goal (it is never re-enabled
automatically); after :meth:`reset_faults` it waits in Switch on disabled for :meth:`enable`.
Lost frames delay these sequences by the cycles lost.

Sync-manager watchdog of the EtherCAT slave controller (ESC): each slave is in AL state OP;
when no frame has written its output sync manager (SM2) for ``watchdog_timeout`` (lost frames;
in any CiA 402 state) it trips at the first cycle with ``t - t_last_write >= watchdog_timeout -
cycle_time/2``: the slave drops to SAFE-OP with the error flag, AL status code 0x001B (sync
manager watchdog), and its outputs go to their safe value, zero: controlword 0x0000 (Disable
voltage: Switch on disabled, torque off, brake closed) and target torque 0. In SAFE-OP the
frame still reads its inputs (working counter 1 instead of 3) but writes no outputs.
:meth:`reset_faults` acknowledges the error and requests OP again (at the next delivered frame);
:meth:`enable` is refused until then. Diagnostics: ``al_state``, ``al_status_code``,
``watchdog_trips``, ``cause`` ``'sync manager watchdog'``.

Faults the drives raise (CiA 301 code in 0x603F, cause text):

- ``0x8250 'command timeout'``: the drive's command timeout: a drive in Operation enabled got no
  new target torque for ``command_timeout`` (received false, e.g. its servo stopped sending, or
  frame lost; a master marks a fresh command, e.g. with the output cycle counter of controlword
  bits 5-6). It trips at the first cycle with ``t - t_last_command >= command_timeout -
  cycle_time/2``, i.e. within the timeout +- 1 cycle. In every other state the target is not
  used and the timer restarts. Diagnostics: ``command_timeouts``.
- ``0xFF01 'non-finite target torque'``: a received NaN/inf command (the master refuses to
  encode it; the drive faults, the other drives go on).
- ``0x8100 'drive dropped out'``: the ``dropout`` drive leaves the bus at its time; it no longer
  exchanges process data (working counter -3), cannot be reset, and its feedback freezes.
- ``0x7300 'non-finite feedback'``: a NaN/inf measurement handed to :meth:`feedback`.

A fault takes the drive through Fault reaction active (``fault_reaction_cycles`` cycles) to
Fault: torque zero and brake closed from the cycle the fault is raised.

Stop-all policy (``stop_all_on_fault``): when the master sees a drive fault (its statusword
reads Fault reaction active or Fault, or the drive dropped off the bus), it sends every other
drive it is enabling or holding enabled the Quick stop command (0x02) from the next cycle on:
Operation enabled -> Quick stop active [11], Ready to switch on / Switched on -> Switch on
disabled [7, 10]. The drives stay there, their diagnostics' ``cause`` reading e.g.
``'quick stop: joint4 faulted'``, until :meth:`enable` (after :meth:`reset_faults` of the
faulted drive): Quick stop active -0x00-> Switch on disabled, then the enable sequence. The one
cycle between the fault and the others' stop is the master's reaction time (it reads the
statusword in one frame and answers in the next).

Quick stop (option code ``quick_stop_option``, 0x605A, see :mod:`ecat_arm_core.cia402`): a
code with a ramp takes the torque from what the drive applied in its last cycle of Operation
enabled to zero by ``quick_stop_slope`` per mille of rated torque per second (the torque slope
0x6087; ``inf``: at once), one step per cycle starting with the cycle of [11], brake open; the
cycle the torque reaches zero the brake closes. Codes 1, 2 then go to Switch on disabled, 5, 6
stay in Quick stop active; the codes without ramp remove the torque in the cycle of [11].

Frame loss: each cycle the whole frame is lost with probability ``frame_loss``, drawn from
``rng`` only (one uniform draw per cycle when ``frame_loss > 0``; same generator state, same
loss pattern). A lost frame delivers nothing: no drive gets the new controlword or target (they
keep what they hold, as on a working-counter error), the master keeps its previous statusword
and the next :meth:`feedback` returns the previous input image.
"""
from __future__ import annotations

import collections
import enum
import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike

from ecat_arm_core.cia402 import (
    CONTROLWORD,
    CW_FAULT_RESET,
    FAULT_COMMAND_TIMEOUT,
    FAULT_DRIVE_DROPPED_OUT,
    FAULT_NON_FINITE_FEEDBACK,
    FAULT_NON_FINITE_TARGET,
    MODE_CST,
    SW_INTERNAL_LIMIT_ACTIVE,
    SW_WARNING,
    Cia402Drive,
    Command,
    State,
    statusword,
)
from ecat_arm_core.parameters import joint_names
from ecat_arm_core.pdo import TXPDO, PdoScaling, rint, rxpdo_image, txpdo_image

#: Working counter of one drive that exchanged its process data (LRW: +1 read, +2 write).
WKC_PER_DRIVE = 3
#: ... of a drive in SAFE-OP: it reads its inputs and writes no outputs.
WKC_READ_ONLY = 1
#: AL status code of the sync-manager watchdog (ETG.1000.6).
AL_STATUS_SM_WATCHDOG = 0x001B
#: Max torque 0x6072 of a drive unless set: the rated torque (1000 per mille).
RATED_PERMILLE = 1000
#: The cause text of each fault code the drives raise (diagnostics' ``fault_cause``).
FAULT_CAUSES = {
    FAULT_COMMAND_TIMEOUT: 'command timeout',
    FAULT_NON_FINITE_TARGET: 'non-finite target torque',
    FAULT_DRIVE_DROPPED_OUT: 'drive dropped out',
    FAULT_NON_FINITE_FEEDBACK: 'non-finite feedback',
}
#: The longest I/O delay the bus models (cycles between a frame and the SYNC0 that applies it).
MAX_IO_DELAY_CYCLES = 4


class Goal(enum.Enum):
    """What the master's device control drives a drive towards."""

    DISABLED = 'disabled'
    ENABLED = 'enabled'
    RESET = 'reset'
    QUICK_STOP = 'quick stop'


# Module-level names of the members the cycle compares against (cheaper than attribute lookups).
_ENABLED = Goal.ENABLED
_OPERATION_ENABLED = State.OPERATION_ENABLED
_FAULT_REACTION_ACTIVE = State.FAULT_REACTION_ACTIVE
_FAULT = State.FAULT


# The controlword the master writes to bring a drive one step closer to Operation enabled.
_ENABLE_STEP = {
    State.NOT_READY_TO_SWITCH_ON: 0x00,
    State.SWITCH_ON_DISABLED: 0x06,
    State.READY_TO_SWITCH_ON: 0x07,
    State.SWITCHED_ON: 0x0F,
    State.OPERATION_ENABLED: 0x0F,
    State.QUICK_STOP_ACTIVE: 0x00,
}
_FAULTED = (State.FAULT_REACTION_ACTIVE, State.FAULT)


def next_controlword(goal: Goal, seen: State, last: int) -> tuple[int, Goal]:
    """The master's CiA 402 device control, one step per cycle: the controlword it writes to a
    drive whose last statusword read ``seen``, towards ``goal`` (``last``: the controlword it
    wrote before), and the goal from then on (a reset is done in Switch on disabled; a faulted
    drive drops the enable goal: it is never re-enabled automatically)."""
    if goal is Goal.RESET:
        if seen is State.FAULT:
            return (0x00 if last & CW_FAULT_RESET else CW_FAULT_RESET), goal
        if seen is State.SWITCH_ON_DISABLED:  # reset done (the fault may be unseen yet)
            return 0x00, Goal.DISABLED
        return 0x00, goal
    if goal is Goal.ENABLED:
        if seen in _FAULTED:
            return 0x00, Goal.DISABLED
        return _ENABLE_STEP[seen], goal
    if goal is Goal.QUICK_STOP:
        return CONTROLWORD[Command.QUICK_STOP], goal
    return 0x00, goal


def stop_all(goals: list[Goal], eligible: Sequence[bool]) -> list[int]:
    """The master's stop-all policy after it saw a drive fault: every drive it is enabling or
    holding enabled that is ``eligible`` (not faulted, its slave in OP) gets the Quick stop
    command from the next cycle on (brake closes, torque zero). Changes ``goals`` in place;
    returns the drives it stopped."""
    stopped = [i for i, (goal, ok) in enumerate(zip(goals, eligible, strict=True))
               if goal is Goal.ENABLED and ok]
    for i in stopped:
        goals[i] = Goal.QUICK_STOP
    return stopped


def encode_target(x: float, fields: tuple[float, float, float],
                  max_torque: float) -> tuple[float, bool]:
    """A finite command ``x`` (Nm) as the master writes it into target torque 0x6071: per mille
    of rated torque, ``k = rint(x / step)`` of ``x`` saturated to the int16 range ``fields`` =
    (step, low, high) (``PdoScaling.torque_fields``); and whether the drive will limit it
    (beyond +-``max_torque`` per mille, 0x6072)."""
    step, low, high = fields
    target = rint((low if x < low else high if x > high else x) / step)
    return target, not -max_torque <= target <= max_torque


def enable_reply(blocked: list[str], n: int, already: bool) -> tuple[bool, str]:
    """The answer to ``enable`` (the service's): refused while drives are ``blocked`` (faulted,
    their slave not in OP; each named with why), else accepted for all ``n``."""
    if blocked:
        return False, f'not enabled: {", ".join(blocked)}; reset faults first'
    if already:
        return True, f'all {n} drives already in Operation enabled'
    return True, f'enabling {n} drives: Operation enabled within 4 bus cycles'


def disable_reply(n: int) -> tuple[bool, str]:
    """The answer to ``disable``."""
    return True, f'disabling {n} drives: Switch on disabled at the next bus cycle'


def reset_reply(unreachable: list[str], resetting: list[str]) -> tuple[bool, str]:
    """The answer to ``reset_faults``: refused for drives off the bus, the others reset."""
    names = ', '.join(resetting)
    if unreachable:
        return False, (f'{", ".join(unreachable)}: drive dropped out (not on the bus), '
                       f'cannot reset' + (f'; resetting {names}' if resetting else ''))
    if not resetting:
        return True, 'no drive in fault'
    return True, f'resetting {names}: Switch on disabled after the fault reaction'


def _check_array(name: str, value: ArrayLike, n: int, dtype: type = float) -> np.ndarray:
    array: np.ndarray = np.asarray(value, dtype=dtype)
    if array.shape != (n,):
        raise ValueError(f'{name} must have shape ({n},), got {array.shape}')
    return array


class EthercatBus:
    """Master, frame and drives of an n-axis EtherCAT torque bus (see the module docstring).

    Parameters: ``rated_torque`` (n,) Nm (0x6076, the 1000 per mille of the torque objects),
    ``max_torque`` (n,) per mille of rated (0x6072, default 1000: the drive limits the target
    it applies to +-max torque), ``cycle_time`` h in s, ``encoder_resolution`` increments per
    revolution, ``torque_sensor_resolution`` Nm per count, ``watchdog_timeout`` s (the ESC's
    sync-manager watchdog), ``command_timeout`` s (the drives'), ``frame_loss``
    probability per cycle, ``rng`` the generator of frame losses (default
    ``np.random.default_rng(0)``; pass a dedicated one so other random draws do not shift the
    loss pattern), ``dropout`` ``(drive index, time s)`` or None, ``names`` of the drives
    (default joint1..jointN), ``fault_reaction_cycles`` per fault, ``stop_all_on_fault`` the
    master's stop-all policy, ``io_delay_cycles`` the cycles between a frame and the SYNC0 at
    which the drive applies its target (see the module docstring).

    ``drives`` are the :class:`Cia402Drive` objects (read their state; change it only through
    the bus). ``cycles``, ``lost_frames``, ``working_counter`` (last cycle) and
    ``expected_working_counter`` (3 per drive) are bus-wide counters.
    """

    def __init__(self, rated_torque: ArrayLike, cycle_time: float, *,
                 encoder_resolution: int = 2**19, torque_sensor_resolution: float = 0.01,
                 watchdog_timeout: float = 0.1, command_timeout: float = 0.01,
                 frame_loss: float = 0.0,
                 rng: np.random.Generator | None = None,
                 dropout: tuple[int, float] | None = None, names: Sequence[str] | None = None,
                 fault_reaction_cycles: int = 1, stop_all_on_fault: bool = False,
                 io_delay_cycles: int = 0, max_torque: ArrayLike | None = None,
                 quick_stop_option: int = 6, quick_stop_slope: float = math.inf) -> None:
        self.scaling = PdoScaling(rated_torque, encoder_resolution, torque_sensor_resolution)
        n = self.scaling.size
        limits = np.full(n, float(RATED_PERMILLE)) if max_torque is None \
            else np.asarray(max_torque, dtype=float)
        if limits.shape != (n,) or not np.all((limits >= 1) & (limits <= 32767)) \
                or not np.array_equal(limits, np.rint(limits)):
            raise ValueError(f'max_torque must be {n} whole per mille values in 1..32767, '
                             f'got {max_torque!r}')
        #: Max torque 0x6072 per drive, per mille of rated (integral floats).
        self.max_torque: tuple[float, ...] = tuple(limits.tolist())
        # Inside +-this no drive limits its target (the steady cycle's one comparison).
        self._common_limit = min(self.max_torque)
        if isinstance(cycle_time, bool) or not isinstance(cycle_time, (int, float)) \
                or not (math.isfinite(cycle_time) and cycle_time > 0.0):
            raise ValueError(f'cycle_time must be finite and > 0 s, got {cycle_time!r}')
        for name, timeout in (('watchdog_timeout', watchdog_timeout),
                              ('command_timeout', command_timeout)):
            if isinstance(timeout, bool) or not isinstance(timeout, (int, float)) \
                    or not (math.isfinite(timeout) and timeout >= 2.0 * cycle_time):
                raise ValueError(f'{name} must be finite and at least two cycles '
                                 f'({2.0 * cycle_time:g} s), got {timeout!r}')
        names = tuple(joint_names(n)) if names is None else tuple(names)
        if len(names) != n or len(set(names)) != n:
            raise ValueError(f'names must be {n} distinct names, got {list(names)}')
        if dropout is not None:
            index, at = dropout
            if isinstance(index, bool) or not isinstance(index, (int, np.integer)) \
                    or not 0 <= index < n or not math.isfinite(at):
                raise ValueError(f'dropout must be (drive index in 0..{n - 1}, finite time), '
                                 f'got {dropout!r}')
            dropout = (int(index), float(at))
        if isinstance(io_delay_cycles, bool) or not isinstance(io_delay_cycles, int) \
                or not 0 <= io_delay_cycles <= MAX_IO_DELAY_CYCLES:
            raise ValueError(f'io_delay_cycles must be an integer in 0..{MAX_IO_DELAY_CYCLES}, '
                             f'got {io_delay_cycles!r}')
        self.io_delay_cycles = io_delay_cycles
        if isinstance(quick_stop_slope, bool) or not isinstance(quick_stop_slope, (int, float)) \
                or not quick_stop_slope > 0.0:
            raise ValueError(f'quick_stop_slope must be > 0 per mille per second (inf: at once), '
                             f'got {quick_stop_slope!r}')
        # The quick stop ramp's step per cycle, per mille of rated torque.
        self._ramp_step = float(quick_stop_slope) * float(cycle_time)
        if not isinstance(stop_all_on_fault, bool):
            raise ValueError(f'stop_all_on_fault must be a bool, got {stop_all_on_fault!r}')
        self.stop_all_on_fault = stop_all_on_fault
        self.cycle_time = float(cycle_time)
        self.watchdog_timeout = float(watchdog_timeout)
        self.command_timeout = float(command_timeout)
        self.frame_loss = frame_loss
        self.names = names
        self.drives = tuple(Cia402Drive(name, fault_reaction_cycles, quick_stop_option)
                            for name in names)
        self._rng = np.random.default_rng(0) if rng is None else rng
        self._dropout = dropout
        self._watchdog_after = self.watchdog_timeout - 0.5 * self.cycle_time
        self._command_after = self.command_timeout - 0.5 * self.cycle_time
        self._goal = [Goal.DISABLED] * n
        # Set after a cycle in which every drive stayed enabled and delivered (see _steady_cycle).
        self._steady = False
        # The last diagnostics, valid until something they show may change (None: rebuild).
        self._diagnostics: list[dict] | None = None
        # What the diagnostics show, as of diagnostics_version (None: may have changed since).
        self._signature: tuple | None = None
        self._last_signature: tuple = ()
        self._diagnostics_version = 0
        self._stop_cause = [''] * n  # why the master quick-stopped a drive (stop_all_on_fault)
        # Output image of the master and what each drive holds (mode is always CST).
        self._master_controlword = [0] * n
        self._master_target: list[float] = [0.0] * n  # per mille (integral)
        self._drive_controlword = [0] * n
        self._drive_target: list[float] = [0.0] * n
        self._drive_mode = [MODE_CST] * n  # modes of operation 0x6060 in the buffer
        # What each drive applied in the last cycle and its quick stop ramp (per mille).
        self._last_applied: list[float] = [0.0] * n
        self._ramp = [0.0] * n
        # Targets in flight, oldest first: row j is latched j + 1 cycles from now (per mille).
        self._in_flight: collections.deque[list[float]] = collections.deque(
            [0.0] * n for _ in range(io_delay_cycles))
        # What the master last read back: state (from the statusword) and measurements.
        self._seen_state = [State.NOT_READY_TO_SWITCH_ON] * n
        self._seen_flags = [0] * n
        self._seen_mode = [0] * n   # modes of operation display 0x6061
        self._seen_error = [0] * n  # error code 0x603F
        # The master's input image, decoded: position, velocity, torque, sensor (None before the
        # first feedback).
        self._inputs: list[list[float]] | None = None
        self._inputs_fresh = [True] * n
        self._on_bus = [True] * n
        self._last_command_t = [0.0] * n
        # ESC per slave: in OP (else SAFE-OP with the error flag), its AL status code, when a
        # frame last wrote its outputs (None before the first cycle), an acknowledge pending.
        self._al_op = [True] * n
        self._al_status_code = [0] * n
        self._last_output_t: list[float] | None = None
        self._al_acknowledge = [False] * n
        self._flags = [0] * n   # statusword bits 7 and 11 of the last cycle
        self._t_last: float | None = None
        self.cycles = 0
        self.lost_frames = 0
        self.working_counter = 0
        self.expected_working_counter = WKC_PER_DRIVE * n
        self._wkc = [0] * n
        self._missed = [0] * n
        self._clamped = [0] * n
        self._rejected = [0] * n
        self._watchdog_trips = [0] * n
        self._command_timeouts = [0] * n

    @property
    def size(self) -> int:
        return len(self.drives)

    @property
    def steady(self) -> bool:
        """True while the bus is in its steady state: every drive on the bus and held in
        Operation enabled (CST) by the master, the last frame delivered."""
        return self._steady

    @property
    def frame_loss(self) -> float:
        """Probability that a cycle's frame is lost (settable at run time, 0..1)."""
        return self._frame_loss

    @frame_loss.setter
    def frame_loss(self, value: float) -> None:
        if isinstance(value, bool) or not isinstance(value, (int, float)) \
                or not (math.isfinite(value) and 0.0 <= value <= 1.0):
            raise ValueError(f'frame_loss must be a probability in [0, 1], got {value!r}')
        self._frame_loss = float(value)

    def draw_frame_loss(self) -> bool:
        """Whether this cycle's frame is lost: one uniform draw from the bus's generator when
        ``frame_loss > 0`` (none otherwise, so the pattern depends only on the cycles drawn)."""
        return self._frame_loss > 0.0 and bool(self._rng.random() < self._frame_loss)

    def set_max_torque(self, i: int, permille: int) -> None:
        """Max torque 0x6072 of drive i (per mille of rated, 1..32767), from the next cycle."""
        if isinstance(permille, bool) or not isinstance(permille, int) \
                or not 1 <= permille <= 32767:
            raise ValueError(f'max torque must be a whole per mille value in 1..32767, '
                             f'got {permille!r}')
        limits = list(self.max_torque)
        limits[i] = float(permille)
        self.max_torque = tuple(limits)
        self._common_limit = min(limits)

    # -- device control --------------------------------------------------------------------

    def enable(self) -> tuple[bool, str]:
        """Request Operation enabled for every drive (refused while any drive is faulted or its
        slave is in SAFE-OP after a sync-manager watchdog)."""
        faulted = [f'{d.name} in {d.state.value} ({d.fault_cause})' for d in self.drives
                   if d.faulted]
        faulted += [f'{name} in SAFE-OP (AL status 0x{code:04X})' for name, code, op in zip(
            self.names, self._al_status_code, self._al_op, strict=True) if not op]
        if faulted:
            return enable_reply(faulted, self.size, False)
        self._goal = [Goal.ENABLED] * self.size
        self._steady = False
        self._invalidate()
        self._stop_cause = [''] * self.size
        return enable_reply([], self.size,
                            all(d.state is State.OPERATION_ENABLED for d in self.drives))

    def disable(self) -> tuple[bool, str]:
        """Request Switch on disabled (Disable voltage) for every drive; brakes close."""
        self._goal = [Goal.RESET if g is Goal.RESET else Goal.DISABLED for g in self._goal]
        self._steady = False
        self._invalidate()
        self._stop_cause = [''] * self.size
        return disable_reply(self.size)

    def reset_faults(self) -> tuple[bool, str]:
        """Reset every faulted drive that is on the bus (rising edge of controlword bit 7) and
        acknowledge the AL error of every slave in SAFE-OP (back to OP at the next frame)."""
        unreachable = [d.name for d, on in zip(self.drives, self._on_bus, strict=True) if not on]
        resetting = [i for i, d in enumerate(self.drives) if d.faulted and self._on_bus[i]]
        for i in resetting:
            self._goal[i] = Goal.RESET
        acknowledging = [i for i, op in enumerate(self._al_op) if not op and self._on_bus[i]]
        for i in acknowledging:
            self._al_acknowledge[i] = True
        resetting = sorted(set(resetting) | set(acknowledging))
        self._steady = False
        self._invalidate()
        return reset_reply(unreachable, [self.names[i] for i in resetting])

    def _controlword(self, i: int, seen: State) -> int:
        """The controlword the master writes to drive i this cycle, from its last statusword."""
        word, self._goal[i] = next_controlword(self._goal[i], seen, self._master_controlword[i])
        return word

    # -- the cycle -------------------------------------------------------------------------

    def exchange(self, t: float, command_nm: ArrayLike,
                 received: ArrayLike | None = None) -> np.ndarray:
        """One bus cycle at time ``t``; returns the motor torque each drive applies, Nm (n,).

        ``command_nm`` (n,) are the target torques of this cycle, used for the drives with
        ``received[i]`` true (default: all); the others keep their previous target (zero when
        they are not in Operation enabled). A finite command is encoded to per mille
        (saturating at the int16 range); the drive limits it to +-max torque (0x6072, per mille
        of rated) and raises statusword bit 11 when the target it latches is limited; a command
        beyond the max torque is counted in ``clamped_commands``. A non-finite received command is
        not sent: the target becomes 0 and the drive faults. The applied torque is the target
        the drive latches this cycle (the one its buffer held ``io_delay_cycles`` cycles ago),
        limited and quantised to 1 per mille of rated torque, and 0 unless the drive is in
        Operation enabled in CST mode. ``t`` must increase from call to call.
        """
        n = self.size
        command = _check_array('command_nm', command_nm, n).tolist()
        fresh = None if received is None else \
            _check_array('received', received, n, dtype=bool).tolist()
        return np.array(self.exchange_lists(t, command, fresh))

    def exchange_lists(self, t: float, command_nm: list[float],
                       received: list[bool] | None = None) -> list[float]:
        """:meth:`exchange` on plain lists of n values (the per-cycle path of the hardware)."""
        n = len(self.drives)
        if len(command_nm) != n or (received is not None and len(received) != n):
            raise ValueError(f'command_nm and received must have {n} values each')
        t = float(t)
        # A drive the master sees faulted this cycle (stop_all_on_fault): the dropout's first.
        culprit = self._start_cycle(t)
        if self._last_output_t is None:  # the frame that brought the slaves to OP wrote them
            self._last_output_t = [t] * n
        drives = self.drives

        lost = self.draw_frame_loss()
        self.lost_frames += lost
        # Steady holds every drive in Operation enabled: a drive faults only through the bus,
        # which then clears it (here below, or in feedback).
        if self._steady and not lost and culprit < 0 \
                and (received is None or all(received)) and math.isfinite(sum(command_nm)):
            return self._steady_cycle(t, command_nm)
        self._invalidate()
        goals = self._goal
        seen_states = self._seen_state
        master_target = self._master_target
        drive_controlword = self._drive_controlword
        drive_target = self._drive_target
        last_output_t = self._last_output_t
        al_op = self._al_op
        al_acknowledge = self._al_acknowledge
        flags = self._flags
        seen_flags = self._seen_flags
        master_controlword = self._master_controlword
        on_bus = self._on_bus
        wkc = self._wkc
        inputs_fresh = self._inputs_fresh
        fresh_all = [True] * n if received is None else received
        torque_fields = self.scaling.torque_fields
        isfinite = math.isfinite
        applied = [0.0] * n
        delay = self.io_delay_cycles
        in_flight = self._in_flight
        max_torque = self.max_torque
        entering = [0.0] * n  # the FIFO row this cycle's buffers enter (delay > 0)
        wkc_total = 0
        for i, drive in enumerate(drives):
            # Master side: controlword from the last statusword read, target from the command.
            seen = seen_states[i]
            word = 0x0F if goals[i] is _ENABLED and seen is _OPERATION_ENABLED \
                else self._controlword(i, seen)
            master_controlword[i] = word
            fresh = fresh_all[i]
            x = command_nm[i]
            accepted = fresh and isfinite(x)
            if accepted:
                master_target[i], clamped = encode_target(x, torque_fields[i], max_torque[i])
                self._clamped[i] += clamped
            elif fresh:
                self._rejected[i] += 1
                master_target[i] = 0
                drive.fault(FAULT_NON_FINITE_TARGET, FAULT_CAUSES[FAULT_NON_FINITE_TARGET])
            elif seen is not _OPERATION_ENABLED:
                master_target[i] = 0

            # The frame reaches the drives on the bus unless it is lost; it writes the outputs
            # of the slaves in OP.
            delivered = on_bus[i] and not lost
            if delivered and al_acknowledge[i]:  # the master acknowledged: SAFE-OP -> OP
                al_acknowledge[i] = False
                al_op[i] = True
                self._al_status_code[i] = 0
            outputs = delivered and al_op[i]
            if outputs:
                drive_controlword[i] = word
                drive_target[i] = master_target[i]
                last_output_t[i] = t
            elif al_op[i] and on_bus[i] and t - last_output_t[i] >= self._watchdog_after:
                # The ESC's sync-manager watchdog: SAFE-OP + error, outputs to their safe value.
                al_op[i] = False
                self._al_status_code[i] = AL_STATUS_SM_WATCHDOG
                self._watchdog_trips[i] += 1
                goals[i] = Goal.DISABLED  # never re-enabled without reset_faults and enable
                drive_controlword[i] = 0
                drive_target[i] = 0.0
                if culprit < 0:
                    culprit = i
            state, applied[i] = self._drive_step(i, t, accepted and outputs, al_op[i], entering)
            if delivered:
                seen_states[i] = state
                seen_flags[i] = flags[i]
                self._seen_mode[i] = drive.mode_display
                self._seen_error[i] = drive.fault_code
                wkc_total += WKC_PER_DRIVE if outputs else WKC_READ_ONLY
                if culprit < 0 and (state is _FAULT_REACTION_ACTIVE or state is _FAULT):
                    culprit = i
            wkc[i] = WKC_PER_DRIVE if outputs else WKC_READ_ONLY if delivered else 0
            inputs_fresh[i] = delivered
        if delay:
            in_flight.popleft()
            in_flight.append(entering)
        self._last_applied = applied
        self.working_counter = wkc_total
        if culprit >= 0 and self.stop_all_on_fault and _ENABLED in goals:
            self._quick_stop_all(culprit)
        self._steady = not lost and all(g is _ENABLED for g in goals) and all(on_bus) \
            and all(d.state is _OPERATION_ENABLED and d.holds(0x0F, MODE_CST) for d in drives)
        return self.scaling.counts_to_torque(applied)

    def exchange_outputs(self, t: float, buffers: Sequence[tuple[int, int, float] | None],
                         fresh: Sequence[bool], op: Sequence[bool]) -> list[float]:
        """The drives' side of a cycle whose master and ESCs are outside this object (the
        EtherCAT wire, :mod:`ecat_arm_core.drive_slave`); returns the torque each drive applies,
        Nm, as :meth:`exchange` does.

        Per drive: ``buffers[i]`` the (controlword, modes of operation, target torque per mille)
        the frame wrote into
        its RxPDO buffer, None if no frame wrote it this cycle (the buffer keeps what it holds);
        ``fresh[i]`` the target is a new command (the master's command counter moved);
        ``op[i]`` its ESC is in OP without error (else the outputs are at their safe value,
        zero). Then the same drive cycle as :meth:`exchange`: command timeout, state machine,
        I/O delay, max torque, quick stop. ``dropout`` applies as there; the master, the frame
        loss and the sync-manager watchdog are the wire's.
        """
        n = len(self.drives)
        if not len(buffers) == len(fresh) == len(op) == n:
            raise ValueError(f'buffers, fresh and op must have {n} values each')
        t = float(t)
        self._start_cycle(t)
        self._invalidate()
        applied = [0.0] * n
        entering = [0.0] * n
        for i in range(n):
            buffer = buffers[i]
            if not op[i]:
                self._drive_controlword[i] = 0
                self._drive_target[i] = 0.0
            elif buffer is not None:
                self._drive_controlword[i], self._drive_mode[i], self._drive_target[i] = buffer
            self._al_op[i] = bool(op[i])
            _, applied[i] = self._drive_step(
                i, t, bool(op[i]) and buffer is not None and bool(fresh[i]), bool(op[i]),
                entering)
        if self.io_delay_cycles:
            self._in_flight.popleft()
            self._in_flight.append(entering)
        self._last_applied = applied
        return self.scaling.counts_to_torque(applied)

    def drive_inputs(self, position: Sequence[float], velocity: Sequence[float],
                     torque: Sequence[float], sensor: Sequence[float]) -> list[bytes]:
        """Each drive's TxPDO as it writes it (the wire's input data): its own statusword (with
        bits 7 and 11), modes of operation display and error code, and the measurements given
        (rad, rad/s, Nm, Nm; :meth:`feedback_lists` values) as their counts."""
        scaling = self.scaling
        counts = zip(scaling.angle_to_counts(position), scaling.angle_to_counts(velocity),
                     scaling.torque_to_counts(torque), scaling.sensor_torque_to_counts(sensor))
        return [TXPDO.pack(d.statusword | f, d.mode_display, int(p), int(v), int(k), int(c),
                           d.fault_code)
                for d, f, (p, v, k, c) in zip(self.drives, self._flags, counts, strict=True)]

    @property
    def on_bus(self) -> tuple[bool, ...]:
        """Per drive: still on the bus (not dropped out)."""
        return tuple(self._on_bus)

    def _start_cycle(self, t: float) -> int:
        """The cycle's time (finite, increasing: ValueError otherwise) and count, and the
        dropout when its time has come: returns the drive that dropped out now, else -1."""
        if not math.isfinite(t) or (self._t_last is not None and t <= self._t_last):
            raise ValueError(f'bus time must be finite and increasing, got t={t!r} after '
                             f'{self._t_last!r}')
        self._t_last = t
        self.cycles += 1
        if self._dropout is None or not self._on_bus[self._dropout[0]] \
                or t < self._dropout[1]:
            return -1
        i = self._dropout[0]
        self._on_bus[i] = False
        self.drives[i].fault(FAULT_DRIVE_DROPPED_OUT, FAULT_CAUSES[FAULT_DRIVE_DROPPED_OUT])
        return i

    def _drive_step(self, i: int, t: float, new_command: bool, al_op: bool,
                    entering: list[float]) -> tuple[State, float]:
        """Drive i's side of a cycle with its RxPDO buffer as the frame left it: the command
        timeout, the state machine, the target it latches (I/O delay FIFO; this cycle's buffer
        goes into ``entering``), the max torque limit, statusword bits 7 and 11 and the quick
        stop ramp. Returns the new state and the torque applied (per mille)."""
        drive = self.drives[i]
        was_enabled = drive.state is _OPERATION_ENABLED
        starved = was_enabled and not new_command and al_op
        if new_command:
            self._last_command_t[i] = t
        elif starved:
            self._missed[i] += 1
            if t - self._last_command_t[i] >= self._command_after:
                self._command_timeouts[i] += 1
                drive.fault(FAULT_COMMAND_TIMEOUT, FAULT_CAUSES[FAULT_COMMAND_TIMEOUT])

        state = drive.step(self._drive_controlword[i], self._drive_mode[i])
        enabled = state is _OPERATION_ENABLED
        if not (was_enabled and enabled):
            self._last_command_t[i] = t  # the window opens on entering Operation enabled

        torque_on = enabled and drive.mode_display == MODE_CST
        if not self.io_delay_cycles:
            held = self._drive_target[i]
        elif torque_on:
            held = self._in_flight[0][i]  # latched now: the buffer of `delay` cycles ago
            entering[i] = self._drive_target[i]
        else:  # no torque: nothing in flight survives (the FIFO holds the hold value 0)
            held = 0.0
            for row in self._in_flight:
                row[i] = 0.0
        high = self.max_torque[i]
        limited = -high if held < -high else high if held > high else held
        self._flags[i] = (SW_WARNING if starved else 0) \
            | (SW_INTERNAL_LIMIT_ACTIVE if torque_on and limited != held else 0)
        applied = 0.0
        if torque_on:
            applied = limited
        elif drive.quick_stopping:  # the torque ramps to zero from what it applied last
            ramp = self._last_applied[i] if was_enabled else self._ramp[i]
            down = self._ramp_step
            ramp = ramp - down if ramp > down else ramp + down if ramp < -down else 0.0
            self._ramp[i] = ramp
            applied = rint(ramp)
            if ramp == 0.0:
                drive.quick_stop_done()
        return state, applied

    def _steady_cycle(self, t: float, command_nm: list[float]) -> list[float]:
        """The cycle of the loop above when nothing but the targets changes: every drive on
        the bus, enabled and held there by the master (its 0x0F changes nothing), every
        command received and finite, the frame delivered. Same effect, list-wise (the inputs
        stay fresh: the cycle that entered the steady state delivered to every drive)."""
        scaling = self.scaling
        low, high = scaling.torque_in_range
        if low <= min(command_nm) and max(command_nm) <= high:
            targets = [rint(x / step) for x, step in zip(command_nm, scaling.torque_steps)]
        else:
            targets = scaling.torque_to_counts(command_nm)
        self._master_target = targets
        self._drive_target = list(targets)
        self._last_command_t = [t] * len(targets)
        self._last_output_t = [t] * len(targets)
        if self.io_delay_cycles:
            self._in_flight.append(list(targets))  # its own row: the buffers change in place
            latched = self._in_flight.popleft()
        else:
            latched = targets
        common = self._common_limit
        if -common <= min(targets) and max(targets) <= common and (
                latched is targets or -common <= min(latched) and max(latched) <= common):
            if any(self._flags):
                self._invalidate()  # the limit bits clear
                self._flags = [0] * len(targets)
                self._seen_flags = [0] * len(targets)
            self._last_applied = list(latched)  # its own copy: the targets change in place
            return [k * step for k, step in zip(latched, scaling.torque_steps)]
        limits = self.max_torque
        clamped = [c + (not -m <= k <= m) for c, k, m in zip(self._clamped, targets, limits)]
        limited = [-m if k < -m else m if k > m else k for k, m in zip(latched, limits)]
        flags = [SW_INTERNAL_LIMIT_ACTIVE if a != k else 0 for a, k in zip(limited, latched)]
        if clamped != self._clamped or flags != self._flags:
            self._invalidate()  # clamped counts or limit bits change
            self._clamped = clamped
            self._flags = flags
            self._seen_flags = list(flags)
        self._last_applied = limited
        return scaling.counts_to_torque(limited)

    def _quick_stop_all(self, culprit: int) -> None:
        """The stop-all policy (:func:`stop_all`) with the drives' own state."""
        eligible = [not d.faulted and op for d, op in zip(self.drives, self._al_op, strict=True)]
        for i in stop_all(self._goal, eligible):
            self._stop_cause[i] = f'quick stop: {self.names[culprit]} faulted'

    def feedback(self, qm: ArrayLike, vm: ArrayLike, tau_m: ArrayLike, tau_sensor: ArrayLike
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The measurements as the master reads them from the TxPDOs.

        Inputs (n,): motor position rad and velocity rad/s (link-referred), motor torque Nm,
        joint torque sensor Nm. Returns the same four quantities decoded from the master's
        input image: quantised to encoder increments, 1 per mille of rated torque and the
        sensor resolution (int32/int16 saturation). A drive whose last frame was lost or that
        is off the bus keeps its previous values; a drive handed a non-finite value faults
        ('non-finite feedback') and keeps its previous values too (zeros before the first).
        """
        n = self.size
        values = [_check_array(name, v, n).tolist() for name, v in
                  (('qm', qm), ('vm', vm), ('tau_m', tau_m), ('tau_sensor', tau_sensor))]
        position, velocity, torque, sensor = self.feedback_lists(*values)
        return np.array(position), np.array(velocity), np.array(torque), np.array(sensor)

    def feedback_lists(self, qm: list[float], vm: list[float], tau_m: list[float],
                       tau_sensor: list[float], *, on_grid: bool = False
                       ) -> tuple[list[float], list[float], list[float], list[float]]:
        """:meth:`feedback` on plain lists of n values (the per-cycle path of the hardware); the
        lists returned are the master's input image (do not modify them). ``on_grid``: ``qm``
        is already quantised to encoder increments and ``tau_m`` is the torque
        :meth:`exchange` applied, so neither needs rounding (see
        :meth:`~ecat_arm_core.pdo.PdoScaling.round_measurements`; the result is the same)."""
        n = len(self.drives)
        if not len(qm) == len(vm) == len(tau_m) == len(tau_sensor) == n:
            raise ValueError(f'qm, vm, tau_m and tau_sensor must have {n} values each')
        refresh = self._inputs_fresh
        # One finiteness test for the common case; a non-finite (or overflowing) sum checks
        # value by value.
        if math.isfinite(sum(qm) + sum(vm) + sum(tau_m) + sum(tau_sensor)):
            sampled = self.scaling.round_finite_measurements(qm, vm, tau_m, tau_sensor,
                                                             on_grid=on_grid)
        else:
            finite = [math.isfinite(a) and math.isfinite(b) and math.isfinite(c)
                      and math.isfinite(d) for a, b, c, d in zip(qm, vm, tau_m, tau_sensor)]
            for i, ok in enumerate(finite):
                if not ok and self._on_bus[i]:
                    self.drives[i].fault(FAULT_NON_FINITE_FEEDBACK,
                                         FAULT_CAUSES[FAULT_NON_FINITE_FEEDBACK])
            self._invalidate()
            self._steady = False
            qm, vm, tau_m, tau_sensor = ([x if ok else 0.0 for x, ok in zip(v, finite)]
                                         for v in (qm, vm, tau_m, tau_sensor))
            refresh = [r and ok for r, ok in zip(refresh, finite)]
            sampled = self.scaling.round_measurements(qm, vm, tau_m, tau_sensor)
        if self._inputs is None:
            self._inputs = [[v if r else 0.0 for v, r in zip(field, refresh)]
                            for field in sampled]
        elif all(refresh):
            self._inputs = list(sampled)
        else:
            self._inputs = [[v if r else old_v for v, old_v, r in zip(field, old, refresh)]
                            for field, old in zip(sampled, self._inputs)]
        position, velocity, torque, sensor = self._inputs
        return position, velocity, torque, sensor

    # -- state, images and diagnostics -----------------------------------------------------

    def statuswords(self) -> np.ndarray:
        """Each drive's statusword (uint16): state bits, bit 7 warning (no new command in the
        last cycle while enabled), bit 11 internal limit active (target limited to max torque)."""
        return np.array(self._statusword_list(), dtype=np.uint16)

    def _statusword_list(self) -> list[int]:
        return [d.statusword | f for d, f in zip(self.drives, self._flags, strict=True)]

    def states(self) -> list[State]:
        """Each drive's CiA 402 state."""
        return [d.state for d in self.drives]

    def operation_enabled(self) -> np.ndarray:
        """bool (n,): the drive applies torque (Operation enabled, CST)."""
        return np.array([d.state is _OPERATION_ENABLED and d.mode_display == MODE_CST
                         for d in self.drives])

    def brake_engaged(self) -> np.ndarray:
        """bool (n,): the holding brake is closed (every state but Operation enabled and a
        running quick stop ramp)."""
        return np.array([d.brake_engaged for d in self.drives])

    @property
    def rxpdo(self) -> np.ndarray:
        """The RxPDO image the drives hold (RXPDO_DTYPE, n), e.g. ``bus.rxpdo.tobytes()``."""
        return rxpdo_image(self._drive_controlword, [MODE_CST] * self.size, self._drive_target)

    @property
    def txpdo(self) -> np.ndarray:
        """The master's TxPDO input image (TXPDO_DTYPE, n): the statuswords, modes of operation
        display and error codes it last read, and the measurements of the last
        :meth:`feedback` (zeros before)."""
        words = [statusword(s, m) | f for s, m, f in zip(
            self._seen_state, self._seen_mode, self._seen_flags, strict=True)]
        if self._inputs is None:
            zeros = [0] * self.size
            return txpdo_image(words, self._seen_mode, zeros, zeros, zeros, zeros,
                               self._seen_error)
        position, velocity, torque, sensor = self._inputs
        scaling = self.scaling
        return txpdo_image(words, self._seen_mode, scaling.angle_to_counts(position),
                           scaling.angle_to_counts(velocity), scaling.torque_to_counts(torque),
                           scaling.sensor_torque_to_counts(sensor), self._seen_error)

    def _invalidate(self) -> None:
        """Something the diagnostics show may have changed."""
        self._diagnostics = None
        self._signature = None

    @property
    def diagnostics_version(self) -> int:
        """A counter that grows by one whenever what :meth:`diagnostics` returns changed since
        the previous read of it (any field of any drive: state, statusword, fault, cause,
        on_bus, working counter, lost frames, the command counters), and is unchanged
        otherwise: a caller that kept the diagnostics of version v need not rebuild them while
        the version reads v. O(1) while the bus is steady; a few microseconds after a cycle
        that may have changed something."""
        if self._signature is None:
            drives = self.drives
            signature = (
                tuple([(d.state, d.mode_display, d.fault_code, d.fault_cause, d.brake_engaged)
                       for d in drives]),
                tuple(self._flags), tuple(self._stop_cause), tuple(self._on_bus),
                tuple(self._wkc), self.lost_frames, tuple(self._missed), tuple(self._clamped),
                tuple(self._rejected), tuple(self._watchdog_trips), tuple(self._al_op),
                tuple(self._al_status_code), tuple(self._command_timeouts))
            if signature != self._last_signature:
                self._diagnostics_version += 1
                self._last_signature = signature
            self._signature = signature
        return self._diagnostics_version

    def diagnostics(self) -> list[dict]:
        """Per drive: name, state, statusword, mode_of_operation, fault_code, fault_cause,
        cause (the fault cause, else 'sync manager watchdog' while its slave is in SAFE-OP,
        else why the master quick-stopped the drive, e.g. 'quick stop: joint4 faulted', else
        empty), al_state ('OP' or 'SAFE-OP + ERR'), al_status_code (0x001B after the ESC's
        watchdog), on_bus, brake_engaged, working_counter (its share of the last cycle: 3, 1 in
        SAFE-OP, 0 if lost), lost_frames (bus total), missed_commands (cycles in Operation
        enabled without a new command), clamped_commands, rejected_commands (non-finite),
        watchdog_trips (the ESC's sync-manager watchdog), command_timeouts (the drive's)."""
        if self._diagnostics is not None:
            return [dict(entry) for entry in self._diagnostics]
        lost = self.lost_frames
        self._diagnostics = [{
            'name': d.name,
            'state': d.state.value,
            'statusword': word,
            'mode_of_operation': d.mode_display,
            'fault_code': d.fault_code,
            'fault_cause': d.fault_cause,
            'cause': d.fault_cause or (stop_cause if op else 'sync manager watchdog'),
            'al_state': 'OP' if op else 'SAFE-OP + ERR',
            'al_status_code': code,
            'on_bus': on_bus,
            'brake_engaged': d.brake_engaged,
            'working_counter': wkc,
            'lost_frames': lost,
            'missed_commands': missed,
            'clamped_commands': clamped,
            'rejected_commands': rejected,
            'watchdog_trips': trips,
            'command_timeouts': timeouts,
        } for d, word, stop_cause, op, code, on_bus, wkc, missed, clamped, rejected, trips,
            timeouts in zip(
            self.drives, self._statusword_list(), self._stop_cause, self._al_op,
            self._al_status_code, self._on_bus, self._wkc, self._missed, self._clamped,
            self._rejected, self._watchdog_trips, self._command_timeouts, strict=True)]
        return [dict(entry) for entry in self._diagnostics]
