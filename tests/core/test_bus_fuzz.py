"""Fuzz tests of the drives and the bus: arbitrary commands, masks and controlword sequences."""
from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from ecat_arm_core.bus import EthercatBus
from ecat_arm_core.cia402 import (
    CW_FAULT_RESET,
    MODE_CST,
    STATUSWORD_PATTERN,
    TRANSITIONS,
    Cia402Drive,
    State,
    decode_command,
)

RATED = np.array([320.0, 320.0, 176.0, 176.0, 110.0, 40.0, 40.0])
N = RATED.size

_SPECIAL = [math.nan, math.inf, -math.inf, 1e308, -1e308, 5e-324, -5e-324, 0.0, -0.0,
            176.0, 176.088, -320.16, 32767 * 0.176, 1e-3]
torques = st.one_of(st.sampled_from(_SPECIAL),
                    st.floats(allow_nan=True, allow_infinity=True, allow_subnormal=True),
                    st.floats(-400.0, 400.0))
command_arrays = st.lists(torques, min_size=N, max_size=N).map(np.array)
masks = st.lists(st.booleans(), min_size=N, max_size=N).map(np.array)
measurements = st.lists(st.one_of(st.floats(-10.0, 10.0), st.sampled_from(_SPECIAL)),
                        min_size=4 * N, max_size=4 * N).map(lambda v: np.array(v).reshape(4, N))
operations = st.lists(st.one_of(
    st.tuples(st.just('exchange'), command_arrays, masks),
    st.tuples(st.just('exchange'), command_arrays, st.just(np.ones(N, dtype=bool))),
    st.tuples(st.just('feedback'), measurements),
    st.tuples(st.just('loss'), st.sampled_from([0.0, 0.3, 1.0])),
    st.tuples(st.sampled_from(['enable', 'disable', 'reset'])),
    st.tuples(st.just('idle'), st.integers(1, 150)),
), min_size=1, max_size=40)


def _check_bus(bus: EthercatBus, torque: np.ndarray) -> None:
    assert torque.shape == (N,) and np.all(np.isfinite(torque))
    assert np.all(np.abs(torque) <= RATED + 1e-9)
    steps = torque / bus.scaling.torque_step
    assert np.allclose(steps, np.rint(steps), atol=1e-9)  # quantised to 1 per mille
    producing = bus.operation_enabled() | [d.quick_stopping for d in bus.drives]
    assert np.all(torque[~producing] == 0.0)
    assert np.array_equal(bus.brake_engaged(), ~producing)
    assert all(d.state is State.QUICK_STOP_ACTIVE for d in bus.drives if d.quick_stopping)
    for word, state in zip(bus.statuswords().tolist(), bus.states(), strict=True):
        mask, value = STATUSWORD_PATTERN[state]
        assert word & mask == value
    assert 0 <= bus.working_counter <= bus.expected_working_counter  # 3 per drive, 1 in SAFE-OP


@settings(max_examples=150, deadline=None)
@given(ops=operations, seed=st.integers(0, 2**32 - 1),
       dropout=st.one_of(st.none(), st.tuples(st.integers(0, N - 1), st.floats(0.0, 0.2))),
       reaction=st.integers(0, 3), delay=st.integers(0, 4), stop_code=st.integers(0, 8),
       slope=st.sampled_from([math.inf, 50_000.0, 3_000.0]), stop_all=st.booleans())
def test_bus_survives_arbitrary_inputs_with_bounded_finite_torque(ops, seed, dropout, reaction,
                                                                   delay, stop_code, slope,
                                                                   stop_all):
    h = 1e-3
    bus = EthercatBus(RATED, h, rng=np.random.default_rng(seed), dropout=dropout,
                      fault_reaction_cycles=reaction, io_delay_cycles=delay,
                      quick_stop_option=stop_code, quick_stop_slope=slope,
                      stop_all_on_fault=stop_all)
    k = 0
    for op in ops:
        kind = op[0]
        if kind == 'exchange':
            _check_bus(bus, bus.exchange(k * h, op[1], op[2]))
            k += 1
        elif kind == 'idle':  # cycles without new commands: the command timeout may trip
            for _ in range(op[1]):
                _check_bus(bus, bus.exchange(k * h, np.zeros(N), np.zeros(N, dtype=bool)))
                k += 1
        elif kind == 'feedback':
            decoded = bus.feedback(*op[1])
            assert all(v.shape == (N,) and np.all(np.isfinite(v)) for v in decoded)
        elif kind == 'loss':
            bus.frame_loss = op[1]
        else:
            ok, message = {'enable': bus.enable, 'disable': bus.disable,
                           'reset': bus.reset_faults}[kind]()
            assert isinstance(ok, bool) and message
    for entry in bus.diagnostics():
        assert entry['clamped_commands'] >= 0 and entry['missed_commands'] >= 0
        assert (entry['fault_code'] != 0) == bool(entry['fault_cause'])


class _ReferenceDrive:
    """The documented semantics written plainly: every word evaluated, no shortcuts."""

    def __init__(self, reaction: int) -> None:
        self.state, self.reaction, self.left, self.bit7 = State.NOT_READY_TO_SWITCH_ON, \
            reaction, 0, False

    def fault(self) -> None:
        if self.state not in (State.FAULT_REACTION_ACTIVE, State.FAULT):
            self.state, self.left = State.FAULT_REACTION_ACTIVE, self.reaction
            if self.left == 0:
                self.state = State.FAULT

    def step(self, word: int) -> State:
        edge = bool(word & CW_FAULT_RESET) and not self.bit7
        self.bit7 = bool(word & CW_FAULT_RESET)
        if self.state is State.NOT_READY_TO_SWITCH_ON:
            self.state = State.SWITCH_ON_DISABLED
        elif self.state is State.FAULT_REACTION_ACTIVE:
            if self.left > 0:
                self.left -= 1
            else:
                self.state = State.FAULT
        elif self.state is State.FAULT:
            if edge:
                self.state = State.SWITCH_ON_DISABLED
        else:
            command = decode_command(word)
            self.state = TRANSITIONS.get((self.state, command), (self.state, ''))[0]
        return self.state


@settings(max_examples=300, deadline=None)
@given(words=st.lists(st.one_of(st.integers(0, 0xFFFF),
                                st.sampled_from([0x00, 0x02, 0x06, 0x07, 0x0F, 0x80])),
                      min_size=1, max_size=60),
       faults=st.lists(st.booleans(), min_size=60, max_size=60),
       reaction=st.integers(0, 2))
def test_drive_follows_the_table_for_any_controlword_sequence(words, faults, reaction):
    drive = Cia402Drive('joint4', fault_reaction_cycles=reaction)
    reference = _ReferenceDrive(reaction)
    for word, inject in zip(words, faults, strict=False):
        if inject:
            drive.fault(0x8250, 'command timeout')
            reference.fault()
        after = drive.step(word, MODE_CST)
        assert after is reference.step(word)
        mask, value = STATUSWORD_PATTERN[after]
        assert drive.statusword & mask == value
        assert drive.torque_enabled == (after is State.OPERATION_ENABLED)
        # Option 6: nothing ends the ramp here, so the brake stays open in Quick stop active.
        assert drive.brake_engaged == (after not in (State.OPERATION_ENABLED,
                                                     State.QUICK_STOP_ACTIVE))
        assert (drive.fault_code != 0) == drive.faulted


class _GenericBus(EthercatBus):
    """The bus without its steady-state shortcut: every cycle through the per-drive loop."""

    def exchange_lists(self, t, command_nm, received=None):  # type: ignore[no-untyped-def]
        self._steady = False
        return super().exchange_lists(t, command_nm, received)


_FINITE_SPECIAL = [x for x in _SPECIAL if math.isfinite(x)]
steady_commands = st.lists(st.one_of(st.floats(-400.0, 400.0), st.sampled_from(_FINITE_SPECIAL)),
                           min_size=N, max_size=N).map(np.array)


@settings(max_examples=100, deadline=None)
@given(ops=st.lists(st.one_of(
    st.tuples(st.just('exchange'), steady_commands, st.just(np.ones(N, dtype=bool))),
    st.tuples(st.just('exchange'), steady_commands, st.just(np.ones(N, dtype=bool))),
    st.tuples(st.just('exchange'), steady_commands, masks),
    st.tuples(st.just('exchange'), command_arrays, st.just(np.ones(N, dtype=bool))),
    st.tuples(st.just('idle'), st.integers(1, 8)),
    st.tuples(st.just('feedback'), measurements),
    st.tuples(st.just('loss'), st.sampled_from([0.0, 0.3])),
    st.tuples(st.sampled_from(['enable', 'disable', 'reset'])),
), min_size=1, max_size=60), seed=st.integers(0, 2**32 - 1), stop_all=st.booleans(),
       dropout=st.one_of(st.none(), st.tuples(st.integers(0, N - 1), st.floats(0.0, 0.05))),
       delay=st.sampled_from([0, 1, 3]),
       limits=st.sampled_from([None, [2000] * N, [1000, 2000, 3000, 1500, 2000, 1000, 2500]]),
       stop=st.sampled_from([(6, math.inf), (6, 20_000.0), (2, 40_000.0)]))
def test_steady_state_shortcut_gives_the_per_drive_loop_results(ops, seed, stop_all, dropout,
                                                                 delay, limits, stop):
    h = 1e-3
    buses = [cls(RATED, h, rng=np.random.default_rng(seed), dropout=dropout,
                 stop_all_on_fault=stop_all, watchdog_timeout=0.003, command_timeout=0.005,
                 io_delay_cycles=delay,
                 max_torque=limits, quick_stop_option=stop[0], quick_stop_slope=stop[1])
             for cls in (EthercatBus, _GenericBus)]
    for bus in buses:
        bus.enable()
    k = 0
    for op in [('exchange', np.zeros(N), np.ones(N, dtype=bool))] * 5 + ops:
        kind = op[0]
        if kind in ('exchange', 'idle'):
            for command, received in [op[1:]] if kind == 'exchange' else \
                    [(np.zeros(N), np.zeros(N, dtype=bool))] * op[1]:
                torques = [bus.exchange(k * h, command, received) for bus in buses]
                k += 1
                assert np.array_equal(torques[0], torques[1])
        elif kind == 'feedback':
            for bus in buses:
                bus.feedback(*op[1])
        elif kind == 'loss':
            for bus in buses:
                bus.frame_loss = op[1]
        else:
            for bus in buses:
                getattr(bus, {'reset': 'reset_faults'}.get(kind, kind))()
        fast, generic = buses
        assert fast.rxpdo.tobytes() == generic.rxpdo.tobytes()
        assert fast.txpdo.tobytes() == generic.txpdo.tobytes()
        assert fast.diagnostics() == generic.diagnostics()
        assert fast.working_counter == generic.working_counter
