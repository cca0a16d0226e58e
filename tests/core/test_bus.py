"""EtherCAT bus: enable sequence, torque quantisation and clamping, watchdog, faults, frame loss."""
from __future__ import annotations

import math

import numpy as np
import pytest

from ecat_arm_core.bus import EthercatBus
from ecat_arm_core.cia402 import State

RATED = np.array([320.0, 320.0, 176.0, 176.0, 110.0, 40.0, 40.0])
N = RATED.size


def _enabled_bus(h: float = 1e-3, **kwargs) -> tuple[EthercatBus, int]:
    """A bus whose drives are all in Operation enabled; returns it and the next cycle number
    (cycle k runs at t = k * h)."""
    bus = EthercatBus(RATED, h, **kwargs)
    assert bus.enable()[0]
    k = 0
    while not bus.operation_enabled().all():
        bus.exchange(k * h, np.zeros(N))
        k += 1
        assert k < 10
    return bus, k


def test_enable_walks_the_controlword_sequence_in_four_cycles():
    bus = EthercatBus(RATED, 1e-3)
    ok, message = bus.enable()
    assert ok and 'enabling 7 drives' in message
    command = np.full(N, 10.0)
    seen = []
    for k in range(5):
        torque = bus.exchange(k * 1e-3, command)
        seen.append((int(bus.rxpdo['controlword'][3]), int(bus.statuswords()[3]) & 0x6F,
                     float(torque[3])))
    assert [s[0] for s in seen] == [0x00, 0x06, 0x07, 0x0F, 0x0F]
    assert [s[1] for s in seen] == [0x40, 0x21, 0x23, 0x27, 0x27]
    assert [s[2] for s in seen] == pytest.approx([0, 0, 0, 10.032, 10.032])  # 57 per mille
    assert bus.rxpdo['modes_of_operation'].tolist() == [10] * N
    assert not bus.brake_engaged().any()


def test_applied_torque_is_quantised_to_one_per_mille():
    bus, k = _enabled_bus()
    t = k * 1e-3
    command = np.array([100.07, -0.17, 9.9, 10.05, 1.0, 0.019, 0.021])
    torque = bus.exchange(t, command)
    assert torque.tolist() == pytest.approx([100.16, -0.32, 9.856, 10.032, 0.99, 0.0, 0.04])
    assert bus.rxpdo['target_torque'].tolist() == [313, -1, 56, 57, 9, 0, 1]


def test_over_range_commands_are_clamped_to_rated_and_counted():
    bus, k = _enabled_bus()
    t = k * 1e-3
    command = np.array([400.0, -1e12, 176.0, 177.0, 1e300, -40.1, 0.0])
    for k in range(3):
        torque = bus.exchange(t + k * 1e-3, command)
    assert torque.tolist() == pytest.approx([320, -320, 176, 176, 110, -40, 0])
    diag = bus.diagnostics()
    assert [d['clamped_commands'] for d in diag] == [3, 3, 0, 3, 3, 3, 0]
    limited = [bool(d['statusword'] & 0x0800) for d in diag]
    assert limited == [True, True, False, True, True, True, False]
    assert all(d['state'] == 'Operation enabled' for d in diag)


def test_nan_command_faults_only_that_drive():
    bus, k = _enabled_bus()
    t = k * 1e-3
    command = np.full(N, 5.0)
    command[2] = math.nan
    torque = bus.exchange(t, command)
    assert torque[2] == 0.0
    assert torque[[0, 1, 3, 4, 5, 6]].tolist() == pytest.approx([5.12, 5.12, 4.928, 4.95,
                                                                  5.0, 5.0])
    assert bus.states()[2] is State.FAULT_REACTION_ACTIVE
    command[2] = 5.0
    bus.exchange(t + 1e-3, command)
    diag = bus.diagnostics()[2]
    assert diag['name'] == 'joint3' and diag['state'] == 'Fault'
    assert diag['fault_code'] == 0xFF01 and diag['fault_cause'] == 'non-finite target torque'
    assert diag['rejected_commands'] == 1 and diag['statusword'] & 0x4F == 0x08
    assert bus.brake_engaged().tolist() == [False, False, True, False, False, False, False]
    assert [s is State.OPERATION_ENABLED for s in bus.states()].count(True) == 6


@pytest.mark.parametrize('bad', [math.inf, -math.inf])
def test_infinite_command_faults_the_drive(bad):
    bus, k = _enabled_bus()
    t = k * 1e-3
    command = np.zeros(N)
    command[6] = bad
    assert bus.exchange(t, command)[6] == 0.0
    assert bus.diagnostics()[6]['fault_cause'] == 'non-finite target torque'


def test_nan_of_a_drive_not_received_is_ignored():
    bus, k = _enabled_bus()
    t = k * 1e-3
    received = np.ones(N, dtype=bool)
    received[4] = False
    command = np.zeros(N)
    command[4] = math.nan
    bus.exchange(t, command, received)
    assert bus.states()[4] is State.OPERATION_ENABLED
    assert bus.diagnostics()[4]['rejected_commands'] == 0


def test_not_received_drive_keeps_previous_target_and_warns():
    bus, k = _enabled_bus()
    t = k * 1e-3
    bus.exchange(t, np.full(N, 20.0))
    received = np.ones(N, dtype=bool)
    received[3] = False
    torque = bus.exchange(t + 1e-3, np.full(N, -20.0), received)
    assert torque[3] == pytest.approx(20.064)   # 114 per mille, the previous target
    assert torque[2] == pytest.approx(-20.064)
    diag = bus.diagnostics()
    assert diag[3]['missed_commands'] == 1 and diag[2]['missed_commands'] == 0
    assert diag[3]['statusword'] & 0x80 and not diag[2]['statusword'] & 0x80
    assert bus.working_counter == 21 == bus.expected_working_counter


@pytest.mark.parametrize('h', [1e-3, 0.25e-3])
def test_command_timeout_trips_within_timeout_of_the_last_command(h):
    bus, k = _enabled_bus(h, command_timeout=0.1)
    t = k * h
    received = np.ones(N, dtype=bool)
    cycles = 0
    for cycles in range(20):
        bus.exchange(t + cycles * h, np.full(N, 3.0), received)
    last_command = t + cycles * h
    received[2] = False
    tripped_at = None
    for k in range(1, int(0.2 / h)):
        now = last_command + k * h
        torque = bus.exchange(now, np.full(N, 3.0), received)
        if bus.states()[2] is not State.OPERATION_ENABLED:
            tripped_at = now
            break
    assert tripped_at is not None
    assert abs(tripped_at - last_command - 0.1) <= h + 1e-12
    assert torque[2] == 0.0 and torque[3] == pytest.approx(2.992)
    assert bus.brake_engaged().tolist() == [False, False, True, False, False, False, False]
    diag = bus.diagnostics()[2]
    assert diag['name'] == 'joint3'
    assert diag['fault_cause'] == 'command timeout' and diag['fault_code'] == 0x8250
    assert diag['command_timeouts'] == 1 and diag['watchdog_trips'] == 0
    assert diag['al_state'] == 'OP'  # frames kept coming: the ESC is content
    assert diag['missed_commands'] == round(0.1 / h)
    bus.exchange(tripped_at + h, np.full(N, 3.0), received)
    assert bus.states()[2] is State.FAULT


def test_sm_watchdog_drops_the_slaves_to_safe_op_after_the_timeout_without_frames():
    bus, k = _enabled_bus(command_timeout=1.0)  # longer: the watchdog trips first
    t = k * 1e-3
    bus.exchange(t, np.full(N, 6.0))
    bus.frame_loss = 1.0
    trips, torques = [], []
    for k in range(1, 150):
        torques.append(bus.exchange(t + k * 1e-3, np.ones(N))[6])
        trips.append(bus.diagnostics()[0]['watchdog_trips'])
    # The last frame wrote the outputs at t: the trip comes 100 ms later; until then the
    # drives hold their target.
    assert trips.index(1) == 99 and trips[-1] == 1
    assert torques[:99] == pytest.approx([6.0] * 99) and torques[99:] == [0.0] * 50
    diag = bus.diagnostics()
    assert all(d['al_state'] == 'SAFE-OP + ERR' and d['al_status_code'] == 0x001B
               and d['cause'] == 'sync manager watchdog' for d in diag)
    # Outputs to zero: Disable voltage, the drives are off with their brakes closed, no
    # drive fault (the drive's own command timeout did not trip: its slave left OP first).
    assert all(s is State.SWITCH_ON_DISABLED for s in bus.states()) and bus.brake_engaged().all()
    assert all(d['fault_code'] == 0 and d['command_timeouts'] == 0 for d in diag)
    assert bus.lost_frames == 149 and bus.working_counter == 0
    bus.frame_loss = 0.0
    bus.exchange(t + 0.150, np.ones(N))
    assert bus.working_counter == N  # SAFE-OP: inputs read, no outputs written
    assert not bus.enable()[0]
    ok, message = bus.reset_faults()
    assert ok and 'joint1' in message
    bus.exchange(t + 0.151, np.ones(N))  # acknowledged: back to OP
    assert bus.working_counter == 3 * N
    assert [d['al_state'] for d in bus.diagnostics()] == ['OP'] * N
    assert [d['al_status_code'] for d in bus.diagnostics()] == [0] * N
    assert bus.enable()[0]
    for k in range(152, 155):
        torque = bus.exchange(t + k * 1e-3, np.ones(N))
    assert bus.operation_enabled().all() and torque[6] == pytest.approx(1.0)


def test_default_watchdog_is_100_ms_and_command_timeout_10_ms_as_configured():
    """config/hardware.yaml, the hardware's parameter defaults and the bus's own defaults name
    one watchdog (0.1 s, not 0.2) and one command timeout (0.01 s): built without the
    arguments, an enabled bus whose servo goes silent, or whose frames are all lost, trips the
    command timeout 10 cycles after the last command; a disabled one losing every frame trips
    the ESC's watchdog 100 cycles after the last frame that wrote the outputs."""
    from ecat_arm_core.config import base_parameters
    from ecat_arm_core.hardware import resolve_parameters

    configured = base_parameters()['hardware']
    assert (configured['watchdog_timeout'], configured['command_timeout']) == (0.1, 0.01)
    defaults = resolve_parameters({})
    assert (defaults['watchdog_timeout'], defaults['command_timeout']) == (0.1, 0.01)
    bus = EthercatBus(RATED, 1e-3)
    assert (bus.watchdog_timeout, bus.command_timeout) == (0.1, 0.01)
    for enabled, lose_frames, trips_at, counts in ((True, False, 10, (0, 1)),
                                                  (True, True, 10, (0, 1)),
                                                  (False, True, 100, (1, 0))):
        if enabled:
            bus, k = _enabled_bus()
            t = k * 1e-3
        else:
            bus, t = EthercatBus(RATED, 1e-3), 0.0
        bus.exchange(t, np.zeros(N))
        if lose_frames:
            bus.frame_loss = 1.0
        received = np.zeros(N, dtype=bool)
        for k in range(1, 120):
            bus.exchange(t + k * 1e-3, np.zeros(N), received)
            diag = bus.diagnostics()[0]
            if diag['watchdog_trips'] or diag['command_timeouts']:
                break
        assert k == trips_at, (enabled, lose_frames)
        assert (diag['watchdog_trips'], diag['command_timeouts']) == counts


def test_sm_watchdog_trips_in_any_drive_state_and_stops_the_others():
    bus = EthercatBus(RATED, 1e-3, watchdog_timeout=0.01, stop_all_on_fault=True)
    bus.enable()
    k = 0
    while not bus.operation_enabled().all():
        bus.exchange(k * 1e-3, np.zeros(N))
        k += 1
    bus.disable()
    bus.exchange(k * 1e-3, np.zeros(N))
    k += 1
    assert all(s is State.SWITCH_ON_DISABLED for s in bus.states())
    bus.frame_loss = 1.0
    for _ in range(12):
        bus.exchange(k * 1e-3, np.zeros(N))
        k += 1
    assert [d['al_status_code'] for d in bus.diagnostics()] == [0x001B] * N


def test_watchdog_restarts_when_drive_is_enabled_again():
    bus, k = _enabled_bus()
    t = k * 1e-3
    bus.disable()
    for k in range(300):  # far longer than the timeout without any command
        bus.exchange(t + k * 1e-3, np.zeros(N), np.zeros(N, dtype=bool))
    assert all(s is State.SWITCH_ON_DISABLED for s in bus.states())
    assert bus.brake_engaged().all()
    assert bus.enable()[0]
    for k in range(300, 303):
        torque = bus.exchange(t + k * 1e-3, np.ones(N))
    assert bus.operation_enabled().all()
    assert torque[6] == pytest.approx(1.0)
    assert sum(d['watchdog_trips'] for d in bus.diagnostics()) == 0


def test_lost_frame_delivers_nothing_and_feedback_is_stale():
    bus, k = _enabled_bus()
    t = k * 1e-3
    bus.feedback(np.full(N, 0.1), np.zeros(N), np.zeros(N), np.full(N, 1.0))
    bus.exchange(t, np.full(N, 8.0))
    bus.frame_loss = 1.0
    torque = bus.exchange(t + 1e-3, np.full(N, -8.0))
    assert torque[5] == pytest.approx(8.0)  # the target the drive still holds
    assert bus.working_counter == 0 and bus.lost_frames == 1
    q, _, _, sensor = bus.feedback(np.full(N, 0.2), np.zeros(N), np.zeros(N), np.full(N, 2.0))
    assert q[0] == pytest.approx(0.1, abs=1.2e-5) and sensor[0] == pytest.approx(1.0)
    bus.frame_loss = 0.0
    torque = bus.exchange(t + 2e-3, np.full(N, -8.0))
    assert torque[5] == pytest.approx(-8.0)
    q, _, _, sensor = bus.feedback(np.full(N, 0.2), np.zeros(N), np.zeros(N), np.full(N, 2.0))
    assert q[0] == pytest.approx(0.2, abs=1.2e-5) and sensor[0] == pytest.approx(2.0)


def test_frame_loss_rate_over_100k_cycles_is_within_statistical_bounds():
    bus, k = _enabled_bus(frame_loss=0.01, rng=np.random.default_rng(20260101))
    t = k * 1e-3
    cycles = 100_000
    command = np.zeros(N)
    lost_before = bus.lost_frames
    for k in range(cycles):
        bus.exchange(t + k * 1e-3, command)
    lost = bus.lost_frames - lost_before
    sigma = math.sqrt(cycles * 0.01 * 0.99)  # 31.5 frames
    assert abs(lost - 1000) < 4.5 * sigma
    diag = bus.diagnostics()
    assert all(d['missed_commands'] == bus.lost_frames for d in diag)
    assert all(d['state'] == 'Operation enabled' for d in diag)


def _loss_pattern(seed: int, cycles: int = 5000) -> list[int]:
    bus = EthercatBus(RATED, 1e-3, frame_loss=0.05, rng=np.random.default_rng(seed))
    pattern = []
    for k in range(cycles):
        bus.exchange(k * 1e-3, np.zeros(N))
        pattern.append(bus.working_counter == 0)
    return [k for k, lost in enumerate(pattern) if lost]


def test_default_loss_generator_is_seeded_with_0():
    """Without an rng the frame losses are drawn from np.random.default_rng(0): the same
    pattern on every run, one draw per cycle."""
    bus = EthercatBus(RATED, 1e-3, frame_loss=0.5)
    lost = []
    for k in range(64):
        before = bus.lost_frames
        bus.exchange(k * 1e-3, np.zeros(N))
        lost.append(bus.lost_frames - before)
    assert lost == (np.random.default_rng(0).random(64) < 0.5).astype(int).tolist()


def test_same_seed_gives_same_loss_pattern():
    first, again, other = _loss_pattern(7), _loss_pattern(7), _loss_pattern(8)
    assert first == again
    assert 150 < len(first) < 350
    assert first != other


def test_drive_dropout_faults_it_and_removes_it_from_the_bus():
    bus, k = _enabled_bus(dropout=(1, 0.05))
    t = k * 1e-3
    bus.feedback(np.full(N, 0.3), np.zeros(N), np.zeros(N), np.zeros(N))
    k = 0
    while t + k * 1e-3 < 0.05:
        assert bus.exchange(t + k * 1e-3, np.full(N, 4.2))[1] == pytest.approx(4.16)
        k += 1
    torque = bus.exchange(t + k * 1e-3, np.full(N, 4.2))
    assert torque[1] == 0.0 and torque[0] == pytest.approx(4.16)
    assert bus.working_counter == 18
    diag = bus.diagnostics()[1]
    assert diag['fault_cause'] == 'drive dropped out' and diag['fault_code'] == 0x8100
    assert not diag['on_bus'] and diag['working_counter'] == 0
    q = bus.feedback(np.full(N, 0.4), np.zeros(N), np.zeros(N), np.zeros(N))[0]
    assert q[1] == pytest.approx(0.3, abs=1.2e-5) and q[0] == pytest.approx(0.4, abs=1.2e-5)
    ok, message = bus.reset_faults()
    assert not ok and 'joint2: drive dropped out' in message
    assert not bus.enable()[0]


def test_reset_faults_then_enable_recovers_a_faulted_drive():
    bus, k = _enabled_bus(fault_reaction_cycles=2)
    t = k * 1e-3
    command = np.zeros(N)
    command[0] = math.nan
    bus.exchange(t, command)
    ok, message = bus.enable()
    assert not ok and 'joint1 in Fault reaction active (non-finite target torque)' in message
    ok, message = bus.reset_faults()
    assert ok and 'resetting joint1' in message
    states = []
    for k in range(1, 8):
        bus.exchange(t + k * 1e-3, np.ones(N))
        states.append(bus.states()[0])
    # reaction 2 cycles in total, Fault, then the reset edge the cycle after the master saw it.
    assert states[:4] == [State.FAULT_REACTION_ACTIVE, State.FAULT, State.SWITCH_ON_DISABLED,
                          State.SWITCH_ON_DISABLED]
    assert bus.diagnostics()[0]['fault_code'] == 0
    assert bus.states()[1] is State.OPERATION_ENABLED  # the healthy drives stay enabled
    assert bus.states()[0] is State.SWITCH_ON_DISABLED  # not re-enabled automatically
    assert bus.enable()[0]
    for k in range(8, 12):
        torque = bus.exchange(t + k * 1e-3, np.ones(N))
    assert bus.operation_enabled().all() and torque[0] == pytest.approx(0.96)


def test_reset_fault_edge_follows_the_statusword_and_survives_a_lost_frame():
    bus, k = _enabled_bus(command_timeout=0.01, watchdog_timeout=1.0)
    t = k * 1e-3
    bus.frame_loss = 1.0
    for k in range(15):  # all drives trip their command timeout (lost frames bring nothing new)
        bus.exchange(t + k * 1e-3, np.zeros(N))
    assert all(s is State.FAULT for s in bus.states())
    assert [d['al_state'] for d in bus.diagnostics()] == ['OP'] * N
    bus.frame_loss = 0.0
    assert bus.reset_faults()[0]
    words, states = [], []
    for k in range(15, 18):
        bus.exchange(t + k * 1e-3, np.zeros(N))
        words.append(int(bus.rxpdo['controlword'][0]))
        states.append(bus.states()[0])
    # The master first reads Fault (its image was stale), then writes the 0 -> 1 edge.
    assert words == [0x00, 0x80, 0x00]
    assert states == [State.FAULT, State.SWITCH_ON_DISABLED, State.SWITCH_ON_DISABLED]

    bus.exchange(t + 0.018, np.full(N, math.nan))  # fault again
    bus.exchange(t + 0.019, np.zeros(N))
    assert bus.reset_faults()[0]
    bus.frame_loss = 1.0   # the frame with the edge is lost: the drive holds 0x00
    bus.exchange(t + 0.020, np.zeros(N))
    bus.frame_loss = 0.0
    held = []
    for k in range(21, 24):
        bus.exchange(t + k * 1e-3, np.zeros(N))
        held.append((int(bus.rxpdo['controlword'][0]), bus.states()[0]))
    # Bit 7 was high in the master's last word: it writes 0 first, then a fresh edge.
    assert held == [(0x00, State.FAULT), (0x80, State.SWITCH_ON_DISABLED),
                    (0x00, State.SWITCH_ON_DISABLED)]


def test_disable_closes_brakes_and_zeroes_torque_at_the_next_cycle():
    bus, k = _enabled_bus()
    t = k * 1e-3
    assert bus.disable()[0]
    torque = bus.exchange(t, np.full(N, 10.0))
    assert torque.tolist() == [0.0] * N
    assert bus.brake_engaged().all()
    assert all(s is State.SWITCH_ON_DISABLED for s in bus.states())


def test_feedback_is_quantised_as_the_master_reads_it():
    bus = EthercatBus(RATED, 1e-3, torque_sensor_resolution=0.01)
    qm, vm, tau_m, tau_s = bus.feedback(np.full(N, 0.1), np.full(N, -1.0),
                                        np.full(N, 10.05), np.full(N, 12.346))
    assert qm[0] == pytest.approx(8344 * 2 * math.pi / 2**19)
    assert vm[0] == pytest.approx(-83443 * 2 * math.pi / 2**19)
    assert tau_m.tolist() == pytest.approx([9.92, 9.92, 10.032, 10.032, 10.01, 10.04, 10.04])
    assert tau_s[0] == pytest.approx(12.35)
    tx = bus.txpdo
    assert tx['position_actual'][0] == 8344 and tx['torque_sensor'][0] == 1235


def test_non_finite_feedback_faults_that_drive():
    bus, k = _enabled_bus()
    t = k * 1e-3
    bus.feedback(np.full(N, 0.5), np.zeros(N), np.zeros(N), np.zeros(N))
    qm = np.full(N, 0.6)
    qm[4] = math.nan
    q = bus.feedback(qm, np.zeros(N), np.zeros(N), np.zeros(N))[0]
    assert q[4] == pytest.approx(0.5, abs=1.2e-5) and q[3] == pytest.approx(0.6, abs=1.2e-5)
    assert bus.diagnostics()[4]['fault_cause'] == 'non-finite feedback'
    assert bus.exchange(t, np.ones(N))[4] == 0.0


@pytest.mark.parametrize(('kwargs', 'message'), [
    ({'cycle_time': 0.0}, 'cycle_time'),
    ({'cycle_time': 1e-3, 'watchdog_timeout': 1e-3}, 'watchdog_timeout'),
    ({'cycle_time': 1e-3, 'frame_loss': 1.5}, 'frame_loss'),
    ({'cycle_time': 1e-3, 'frame_loss': math.nan}, 'frame_loss'),
    ({'cycle_time': 1e-3, 'dropout': (7, 0.1)}, 'dropout'),
    ({'cycle_time': 1e-3, 'names': ['a'] * 7}, 'distinct'),
])
def test_bad_bus_parameters_raise_value_error(kwargs, message):
    with pytest.raises(ValueError, match=message):
        EthercatBus(RATED, **kwargs)


def test_none_in_a_command_or_a_measurement_reads_as_nan():
    """The numpy forms convert their inputs to float: a None entry is NaN, so a None command
    is rejected (its drive faults, the others apply theirs) and a None measurement faults its
    drive as non-finite feedback."""
    bus, k = _enabled_bus()
    torque = bus.exchange(k * 1e-3, [None, 5.0, 5.0, 5.0, 5.0, 5.0, 5.0])
    assert torque.tolist() == pytest.approx([0.0, 5.12, 4.928, 4.928, 4.95, 5.0, 5.0])
    assert bus.diagnostics()[0]['fault_code'] == 0xFF01
    assert bus.diagnostics()[0]['rejected_commands'] == 1
    bus, k = _enabled_bus()
    vm = [0.0] * N
    vm[5] = None
    bus.feedback(np.zeros(N), vm, np.zeros(N), np.zeros(N))
    assert [d['fault_code'] for d in bus.diagnostics()] == [0] * 5 + [0x7300, 0]


def test_bad_exchange_inputs_raise_value_error():
    bus = EthercatBus(RATED, 1e-3)
    with pytest.raises(ValueError, match=r'command_nm must have shape \(7,\)'):
        bus.exchange(0.0, np.zeros(6))
    with pytest.raises(ValueError, match='received'):
        bus.exchange(0.0, np.zeros(N), np.ones(3, dtype=bool))
    bus.exchange(0.0, np.zeros(N))
    with pytest.raises(ValueError, match='increasing'):
        bus.exchange(0.0, np.zeros(N))
    with pytest.raises(ValueError, match='qm must have shape'):
        bus.feedback(np.zeros(2), np.zeros(N), np.zeros(N), np.zeros(N))


def test_stop_all_on_fault_quick_stops_the_other_drives_one_cycle_later():
    bus, k = _enabled_bus(stop_all_on_fault=True)
    t = k * 1e-3
    command = np.full(N, 10.0)
    command[3] = math.nan
    torque = bus.exchange(t, command)  # joint4 faults; the master reads it in this frame
    assert torque[3] == 0.0 and np.count_nonzero(torque) == N - 1
    torque = bus.exchange(t + 1e-3, np.full(N, 10.0))  # ... and quick-stops the rest now
    assert torque.tolist() == [0.0] * N
    states = bus.states()
    assert states[3] is State.FAULT
    assert all(s is State.QUICK_STOP_ACTIVE for i, s in enumerate(states) if i != 3)
    assert bus.rxpdo['controlword'].tolist() == [0x02, 0x02, 0x02, 0x00, 0x02, 0x02, 0x02]
    assert bus.brake_engaged().all()
    assert (bus.statuswords() & 0x6F).tolist() == [0x07, 0x07, 0x07, 0x08, 0x07, 0x07, 0x07]
    diag = bus.diagnostics()
    assert [d['cause'] for d in diag] == ['quick stop: joint4 faulted'] * 3 + [
        'non-finite target torque'] + ['quick stop: joint4 faulted'] * 3
    assert all(d['fault_cause'] == '' for i, d in enumerate(diag) if i != 3)
    # Held in Quick stop active (no watchdog: the target is unused), enable is refused.
    for k in range(2, 200):
        assert not bus.exchange(t + k * 1e-3, np.full(N, 10.0)).any()
    assert bus.states()[0] is State.QUICK_STOP_ACTIVE
    assert [d['watchdog_trips'] for d in bus.diagnostics()] == [0] * N
    assert not bus.enable()[0]


def test_reset_faults_and_enable_bring_every_drive_back_after_a_stop_all():
    bus, k = _enabled_bus(stop_all_on_fault=True, command_timeout=0.01)
    t = k * 1e-3
    silent = np.ones(N, dtype=bool)
    silent[5] = False
    k = 0
    while bus.states()[5] is not State.FAULT:
        bus.exchange(t + k * 1e-3, np.full(N, 5.0), silent)
        k += 1
    assert bus.diagnostics()[5]['fault_cause'] == 'command timeout'
    assert bus.diagnostics()[0]['cause'] == 'quick stop: joint6 faulted'
    assert bus.reset_faults()[0]
    for _ in range(3):
        bus.exchange(t + k * 1e-3, np.full(N, 5.0))
        k += 1
    assert bus.states()[5] is State.SWITCH_ON_DISABLED
    assert bus.enable()[0]
    # Quick stop active -0x00-> Switch on disabled -> Ready -> Switched on -> enabled.
    for _ in range(5):
        torque = bus.exchange(t + k * 1e-3, np.full(N, 5.0))
        k += 1
    assert bus.operation_enabled().all()
    assert torque == pytest.approx(np.rint(5.0 / RATED * 1000) * RATED / 1000)
    assert [d['cause'] for d in bus.diagnostics()] == [''] * N


def test_drives_being_enabled_are_stopped_too_and_dropout_triggers_the_policy():
    bus = EthercatBus(RATED, 1e-3, stop_all_on_fault=True, dropout=(1, 0.0015))
    bus.enable()
    for k in range(6):
        bus.exchange(k * 1e-3, np.zeros(N))
    # joint2 left the bus at cycle 2 (Switched on at that time); the others got Quick stop
    # from Ready / Switched on, which is Switch on disabled (transitions 7 and 10).
    states = bus.states()
    assert states[1] is State.FAULT
    assert all(s is State.SWITCH_ON_DISABLED for i, s in enumerate(states) if i != 1)
    assert bus.diagnostics()[6]['cause'] == 'quick stop: joint2 faulted'


def test_without_stop_all_the_other_drives_keep_their_torque():
    bus, k = _enabled_bus()  # the bus's default: the policy is off
    t = k * 1e-3
    command = np.full(N, 10.0)
    command[3] = math.nan
    for k in range(5):
        torque = bus.exchange(t + k * 1e-3, command)
    assert torque[3] == 0.0 and np.count_nonzero(torque) == N - 1
    assert [d['cause'] for d in bus.diagnostics()] == [''] * 3 + [
        'non-finite target torque'] + [''] * 3


def test_diagnostics_are_fresh_dicts_that_follow_every_change():
    bus, k = _enabled_bus()
    t = k * 1e-3
    first = bus.diagnostics()
    first[0]['state'] = 'scribbled'
    assert bus.diagnostics()[0]['state'] == 'Operation enabled'
    bus.exchange(t, np.full(N, 200.0))  # beyond the rated torque of joints 3..7
    assert [d['clamped_commands'] for d in bus.diagnostics()] == [0, 0, 1, 1, 1, 1, 1]
    assert bus.diagnostics()[6]['statusword'] & 0x800
    bus.exchange(t + 1e-3, np.zeros(N))
    assert not bus.diagnostics()[6]['statusword'] & 0x800
    bus.feedback(np.zeros(N), np.zeros(N), np.zeros(N), np.full(N, math.nan))
    assert [d['fault_cause'] for d in bus.diagnostics()] == ['non-finite feedback'] * N


def test_on_grid_feedback_reads_the_same_input_image():
    buses = [_enabled_bus()[0] for _ in range(2)]
    step = buses[0].scaling.angle_step
    qm = (np.rint(np.linspace(-2.0, 2.0, N) / step) * step).tolist()
    tau_m = (np.arange(-3, N - 3) * 37 * buses[0].scaling.torque_step).tolist()  # applied
    vm = np.linspace(-1.0, 1.0, N).tolist()
    sensed = np.linspace(-50.0, 50.0, N).tolist()
    plain = buses[0].feedback_lists(qm, vm, tau_m, sensed)
    fast = buses[1].feedback_lists(qm, vm, tau_m, sensed, on_grid=True)
    assert fast == plain
    assert buses[0].txpdo.tobytes() == buses[1].txpdo.tobytes()


def test_diagnostics_version_moves_exactly_when_the_diagnostics_change():
    bus = EthercatBus(RATED, 1e-3, frame_loss=0.0, command_timeout=0.004)
    versions, snapshots = [bus.diagnostics_version], [bus.diagnostics()]

    def cycle(k: int, command: float = 1.0, received: bool = True) -> None:
        bus.exchange(k * 1e-3, np.full(N, command), np.full(N, received))
        versions.append(bus.diagnostics_version)
        snapshots.append(bus.diagnostics())

    bus.enable()
    for k in range(10):  # enable sequence, then steady
        cycle(k)
    steady = versions[-1]
    for k in range(10, 20):
        cycle(k)
    assert versions[-10:] == [steady] * 10  # steady: nothing to rebuild
    cycle(20, command=500.0)  # clamped on every drive
    cycle(21, command=500.0)  # the clamp counters count again
    cycle(22)  # the limit bits clear
    assert versions[-3:] == [steady + 1, steady + 2, steady + 3]
    for k in range(23, 30):  # starved: missed commands count, the command timeout trips
        cycle(k, received=False)
    bus.frame_loss = 1.0
    cycle(30)
    assert [d['command_timeouts'] for d in bus.diagnostics()] == [1] * N
    assert bus.diagnostics()[0]['lost_frames'] == 1
    bus.frame_loss = 0.0
    for k in range(31, 35):  # faulted: every cycle takes the per-drive loop, nothing changes
        cycle(k, received=False)
    assert versions[-3:] == [versions[-4]] * 3
    for before, after, v0, v1 in zip(snapshots, snapshots[1:], versions, versions[1:]):
        assert (before != after) == (v1 == v0 + 1) and v1 - v0 in (0, 1)
    assert versions[-1] == versions[0] + sum(a != b for a, b in zip(snapshots, snapshots[1:]))


def test_io_delay_applies_each_target_exactly_d_cycles_after_its_frame():
    bus, k = _enabled_bus(io_delay_cycles=2)
    t = k * 1e-3
    commands = [np.full(N, 1.76 * k) for k in range(1, 7)]  # 10, 20, ... per mille on joint 3
    applied = [bus.exchange(t + k * 1e-3, c)[2] for k, c in enumerate(commands)]
    # The first two cycles latch what was in flight while enabling (the hold value 0 here,
    # since the 4th cycle only just entered Operation enabled), then cycle k applies k - 2.
    assert applied == pytest.approx([1.76 * 0, 1.76 * 0, 1.76, 3.52, 5.28, 7.04])
    # The RxPDO the drive holds is this cycle's: the delay is between buffer and SYNC0 latch.
    assert bus.rxpdo['target_torque'][2] == 60
    assert bus.steady  # the later cycles took the steady-state path


def test_io_delay_starts_from_zero_when_the_drive_enters_operation_enabled():
    bus = EthercatBus(RATED, 1e-3, io_delay_cycles=1)
    bus.enable()
    torques = [bus.exchange(k * 1e-3, np.full(N, 8.0))[5] for k in range(6)]
    # Operation enabled from the 4th cycle; its first cycle latches the hold value 0, not the
    # target written while enabling.
    assert torques == pytest.approx([0.0, 0.0, 0.0, 0.0, 8.0, 8.0])


def test_io_delay_fifo_is_emptied_by_a_stop_and_reenabling_starts_clean():
    bus, k = _enabled_bus(io_delay_cycles=3, stop_all_on_fault=True)
    t = k * 1e-3
    k = 0
    for _ in range(5):
        bus.exchange(t + k * 1e-3, np.full(N, 30.0))
        k += 1
    command = np.full(N, 30.0)
    command[0] = math.nan  # joint 1 faults, the others quick-stop at the next cycle
    torque = bus.exchange(t + k * 1e-3, command)
    k += 1
    assert torque[0] == 0.0 and torque[1] == pytest.approx(30.08)
    for _ in range(3):  # the targets still in flight are never applied
        assert not bus.exchange(t + k * 1e-3, np.full(N, 30.0)).any()
        k += 1
    assert bus.reset_faults()[0]
    for _ in range(3):
        bus.exchange(t + k * 1e-3, np.full(N, 30.0))
        k += 1
    assert bus.enable()[0]
    torques, enabled = [], []
    for _ in range(9):
        torques.append(bus.exchange(t + k * 1e-3, np.full(N, -12.0))[1])
        enabled.append(bus.states()[1] is State.OPERATION_ENABLED)
        k += 1
    # Quick stop active -0x00-> Switch on disabled -> Ready -> Switched on -> Operation enabled
    # in the 4th cycle; then three cycles of the hold value, not the 30 Nm of before the stop.
    assert enabled == [False] * 3 + [True] * 6
    assert torques == pytest.approx([0.0] * 6 + [-12.16] * 3)


def test_io_delay_repeats_the_held_target_over_a_lost_frame():
    bus, k = _enabled_bus(io_delay_cycles=1)
    t = k * 1e-3
    bus.exchange(t, np.full(N, 4.0))
    bus.frame_loss = 1.0
    bus.exchange(t + 1e-3, np.full(N, -4.0))  # lost: the buffer keeps 4 Nm
    bus.frame_loss = 0.0
    torques = [bus.exchange(t + k * 1e-3, np.full(N, -4.0))[6] for k in (2, 3)]
    assert torques == pytest.approx([4.0, -4.0])


@pytest.mark.parametrize('delay', [-1, 5, 1.0, True])
def test_io_delay_must_be_an_integer_up_to_four(delay):
    with pytest.raises(ValueError, match='io_delay_cycles'):
        EthercatBus(RATED, 1e-3, io_delay_cycles=delay)


def test_max_torque_clamps_per_drive_above_the_rated_torque():
    limits = [2000, 2000, 3000, 1000, 2500, 2000, 1500]  # per mille of rated
    bus, k = _enabled_bus(max_torque=limits)
    t = k * 1e-3
    for k in range(2):  # the first cycle takes the per-drive loop, the second the steady one
        torque = bus.exchange(t + k * 1e-3, np.full(N, 350.0))
        assert torque.tolist() == pytest.approx([350.08, 350.08, 350.064, 176.0, 275.0, 80.0,
                                                 60.0])
    diag = bus.diagnostics()
    assert [d['clamped_commands'] for d in diag] == [0, 0, 0, 2, 2, 2, 2]
    assert [bool(d['statusword'] & 0x0800) for d in diag] == [False] * 3 + [True] * 4
    assert bus.exchange(t + 2e-3, np.full(N, -80.0)).tolist() == pytest.approx(
        [-80.0, -80.0, -80.08, -80.08, -79.97, -80.0, -60.0])
    assert [bool(d['statusword'] & 0x0800) for d in bus.diagnostics()] == [False] * 6 + [True]


@pytest.mark.parametrize('limits', [[0] * N, [32768] * N, [1500.5] * N, [1000] * (N - 1)])
def test_max_torque_must_be_whole_per_mille_in_the_int16_range(limits):
    with pytest.raises(ValueError, match='max_torque'):
        EthercatBus(RATED, 1e-3, max_torque=limits)


def test_txpdo_carries_statusword_bit_12_mode_display_and_error_code():
    bus, k = _enabled_bus()
    t = k * 1e-3
    command = np.full(N, 3.0)
    command[4] = math.nan
    bus.exchange(t, command)
    tx = bus.txpdo
    assert tx['modes_of_operation_display'].tolist() == [10] * N
    assert tx['error_code'].tolist() == [0] * 4 + [0xFF01] + [0] * 2
    words = tx['statusword'].tolist()
    assert words[0] == 0x1237  # Operation enabled in CST: follows the command value
    assert words[4] & 0x4F == 0x0F and not words[4] & 0x1000  # reacting to its fault
    assert [d['statusword'] & 0x1000 for d in bus.diagnostics()] == [0x1000] * 4 + [0] + [
        0x1000] * 2
    bus.frame_loss = 1.0  # the master keeps what it read last
    bus.disable()
    bus.exchange(t + 1e-3, np.zeros(N))
    assert bus.txpdo['statusword'].tolist() == words
    bus.frame_loss = 0.0
    bus.exchange(t + 2e-3, np.zeros(N))
    assert (bus.txpdo['statusword'] & 0x1000).tolist() == [0] * N


@pytest.mark.parametrize(('code', 'ramps', 'after'), [
    (6, True, State.QUICK_STOP_ACTIVE), (2, True, State.SWITCH_ON_DISABLED),
    (0, False, State.SWITCH_ON_DISABLED), (7, False, State.QUICK_STOP_ACTIVE)])
def test_quick_stop_ramps_the_torque_to_zero_at_the_slope_per_option_code(code, ramps, after):
    bus, k = _enabled_bus(stop_all_on_fault=True, quick_stop_option=code,
                          quick_stop_slope=25_000.0)  # 25 per mille per 1 ms cycle
    t = k * 1e-3
    bus.exchange(t, np.full(N, 40.0))  # joint 4: 227 per mille of 176 Nm
    command = np.full(N, 40.0)
    command[0] = math.nan
    bus.exchange(t + 1e-3, command)  # joint 1 faults; the master stops the others next cycle
    torques, brakes, states = [], [], []
    for k in range(2, 15):
        torques.append(round(bus.exchange(t + k * 1e-3, np.full(N, 40.0))[3] / 0.176))
        brakes.append(bool(bus.brake_engaged()[3]))
        states.append(bus.states()[3])
    if ramps:
        assert torques == [202, 177, 152, 127, 102, 77, 52, 27, 2, 0, 0, 0, 0]
        assert brakes == [False] * 9 + [True] * 4  # closes the cycle the torque is zero
        assert states == [State.QUICK_STOP_ACTIVE] * 10 + [after] * 3
    else:
        assert torques == [0] * 13 and all(brakes)
        assert states == [State.QUICK_STOP_ACTIVE] + [after] * 12
    assert bus.diagnostics()[3]['cause'] == 'quick stop: joint1 faulted'


def test_quick_stop_ramp_starts_from_the_torque_applied_last_under_io_delay():
    bus, k = _enabled_bus(stop_all_on_fault=True, quick_stop_slope=100_000.0, io_delay_cycles=2)
    t = k * 1e-3
    for k, value in enumerate([-20.0, -20.0, -30.0, 50.0]):
        bus.exchange(t + k * 1e-3, np.full(N, value))
    command = np.full(N, 60.0)
    command[6] = math.nan
    bus.exchange(t + 4e-3, command)  # applies -30 (2 cycles old); 50 and 60 are in flight
    ramp = [bus.exchange(t + k * 1e-3, np.full(N, 60.0))[2] for k in range(5, 9)]
    # Joint 3 (176 Nm): from -170 per mille by 100 per cycle; nothing in flight is applied.
    assert ramp == pytest.approx([-70 * 0.176, 0.0, 0.0, 0.0])


def test_quick_stop_slope_must_be_positive():
    with pytest.raises(ValueError, match='quick_stop_slope'):
        EthercatBus(RATED, 1e-3, quick_stop_slope=0.0)


@pytest.mark.parametrize(('kwargs', 'message'), [
    ({'max_torque': [0.0] * N}, r"^max_torque must be 7 whole per mille values in 1\.\.32767, "
                                r"got \[0\.0, 0\.0, 0\.0, 0\.0, 0\.0, 0\.0, 0\.0\]$"),
    ({'max_torque': [1000.5] * N}, r'^max_torque must be 7 whole per mille values'),
    ({'max_torque': [32768] * N}, r'^max_torque must be 7 whole per mille values'),
    ({'max_torque': [1000] * 3}, r'^max_torque must be 7 whole per mille values'),
    ({'cycle_time': 0.0}, r'^cycle_time must be finite and > 0 s, got 0\.0$'),
    ({'cycle_time': True}, r'^cycle_time must be finite and > 0 s, got True$'),
    ({'cycle_time': math.inf}, r'^cycle_time must be finite and > 0 s, got inf$'),
    ({'watchdog_timeout': 0.0019}, r'^watchdog_timeout must be finite and at least two cycles '
                                   r'\(0\.002 s\), got 0\.0019$'),
    ({'command_timeout': math.inf}, r'^command_timeout must be finite and at least two cycles '
                                    r'\(0\.002 s\), got inf$'),
    ({'command_timeout': True}, r'^command_timeout must be finite'),
    ({'names': ['a'] * N}, r"^names must be 7 distinct names, got \['a', 'a'"),
    ({'names': ['a', 'b']}, r"^names must be 7 distinct names, got \['a', 'b'\]$"),
    ({'dropout': (7, 1.0)}, r'^dropout must be \(drive index in 0\.\.6, finite time\), '
                            r'got \(7, 1\.0\)$'),
    ({'dropout': (-1, 1.0)}, r'^dropout must be \(drive index in 0\.\.6'),
    ({'dropout': (True, 1.0)}, r'^dropout must be \(drive index in 0\.\.6'),
    ({'dropout': (0, math.nan)}, r'^dropout must be \(drive index in 0\.\.6'),
    ({'io_delay_cycles': 5}, r'^io_delay_cycles must be an integer in 0\.\.4, got 5$'),
    ({'io_delay_cycles': -1}, r'^io_delay_cycles must be an integer in 0\.\.4, got -1$'),
    ({'io_delay_cycles': True}, r'^io_delay_cycles must be an integer in 0\.\.4, got True$'),
    ({'quick_stop_slope': 0.0}, r'^quick_stop_slope must be > 0 per mille per second '
                                r'\(inf: at once\), got 0\.0$'),
    ({'quick_stop_slope': False}, r'^quick_stop_slope must be > 0'),
    ({'quick_stop_slope': True}, r'^quick_stop_slope must be > 0 per mille per second '
                               r'\(inf: at once\), got True$'),
    ({'quick_stop_slope': '100'}, r"^quick_stop_slope must be > 0 per mille per second "
                                  r"\(inf: at once\), got '100'$"),
    ({'stop_all_on_fault': 1}, r'^stop_all_on_fault must be a bool, got 1$'),
    ({'frame_loss': 1.5}, r'^frame_loss must be a probability in \[0, 1\], got 1\.5$'),
    ({'frame_loss': -0.1}, r'^frame_loss must be a probability in \[0, 1\], got -0\.1$'),
    ({'frame_loss': True}, r'^frame_loss must be a probability in \[0, 1\], got True$'),
])
def test_bad_bus_parameters_are_refused_with_the_exact_reason(kwargs, message):
    args = {'rated_torque': RATED, 'cycle_time': 1e-3, **kwargs}
    with pytest.raises(ValueError, match=message):
        EthercatBus(**args)


def test_the_edges_of_the_bus_parameters_are_accepted():
    bus = EthercatBus(RATED, 1e-3, watchdog_timeout=0.002, command_timeout=0.002,
                      max_torque=[1] * 3 + [32767] * 4, io_delay_cycles=4, frame_loss=1.0,
                      dropout=(6, 0.5), names=[f'd{i}' for i in range(N)])
    assert bus.io_delay_cycles == 4 and bus.frame_loss == 1.0
    assert bus.max_torque == (1.0,) * 3 + (32767.0,) * 4
    assert bus.names == tuple(f'd{i}' for i in range(N))
    assert EthercatBus(RATED, 1e-3, io_delay_cycles=0).io_delay_cycles == 0
    assert EthercatBus(RATED, 1e-3, quick_stop_slope=1.0).size == N  # 1 per mille per second
    assert EthercatBus(RATED, 1e-3, dropout=(0, 0.0)).size == N
    assert EthercatBus(RATED, 1e-3).names == tuple(f'joint{i + 1}' for i in range(N))


def test_device_control_messages():
    bus = EthercatBus(RATED, 1e-3)
    assert bus.enable() == (True, 'enabling 7 drives: Operation enabled within 4 bus cycles')
    bus, k = _enabled_bus()
    t = k * 1e-3
    assert bus.enable() == (True, 'all 7 drives already in Operation enabled')
    assert bus.reset_faults() == (True, 'no drive in fault')
    assert bus.disable() == (True, 'disabling 7 drives: Switch on disabled at the next bus cycle')
    bus, k = _enabled_bus()
    t = k * 1e-3
    bus.exchange(t, np.array([0.0, math.nan, 0, 0, 0, 0, 0]))
    assert bus.enable() == (False, 'not enabled: joint2 in Fault reaction active (non-finite '
                                   'target torque); reset faults first')
    assert bus.reset_faults() == (True, 'resetting joint2: Switch on disabled after the fault '
                                        'reaction')
    bus = EthercatBus(RATED, 1e-3, dropout=(2, 0.0))
    bus.exchange(0.0, np.zeros(N))
    assert bus.reset_faults() == (False, 'joint3: drive dropped out (not on the bus), cannot '
                                         'reset')
    bus, k = _enabled_bus(watchdog_timeout=0.002)
    t = k * 1e-3
    bus.frame_loss = 1.0
    for k in range(3):
        bus.exchange(t + k * 1e-3, np.zeros(N))
    assert bus.enable() == (False, 'not enabled: ' + ', '.join(
        f'joint{i + 1} in SAFE-OP (AL status 0x001B)' for i in range(N))
        + '; reset faults first')


def test_exchange_and_feedback_refuse_bad_inputs_with_the_exact_reason():
    bus = EthercatBus(RATED, 1e-3)
    with pytest.raises(ValueError, match=r'^command_nm must have shape \(7,\), got \(3,\)$'):
        bus.exchange(0.0, np.zeros(3))
    with pytest.raises(ValueError, match=r'^received must have shape \(7,\), got \(2,\)$'):
        bus.exchange(0.0, np.zeros(N), [True, False])
    with pytest.raises(ValueError, match=r'^command_nm and received must have 7 values each$'):
        bus.exchange_lists(0.0, [0.0] * 6)
    with pytest.raises(ValueError, match=r'^command_nm and received must have 7 values each$'):
        bus.exchange_lists(0.0, [0.0] * N, [True] * 6)
    bus.exchange(0.5, np.zeros(N))
    with pytest.raises(ValueError, match=r'^bus time must be finite and increasing, got t=0\.5 '
                                         r'after 0\.5$'):
        bus.exchange(0.5, np.zeros(N))
    with pytest.raises(ValueError, match=r'^bus time must be finite and increasing, got t=nan'):
        bus.exchange(math.nan, np.zeros(N))
    with pytest.raises(ValueError, match=r'^qm, vm, tau_m and tau_sensor must have 7 values '
                                         r'each$'):
        bus.feedback_lists([0.0] * N, [0.0] * N, [0.0] * 6, [0.0] * N)
    with pytest.raises(ValueError, match=r'^tau_sensor must have shape \(7,\), got \(1,\)$'):
        bus.feedback(np.zeros(N), np.zeros(N), np.zeros(N), np.zeros(1))


def test_diagnostics_fields_of_a_healthy_and_a_watchdog_tripped_bus():
    bus, k = _enabled_bus(command_timeout=1.0)
    t = k * 1e-3
    entry = bus.diagnostics()[3]
    assert entry == {
        'name': 'joint4', 'state': 'Operation enabled', 'statusword': 0x1237,
        'mode_of_operation': 10, 'fault_code': 0, 'fault_cause': '', 'cause': '',
        'al_state': 'OP', 'al_status_code': 0, 'on_bus': True, 'brake_engaged': False,
        'working_counter': 3, 'lost_frames': 0, 'missed_commands': 0, 'clamped_commands': 0,
        'rejected_commands': 0, 'watchdog_trips': 0, 'command_timeouts': 0}
    bus.frame_loss = 1.0
    for k in range(101):
        bus.exchange(t + k * 1e-3, np.zeros(N))
    entry = bus.diagnostics()[3]
    assert {k: entry[k] for k in ('state', 'cause', 'al_state', 'al_status_code', 'on_bus',
                                  'brake_engaged', 'working_counter', 'lost_frames',
                                  'watchdog_trips', 'statusword')} == {
        'state': 'Switch on disabled', 'cause': 'sync manager watchdog',
        'al_state': 'SAFE-OP + ERR', 'al_status_code': 0x001B, 'on_bus': True,
        'brake_engaged': True, 'working_counter': 0, 'lost_frames': 101, 'watchdog_trips': 1,
        'statusword': 0x0240}


def _steady_bus(**kwargs) -> tuple[EthercatBus, float]:
    """An enabled bus that has reached its steady state (the per-cycle shortcut)."""
    bus, k = _enabled_bus(**kwargs)
    t = k * 1e-3
    for _ in range(3):
        bus.exchange(t, np.zeros(N))
        t += 1e-3
    assert bus.steady
    return bus, t


def test_steady_cycles_write_the_outputs_for_the_watchdog():
    bus, t = _steady_bus()
    for _ in range(5):
        bus.exchange(t, np.full(N, 2.0))
        t += 1e-3
    assert bus.steady
    last_write = t - 1e-3
    bus.frame_loss = 1.0
    k = 0
    while not bus.diagnostics()[0]['watchdog_trips']:
        bus.exchange(t, np.full(N, 2.0))
        t += 1e-3
        k += 1
        assert k <= 200
    assert k == 100 and t - 1e-3 - last_write == pytest.approx(0.1)


def test_steady_cycles_clamp_count_and_flag_beyond_max_torque_and_clear_the_flag():
    limits = [500] * 6 + [2000]
    bus, t = _steady_bus(max_torque=limits)
    command = np.zeros(N)
    command[6] = -2.0 * RATED[6]           # exactly -max torque of drive 7: not clamped
    command[0] = 0.75 * RATED[0]           # 750 per mille > 500: clamped to 500
    for _ in range(3):
        torque = bus.exchange(t, command)
        t += 1e-3
        assert bus.steady
    assert torque[6] == pytest.approx(-2.0 * RATED[6]) and torque[0] == pytest.approx(160.0)
    diag = bus.diagnostics()
    assert [d['clamped_commands'] for d in diag] == [3, 0, 0, 0, 0, 0, 0]
    assert bus.statuswords().dtype == np.uint16
    words = bus.statuswords().tolist()
    assert words[0] == 0x1237 | 0x0800 and words[1:] == [0x1237] * 6
    assert int(bus.txpdo['statusword'][0]) == 0x1237 | 0x0800
    bus.exchange(t, np.zeros(N))
    assert bus.statuswords().tolist() == [0x1237] * N
    assert int(bus.txpdo['statusword'][0]) == 0x1237
    assert bus.diagnostics()[0]['statusword'] == 0x1237


def test_a_limited_target_in_flight_is_limited_when_it_is_latched():
    bus, t = _steady_bus(io_delay_cycles=1)
    over = np.zeros(N)
    over[2] = 1.5 * RATED[2]    # 1500 per mille: limited to the 1000 of max torque
    over[3] = -1.5 * RATED[3]
    bus.exchange(t, over)
    torque = bus.exchange(t + 1e-3, np.zeros(N))  # the target of the last cycle is latched now
    assert torque[2] == pytest.approx(RATED[2]) and torque[3] == pytest.approx(-RATED[3])
    assert bus.statuswords().tolist()[2:4] == [0x1237 | 0x0800] * 2
    torque = bus.exchange(t + 2e-3, np.zeros(N))
    assert torque.tolist() == [0.0] * N and bus.statuswords().tolist() == [0x1237] * N
