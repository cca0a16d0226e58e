"""EtherCAT bus: the list forms against the numpy forms, and the exact behaviour of the device
control, the counters, the timeouts at their edges and the output images."""
from __future__ import annotations

import math

import numpy as np
import pytest
from test_bus import _enabled_bus

from ecat_arm_core.bus import EthercatBus
from ecat_arm_core.cia402 import State

RATED = np.array([320.0, 320.0, 176.0, 176.0, 110.0, 40.0, 40.0])
N = RATED.size
H = 1e-3
# A cycle time of a power of two: every t = k * h and every timeout edge below is exact, so a
# timeout trips at exactly the cycle the comparison reaches equality.
H2 = 2.0**-10
LIMIT_BIT = 0x0800


def _steady_bus(**kwargs) -> tuple[EthercatBus, int]:
    """An enabled bus that has reached its steady state (the per-cycle shortcut)."""
    bus, k = _enabled_bus(**kwargs)
    for _ in range(3):
        bus.exchange(k * H, np.zeros(N))
        k += 1
    assert bus.steady
    return bus, k


def _field(bus: EthercatBus, key: str) -> list:
    return [entry[key] for entry in bus.diagnostics()]


def test_list_forms_give_the_numpy_forms_results_over_a_faulty_run():
    """exchange_lists/feedback_lists on two identically built buses give exactly what
    exchange/feedback give, cycle by cycle, through lost frames, NaN commands and feedback,
    saturation, missed commands, steady cycles, stop-all quick stop ramps with open brakes,
    resets and re-enables; the numpy forms return float arrays of the lists' values."""
    buses = [EthercatBus(RATED, H, rng=np.random.default_rng(3), frame_loss=0.2,
                         stop_all_on_fault=True, io_delay_cycles=1, quick_stop_slope=50_000.0,
                         max_torque=[1000, 1500, 2000, 1000, 1000, 3000, 1000])
             for _ in range(2)]
    draw = np.random.default_rng(11)
    for bus in buses:
        bus.enable()
    ramped = went_steady = False
    for k in range(400):
        command = draw.uniform(-1.6, 1.6, N) * RATED
        received = draw.random(N) > 0.05
        if k in (60, 250):
            command[k % N] = math.nan
        measured = draw.normal(0.0, 50.0, (4, N))
        if k == 150:
            measured[1, 5] = math.inf
        # Each fault is reset 40-50 cycles later and the drives re-enabled 10 cycles after.
        if k in (100, 200, 300):
            resets = [bus.reset_faults() for bus in buses]
            assert resets[0] == resets[1] and resets[0][0]
        if k in (110, 210, 310):
            enables = [bus.enable() for bus in buses]
            assert enables[0] == enables[1] and enables[0][0]
        numpy_form = buses[0].exchange(k * H, command, received)
        list_form = buses[1].exchange_lists(k * H, command.tolist(), received.tolist())
        assert numpy_form.dtype == float and numpy_form.tolist() == list_form
        ramped |= any(d.quick_stopping for d in buses[0].drives)
        went_steady |= buses[0].steady
        decoded = buses[0].feedback(*measured)
        listed = buses[1].feedback_lists(*measured.tolist())
        assert [v.tolist() for v in decoded] == [list(v) for v in listed]
        assert buses[0].rxpdo.tobytes() == buses[1].rxpdo.tobytes()
        assert buses[0].txpdo.tobytes() == buses[1].txpdo.tobytes()
        assert buses[0].diagnostics() == buses[1].diagnostics()
        assert buses[0].steady == buses[1].steady
    assert ramped and went_steady and buses[0].cycles == buses[1].cycles == 400
    assert buses[0].operation_enabled().all()
    assert buses[0].lost_frames == buses[1].lost_frames > 0
    assert sum(_field(buses[0], 'rejected_commands')) == 2
    assert sum(_field(buses[0], 'clamped_commands')) > 0


def test_cycles_count_every_exchange_lost_steady_or_not():
    """cycles grows by exactly one per exchange, whichever path the cycle takes."""
    bus, k = _steady_bus(rng=np.random.default_rng(1))
    assert bus.cycles == k == 7
    bus.frame_loss = 0.5
    for cycle in range(k, k + 20):
        bus.exchange(cycle * H, np.ones(N))
        assert bus.cycles == cycle + 1
    assert 0 < bus.lost_frames < 20


def test_frame_loss_draws_once_per_cycle_only_while_it_is_positive():
    """Without frame loss the bus leaves its generator untouched; with it, one draw a cycle."""
    rng = np.random.default_rng(5)
    bus, k = _steady_bus(rng=rng)
    for cycle in range(k, k + 10):
        bus.exchange(cycle * H, np.ones(N))
    assert rng.random() == np.random.default_rng(5).random()
    rng = np.random.default_rng(5)
    bus = EthercatBus(RATED, H, rng=rng, frame_loss=0.3)
    for cycle in range(3):
        bus.exchange(cycle * H, np.zeros(N))
    reference = np.random.default_rng(5)
    reference.random(3)
    assert rng.random() == reference.random()


def test_a_frame_is_lost_only_when_the_draw_is_below_the_loss_probability():
    """The draw equal to the probability delivers the frame; the next double above loses it."""
    draw = np.random.default_rng(9).random()
    for frame_loss, lost in ((draw, 0), (math.nextafter(draw, 1.0), 1)):
        bus = EthercatBus(RATED, H, rng=np.random.default_rng(9), frame_loss=frame_loss)
        bus.exchange(0.0, np.zeros(N))
        assert bus.lost_frames == lost
        assert bus.working_counter == (0 if lost else 3 * N)


def test_the_first_drive_dropping_out_of_a_steady_bus_stops_its_torque_at_once():
    """Drive index 0 dropping out takes the cycle off the steady path: no torque, off the bus
    (on_bus False), the others go on."""
    t_drop = 10 * H
    bus, k = _steady_bus(dropout=(0, t_drop))
    command = np.full(N, 4.2)
    while k * H < t_drop:
        assert bus.exchange(k * H, command)[0] == pytest.approx(4.16)
        k += 1
    assert bus.steady
    torque = bus.exchange(t_drop, command)
    assert torque[0] == 0.0 and torque[1:].tolist() == pytest.approx(
        [4.16, 4.224, 4.224, 4.18, 4.2, 4.2])
    assert bus.working_counter == 3 * (N - 1)
    entry = bus.diagnostics()[0]
    assert entry['on_bus'] is False and entry['working_counter'] == 0
    assert entry['fault_cause'] == 'drive dropped out'
    assert _field(bus, 'on_bus')[1:] == [True] * (N - 1)


def test_commands_at_exactly_max_torque_are_not_counted_as_clamped():
    """On the per-drive path (a drive not received) +-max torque itself is no clamp; a step
    beyond it is."""
    bus, k = _enabled_bus(max_torque=[1000, 2000, 1000, 1000, 1000, 1000, 1000])
    received = np.ones(N, dtype=bool)
    received[6] = False  # a cycle with a command not received never takes the steady path
    limits = RATED * np.array([1, 2, 1, 1, 1, 1, 0])
    for sign in (-1.0, 1.0):
        bus.exchange(k * H, sign * limits, received)
        k += 1
    assert _field(bus, 'clamped_commands') == [0] * N
    assert not any(word & LIMIT_BIT for word in bus.statuswords().tolist())
    beyond = -(limits + bus.scaling.torque_step)
    torque = bus.exchange(k * H, beyond, received)
    assert _field(bus, 'clamped_commands') == [1] * 6 + [0]
    assert torque[:6].tolist() == pytest.approx(-limits[:6])


def test_every_rejected_command_is_counted_and_sends_a_zero_target():
    """Each non-finite received command counts, also while the drive is faulted, and its
    target in the drive's buffer is 0."""
    bus, k = _enabled_bus()
    bus.exchange(k * H, np.full(N, 30.0))
    command = np.full(N, 30.0)
    command[2] = math.nan
    for cycle in range(k + 1, k + 4):
        bus.exchange(cycle * H, command)
        assert bus.rxpdo['target_torque'].tolist() == [94, 94, 0, 170, 273, 750, 750]
    assert _field(bus, 'rejected_commands') == [0, 0, 3, 0, 0, 0, 0]
    assert bus.states()[2] is State.FAULT


def test_drives_not_received_while_enabling_get_a_zero_target_and_time_out_on_schedule():
    """A drive the servo never commands holds target 0 through the enable sequence, applies no
    torque in Operation enabled, and its command timeout counts from the cycle it entered
    Operation enabled: the 10 ms timeout trips 10 cycles later, after 10 missed commands."""
    bus = EthercatBus(RATED, H)
    bus.enable()
    silent = np.zeros(N, dtype=bool)
    entered = None
    for k in range(30):
        torque = bus.exchange(k * H, np.full(N, 50.0), silent)
        assert bus.rxpdo['target_torque'].tolist() == [0] * N
        assert torque.tolist() == [0.0] * N
        if entered is None and bus.operation_enabled().all():
            entered = k
        if _field(bus, 'command_timeouts')[0]:
            break
    assert entered == 3 and k == entered + 10
    assert _field(bus, 'command_timeouts') == [1] * N
    assert _field(bus, 'missed_commands') == [10] * N


def test_sm_watchdog_trips_at_exactly_its_timeout_less_half_a_cycle():
    """A watchdog of 2.5 cycles trips in the second cycle without a frame (2 cycles after the
    last write), not the third; it sets the outputs to their safe value 0."""
    bus, k = _enabled_bus(H2, watchdog_timeout=2.5 * H2, command_timeout=1.0)
    bus.exchange(k * H2, np.full(N, 6.0))
    assert bus.rxpdo['target_torque'].tolist() != [0] * N
    bus.frame_loss = 1.0
    bus.exchange((k + 1) * H2, np.full(N, 6.0))
    assert _field(bus, 'watchdog_trips') == [0] * N
    bus.exchange((k + 2) * H2, np.full(N, 6.0))
    assert _field(bus, 'watchdog_trips') == [1] * N
    assert bus.rxpdo['controlword'].tolist() == [0] * N
    assert bus.rxpdo['target_torque'].tolist() == [0] * N


def test_command_timeout_trips_at_exactly_its_timeout_less_half_a_cycle():
    """A command timeout of 2.5 cycles trips in the second cycle without a new command."""
    bus, k = _enabled_bus(H2, command_timeout=2.5 * H2, watchdog_timeout=1.0)
    bus.exchange(k * H2, np.zeros(N))
    silent = np.zeros(N, dtype=bool)
    bus.exchange((k + 1) * H2, np.zeros(N), silent)
    assert _field(bus, 'command_timeouts') == [0] * N
    bus.exchange((k + 2) * H2, np.zeros(N), silent)
    assert _field(bus, 'command_timeouts') == [1] * N
    assert all(s is State.FAULT_REACTION_ACTIVE for s in bus.states())


def test_a_second_watchdog_trip_counts_two_and_needs_its_own_reset():
    """The acknowledge of a reset is used once: a slave that trips again stays in SAFE-OP
    (reading its inputs only) until the next reset_faults, and its trips count 2."""
    bus, k = _enabled_bus(watchdog_timeout=0.003, command_timeout=1.0)
    for trip in (1, 2):
        bus.frame_loss = 1.0
        for _ in range(4):
            bus.exchange(k * H, np.zeros(N))
            k += 1
        assert _field(bus, 'watchdog_trips') == [trip] * N
        bus.frame_loss = 0.0
        bus.exchange(k * H, np.zeros(N))
        k += 1
        assert _field(bus, 'al_state') == ['SAFE-OP + ERR'] * N
        assert bus.working_counter == N
        assert bus.reset_faults()[0]
        bus.exchange(k * H, np.zeros(N))
        k += 1
        assert _field(bus, 'al_state') == ['OP'] * N and bus.working_counter == 3 * N
        assert bus.enable()[0]
        for _ in range(3):
            bus.exchange(k * H, np.zeros(N))
            k += 1
        assert bus.operation_enabled().all()


def test_a_second_command_timeout_counts_two():
    """After reset and re-enable a drive's command timeout counts again from 1 to 2."""
    bus, k = _enabled_bus()
    silent = np.zeros(N, dtype=bool)
    silent[1:] = True  # only joint1 goes silent
    for trips in (1, 2):
        for _ in range(12):
            bus.exchange(k * H, np.zeros(N), silent)
            k += 1
        assert _field(bus, 'command_timeouts') == [trips] + [0] * (N - 1)
        assert bus.states()[0] is State.FAULT
        assert bus.reset_faults()[0]
        for _ in range(3):
            bus.exchange(k * H, np.zeros(N))
            k += 1
        assert bus.enable()[0]
        for _ in range(4):
            bus.exchange(k * H, np.zeros(N))
            k += 1
        assert bus.operation_enabled().all()


def test_the_master_writes_disable_voltage_0x00_to_drives_it_does_not_enable():
    """A bus never enabled, and one disabled, holds controlword 0x0000 in every drive."""
    bus = EthercatBus(RATED, H)
    for k in range(3):
        bus.exchange(k * H, np.zeros(N))
        assert bus.rxpdo['controlword'].tolist() == [0] * N
    assert all(s is State.SWITCH_ON_DISABLED for s in bus.states())
    bus, k = _enabled_bus()
    bus.disable()
    for cycle in range(k, k + 3):
        bus.exchange(cycle * H, np.zeros(N))
        assert bus.rxpdo['controlword'].tolist() == [0] * N


def test_disable_keeps_a_pending_reset_and_does_not_reset_a_faulted_drive():
    """disable() during a fault reset lets the reset finish (Switch on disabled, fault
    cleared); disable() of a faulted drive without a reset leaves it in Fault."""
    for resetting in (True, False):
        bus, k = _enabled_bus()
        command = np.zeros(N)
        command[1] = math.nan
        bus.exchange(k * H, command)
        for cycle in range(k + 1, k + 3):
            bus.exchange(cycle * H, np.zeros(N))
        assert bus.states()[1] is State.FAULT
        if resetting:
            assert bus.reset_faults()[0]
        assert bus.disable()[0]
        for cycle in range(k + 3, k + 6):
            bus.exchange(cycle * H, np.zeros(N))
        assert bus.states()[1] is (State.SWITCH_ON_DISABLED if resetting else State.FAULT)
        assert _field(bus, 'fault_code')[1] == (0 if resetting else 0xFF01)
        assert all(s is State.SWITCH_ON_DISABLED for i, s in enumerate(bus.states()) if i != 1)


def test_disable_clears_the_quick_stop_causes():
    """After a stop-all the stopped drives read 'quick stop: joint4 faulted'; disable() clears
    those causes, the faulted drive keeps its own."""
    bus, k = _enabled_bus(stop_all_on_fault=True)
    command = np.zeros(N)
    command[3] = math.nan
    bus.exchange(k * H, command)
    bus.exchange((k + 1) * H, np.zeros(N))
    assert _field(bus, 'cause') == ['quick stop: joint4 faulted'] * 3 + [
        'non-finite target torque'] + ['quick stop: joint4 faulted'] * 3
    bus.disable()
    assert _field(bus, 'cause') == [''] * 3 + ['non-finite target torque'] + [''] * 3


def test_device_control_and_faulting_feedback_take_the_bus_off_its_steady_path():
    """steady reads the bool False after disable(), after enable() and reset_faults() of a bus
    that is not steady, and after a feedback that faults a drive."""
    bus, k = _steady_bus()
    bus.disable()
    assert bus.steady is False
    bus = EthercatBus(RATED, H)
    bus.enable()
    assert bus.steady is False
    bus, k = _steady_bus()
    qm = np.zeros(N)
    qm[2] = math.nan
    bus.feedback(qm, np.zeros(N), np.zeros(N), np.zeros(N))
    assert bus.steady is False
    bus.exchange(k * H, np.zeros(N))
    assert bus.states()[2] is State.FAULT_REACTION_ACTIVE
    assert bus.reset_faults()[0]
    assert bus.steady is False


def test_reset_messages_name_every_drive_being_reset():
    """Two faulted drives are named together; a dropped-out drive is refused and the drives
    that do reset are named after it."""
    bus, k = _enabled_bus()
    command = np.zeros(N)
    command[[0, 2]] = math.nan
    bus.exchange(k * H, command)
    assert bus.reset_faults() == (True, 'resetting joint1, joint3: Switch on disabled after '
                                        'the fault reaction')
    bus, k = _enabled_bus(dropout=(2, 10 * H))
    command = np.zeros(N)
    command[0] = math.nan
    bus.exchange(10 * H, command)
    assert bus.reset_faults() == (False, 'joint3: drive dropped out (not on the bus), cannot '
                                         'reset; resetting joint1')


def test_feedback_names_the_measurement_of_a_wrong_shape():
    """Each of the four measurements is named by its own name in the shape error."""
    bus = EthercatBus(RATED, H)
    good = np.zeros(N)
    with pytest.raises(ValueError, match=r'^vm must have shape \(7,\), got \(2,\)$'):
        bus.feedback(good, np.zeros(2), good, good)
    with pytest.raises(ValueError, match=r'^tau_m must have shape \(7,\), got \(3,\)$'):
        bus.feedback(good, good, np.zeros(3), good)


def test_non_finite_feedback_faults_only_its_drive():
    """A NaN in one drive's feedback faults that drive alone; the others stay enabled."""
    bus, k = _enabled_bus()
    vm = np.ones(N)
    vm[4] = math.nan
    bus.feedback(np.zeros(N), vm, np.zeros(N), np.zeros(N))
    bus.exchange(k * H, np.ones(N))
    assert _field(bus, 'fault_code') == [0] * 4 + [0x7300] + [0] * 2
    assert bus.operation_enabled().tolist() == [True] * 4 + [False] + [True] * 2


def test_the_first_input_image_is_zero_where_nothing_fresh_was_read():
    """Before any valid measurement a drive's input image reads zeros: after a lost frame
    (every drive), and for a drive whose first measurement is NaN."""
    bus = EthercatBus(RATED, H, frame_loss=1.0)
    bus.exchange(0.0, np.zeros(N))
    values = [np.full(N, 0.5) for _ in range(4)]
    assert [v.tolist() for v in bus.feedback(*values)] == [[0.0] * N] * 4
    bus = EthercatBus(RATED, H)
    values[3] = np.full(N, 0.5)
    values[3][6] = math.nan
    position, velocity, torque, sensor = bus.feedback(*values)
    assert [position[6], velocity[6], torque[6], sensor[6]] == [0.0] * 4
    assert sensor[:6].tolist() == pytest.approx([0.5] * 6)
    assert torque[0] == pytest.approx(0.64)  # 1.5625 per mille steps: 2


def test_finite_feedback_far_out_of_range_saturates_and_keeps_the_bus_steady():
    """Huge finite measurements of either sign (whose sums cancel) fault nothing: they
    saturate as the numpy encoders do and the bus stays on its steady path."""
    bus, _ = _steady_bus()
    scaling = bus.scaling
    zeros = np.zeros(N)
    huge = np.zeros(N)
    huge[0] = 1e308
    for values in ((huge, -huge, zeros, zeros), (zeros, huge, -huge, zeros),
                   (zeros, zeros, huge, -huge)):
        decoded = bus.feedback(*values)
        assert bus.steady
        expected = (scaling.decode_angle(scaling.encode_angle(values[0])),
                    scaling.decode_angle(scaling.encode_angle(values[1])),
                    scaling.decode_torque(scaling.encode_torque(values[2])),
                    scaling.decode_sensor_torque(scaling.encode_sensor_torque(values[3])))
        assert [v.tolist() for v in decoded] == [v.tolist() for v in expected]
    assert _field(bus, 'fault_code') == [0] * N


def test_on_grid_feedback_takes_position_and_motor_torque_as_given():
    """on_grid trusts the caller: qm and tau_m enter the input image without a rounding pass,
    vm and the joint torque sensor are still rounded."""
    bus = EthercatBus(RATED, H)
    values = [[0.1] * N, [0.1] * N, [1.234] * N, [1.234] * N]
    position, velocity, torque, sensor = bus.feedback_lists(*values, on_grid=True)
    assert position == [0.1] * N and torque == [1.234] * N
    assert velocity == [8344 * bus.scaling.angle_step] * N and sensor == [123 * 0.01] * N


@pytest.mark.parametrize('sign', [1.0, -1.0])
def test_a_target_in_flight_beyond_max_torque_on_one_side_is_limited(sign):
    """Under I/O delay the steady cycle limits a latched target beyond +max torque (or below
    -max) even when every other latched target and every new one is inside."""
    bus, k = _steady_bus(io_delay_cycles=1)
    over = np.zeros(N)
    over[2] = sign * 1.5 * RATED[2]
    bus.exchange(k * H, over)
    torque = bus.exchange((k + 1) * H, np.zeros(N))
    assert bus.steady
    assert torque.tolist() == [0.0, 0.0, sign * RATED[2], 0.0, 0.0, 0.0, 0.0]
    assert bus.statuswords().tolist() == [0x1237] * 2 + [0x1237 | LIMIT_BIT] + [0x1237] * 4


def test_received_is_read_by_truth_value():
    """A received entry of None or 0 is not received (its drive keeps its target and misses
    the command); 1 is."""
    bus, k = _enabled_bus()
    bus.exchange(k * H, np.full(N, 21.0))
    torque = bus.exchange((k + 1) * H, np.full(N, -21.0), [None, 0, 1, 1, 1, 1, 1])
    assert torque[:3].tolist() == pytest.approx([21.12, 21.12, -20.944])  # 66, 66, -119
    assert _field(bus, 'missed_commands') == [1, 1, 0, 0, 0, 0, 0]


def test_a_fresh_bus_reads_its_power_on_values():
    """Before the first cycle: not steady, no working counter, every drive in Not ready to
    switch on (statusword 0, brake closed, no cause), zero output and input images, and the
    diagnostics at version 1 (their first read)."""
    bus = EthercatBus(RATED, H)
    assert bus.steady is False
    assert (bus.cycles, bus.lost_frames, bus.working_counter) == (0, 0, 0)
    assert bus.expected_working_counter == 3 * N
    assert bus.diagnostics_version == 1
    assert bus.diagnostics_version == 1
    assert bus.diagnostics() == [{
        'name': f'joint{i + 1}', 'state': 'Not ready to switch on', 'statusword': 0,
        'mode_of_operation': 0, 'fault_code': 0, 'fault_cause': '', 'cause': '',
        'al_state': 'OP', 'al_status_code': 0, 'on_bus': True, 'brake_engaged': True,
        'working_counter': 0, 'lost_frames': 0, 'missed_commands': 0, 'clamped_commands': 0,
        'rejected_commands': 0, 'watchdog_trips': 0, 'command_timeouts': 0}
        for i in range(N)]
    assert bus.statuswords().tolist() == [0] * N
    rx = bus.rxpdo
    assert rx['controlword'].tolist() == [0] * N
    assert rx['modes_of_operation'].tolist() == [10] * N
    assert rx['target_torque'].tolist() == [0] * N
    tx = bus.txpdo
    for field in tx.dtype.names:
        assert tx[field].tolist() == [0] * N, field


def test_encoder_and_sensor_resolutions_set_the_input_quantisation():
    """encoder_resolution and torque_sensor_resolution reach the TxPDO scaling: 4096
    increments per revolution and 0.05 Nm per sensor count."""
    bus = EthercatBus(RATED, H, encoder_resolution=2**12, torque_sensor_resolution=0.05)
    position, velocity, torque, sensor = bus.feedback_lists([0.1] * N, [-0.1] * N,
                                                            [1.234] * N, [1.234] * N)
    step = 2.0 * math.pi / 4096
    assert position == [65 * step] * N and velocity == [-65 * step] * N
    assert sensor == [25 * 0.05] * N  # 24.68 counts
    assert torque == pytest.approx([1.28, 1.28, 1.232, 1.232, 1.21, 1.24, 1.24])
    tx = bus.txpdo
    assert tx['position_actual'].tolist() == [65] * N
    assert tx['velocity_actual'].tolist() == [-65] * N
    assert tx['torque_sensor'].tolist() == [25] * N


def test_a_watchdog_trip_before_any_frame_arrived_needs_a_reset():
    """Slaves whose watchdog trips before the first frame reached them stay in SAFE-OP when
    frames arrive (working counter 1 each: inputs read, outputs not written) until
    reset_faults, and are back in OP at the next frame."""
    bus = EthercatBus(RATED, H, watchdog_timeout=2 * H, command_timeout=1.0, frame_loss=1.0)
    for k in range(3):
        bus.exchange(k * H, np.zeros(N))
    assert _field(bus, 'watchdog_trips') == [1] * N  # at t = 2 ms: 2 ms - 0 >= 1.5 ms
    bus.frame_loss = 0.0
    for k in (3, 4):
        bus.exchange(k * H, np.zeros(N))
        assert _field(bus, 'al_state') == ['SAFE-OP + ERR'] * N
        assert _field(bus, 'al_status_code') == [0x001B] * N
        assert _field(bus, 'working_counter') == [1] * N and bus.working_counter == N
    assert bus.reset_faults() == (True, 'resetting ' + ', '.join(f'joint{i + 1}' for i in
                                                                 range(N))
                                  + ': Switch on disabled after the fault reaction')
    bus.exchange(5 * H, np.zeros(N))
    assert _field(bus, 'al_state') == ['OP'] * N
    assert _field(bus, 'working_counter') == [3] * N and bus.working_counter == 3 * N


def test_two_drives_faulting_in_one_cycle_name_the_first_in_the_stop_cause():
    """Under stop-all, when drives 1 and 4 fault in the same cycle the others' quick stop
    names joint1, the first drive the master reads faulted."""
    bus, k = _enabled_bus(stop_all_on_fault=True)
    command = np.zeros(N)
    command[[0, 3]] = math.nan
    bus.exchange(k * H, command)
    bus.exchange((k + 1) * H, np.zeros(N))
    stopped = 'quick stop: joint1 faulted'
    assert _field(bus, 'cause') == ['non-finite target torque', stopped, stopped,
                                    'non-finite target torque', stopped, stopped, stopped]


def test_the_bus_is_steady_from_the_cycle_after_its_drives_enter_operation_enabled():
    """steady is set by a cycle in which every drive was already in Operation enabled and held
    there by 0x0F, not by the cycle that enabled them; a per-drive cycle of a bus whose drives
    hold 0x0F (a command not received) leaves it steady."""
    bus = EthercatBus(RATED, H)
    bus.enable()
    steady = []
    for k in range(6):
        bus.exchange(k * H, np.zeros(N))
        steady.append(bus.steady)
    assert steady == [False, False, False, False, True, True]
    assert bus.operation_enabled().all()
    received = [True] * N
    received[2] = False
    bus.exchange_lists(6 * H, [0.0] * N, received)
    assert bus.steady is True
    assert _field(bus, 'missed_commands') == [0, 0, 1, 0, 0, 0, 0]


def test_a_quick_stop_ramp_with_a_fractional_step_keeps_its_unrounded_value():
    """A ramp of 7.5 per mille per cycle runs on its exact value, the drive applying the
    nearest whole per mille (ties to even) of each: 227 -> 219.5 (220), 212, 204.5 (204),
    197, ..."""
    bus, k = _enabled_bus(stop_all_on_fault=True, quick_stop_slope=7_500.0)
    bus.exchange(k * H, np.full(N, 40.0))  # joint 4: 227 per mille of 176 Nm
    command = np.full(N, 40.0)
    command[0] = math.nan
    bus.exchange((k + 1) * H, command)  # the others quick-stop from the next cycle
    ramp = []
    for cycle in range(k + 2, k + 33):
        ramp.append(round(bus.exchange(cycle * H, np.full(N, 40.0))[3] / 0.176))
    exact = [227 - 7.5 * j for j in range(1, 31)] + [0.0]
    assert ramp == [int(np.rint(x)) for x in exact]
    assert ramp[:5] == [220, 212, 204, 197, 190] and ramp[-3:] == [10, 2, 0]
    assert bus.brake_engaged()[3]
