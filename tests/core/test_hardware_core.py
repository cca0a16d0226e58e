"""ArmHardware: parameters, sensors at rest against the rigid-body gravity, long-run
boundedness, determinism, brakes, bus faults and the sensor models."""
from __future__ import annotations

import dataclasses

import numpy as np
import pinocchio as pin
import pytest

from ecat_arm_core.arm_world import ToolSpec, default_urdf, urdf_with_tool
from ecat_arm_core.hardware import (
    HARDWARE_PARAMETERS,
    JOINTS,
    ArmHardware,
    HardwareState,
    resolve_parameters,
)

ALL = np.ones(7, dtype=bool)


def _run(hw: ArmHardware, commands: np.ndarray, received: np.ndarray = ALL
         ) -> list[HardwareState]:
    states = []
    for command in commands:
        hw.step(command, received)
        states.append(hw.state())
    return states


def test_parameters_carry_the_design_defaults_with_ranges():
    specs = {s.name: s for s in HARDWARE_PARAMETERS}
    for name in ('urdf', 'environment.type', 'environment.stiffness', 'environment.damping',
                 'cycle_time', 'io_delay_cycles', 'mode', 'seed', 'braked_joints',
                 'watchdog_timeout',
                 'auto_enable', 'encoder_resolution', 'link_encoder_resolution',
                 'torque_sensor_resolution',
                 'initial_positions', 'fault.frame_loss', 'fault.extra_sensor_noise',
                 'fault.dropout_joint', 'fault.dropout_time'):
        assert name in specs, name
    for field in ('rotor_inertia', 'motor_damping', 'stiffness', 'coulomb_friction',
                  'static_friction', 'stribeck_velocity', 'viscous_friction', 'torque_limit',
                  'sensor_noise', 'joint_damping', 'sensor_bias', 'urdf_joint'):
        assert all(f'{joint}.{field}' in specs for joint in JOINTS), field
    assert specs['joint4.static_friction'].default == 22.0
    assert specs['joint1.stiffness'].default == 2.0e4
    assert specs['joint6.rotor_inertia'].default == 0.17
    assert specs['joint5.sensor_noise'].default == 0.05
    assert specs['cycle_time'].low == 0.00025 and specs['cycle_time'].high == 0.004
    assert specs['io_delay_cycles'].default == 1 and specs['io_delay_cycles'].high == 4
    assert specs['link_encoder_resolution'].default == 20
    assert specs['joint4.max_torque'].default == 2000  # per mille of the rated torque
    for spec in HARDWARE_PARAMETERS:
        if spec.kind in (int, float):
            assert spec.low is not None and spec.high is not None, spec.name


@pytest.mark.parametrize('params, message', [
    ({'joint4.static_fiction': 1.0}, 'unknown parameter'),
    ({'joint4.stiffness': -5.0}, 'below its range'),
    ({'joint4.static_friction': 10.0}, 'below joint4.coulomb_friction'),
    ({'environment.type': 'sand'}, 'must be one of'),
    ({'braked_joints': ['joint9']}, 'items must be among'),
    ({'initial_positions': [0.0] * 6}, 'must have 7 values'),
    ({'cycle_time': 0.004, 'watchdog_timeout': 0.005}, 'at least two cycles'),
    ({'cycle_time': 0.004, 'command_timeout': 0.005}, 'command_timeout=0.005 must be at least'),
])
def test_bad_parameters_are_refused_with_a_reason(params, message):
    with pytest.raises(ValueError, match=message):
        resolve_parameters(params)


def test_sensed_torques_at_rest_are_the_gravity_torques():
    """Drives enabled, commands = gravity + offsets below F_s: the rotors stick, friction takes
    the offsets and the torque sensors read the gravity load, here checked against PyBullet's
    inverse dynamics and Pinocchio's RNEA on the same URDF with the tool."""
    hw = ArmHardware({'seed': 4})
    gravity = hw.world.gravity_torques()
    static = np.array([hw.parameters[f'{j}.static_friction'] for j in JOINTS])
    offsets = 0.5 * static * np.array([1, -1, 1, -1, 1, -1, 1])
    states = _run(hw, np.tile(gravity + offsets, (300, 1)))
    tail = states[-100:]
    q = tail[-1].q
    sensed = np.mean([s.tau for s in tail], axis=0)
    assert np.all([np.all(s.vm == 0.0) for s in tail])
    np.testing.assert_allclose(sensed, hw.world.gravity_torques(q), rtol=0.01, atol=0.05)
    model = pin.buildModelFromXML(urdf_with_tool(default_urdf(), ToolSpec())[0])
    rnea = pin.rnea(model, model.createData(), q, np.zeros(7), np.zeros(7))
    np.testing.assert_allclose(sensed, rnea, rtol=0.01, atol=0.05)
    assert np.abs(gravity).max() > 30.0  # a real load: joint 2 carries the arm
    # Friction reacts to exactly the offset the command adds (to the per-mille command step).
    step = np.array([hw.parameters[f'{j}.torque_limit'] for j in JOINTS]) / 1000.0
    assert np.all(np.abs(tail[-1].friction - offsets) <= step + 0.05)
    hw.close()


@pytest.mark.slow
def test_zero_motor_torque_stays_bounded_for_60_simulated_seconds():
    """Brakes open, zero torque, gravity on: the arm collapses onto its joint limits and comes
    to rest; nothing diverges. Run at the longest bus cycle (4 ms) to keep it cheap; the link
    step stays 0.5 ms."""
    hw = ArmHardware({'cycle_time': 0.004, 'seed': 1})
    lower = np.array([-2.967, -2.094, -2.967, -2.094, -2.967, -2.094, -3.054])
    zero = np.zeros(7)
    peak_speed = 0.0
    peak_torque = 0.0
    for _ in range(15000):  # 60 s
        hw.step(zero, ALL)
        state = hw.state()
        peak_speed = max(peak_speed, float(np.abs(state.dq).max()))
        peak_torque = max(peak_torque, float(np.abs(state.tau).max()))
    assert state.t == pytest.approx(60.0)
    assert all(d['state'] == 'Operation enabled' for d in hw.diagnostics())
    assert np.all(np.isfinite(state.q)) and np.all(np.abs(state.q) <= -lower + 0.01)
    assert peak_speed < 5.0
    assert peak_torque < 2.0 * 320.0  # the spring's reaction when joint 2 hits its limit
    assert np.abs(state.dq).max() < 1e-3  # at rest at the end
    hw.close()


def test_same_seed_gives_identical_state_streams_and_another_seed_differs():
    params = {'seed': 11, 'fault.frame_loss': 0.05, 'environment.type': 'elastic'}
    t = np.arange(300) * 1e-3
    base = ArmHardware(params)
    commands = base.world.gravity_torques() + 8.0 * np.sin(2 * np.pi * 3.0 * t)[:, None]
    runs = []
    for seed in (11, 11, 12):
        hw = ArmHardware({**params, 'seed': seed})
        runs.append([hw.state()] + _run(hw, commands))
        runs[-1].append(hw.diagnostics())
        hw.close()
    base.close()
    first, second, other = runs
    for a, b in zip(first[:-1], second[:-1]):
        for field in dataclasses.fields(HardwareState):
            assert np.array_equal(getattr(a, field.name), getattr(b, field.name)), field.name
    assert first[-1] == second[-1]
    assert first[-1][0]['lost_frames'] > 0
    assert any(not np.array_equal(a.tau, c.tau) for a, c in zip(first[:-1], other[:-1]))


def test_braked_joints_hold_their_motors_and_are_not_waited_for():
    braked = ['joint1', 'joint3', 'joint5', 'joint6', 'joint7']
    hw = ArmHardware({'braked_joints': braked})
    qm0 = hw.actuator.qm.copy()
    mask = np.array([j in braked for j in JOINTS])
    gravity = hw.world.gravity_torques()
    states = _run(hw, np.tile(gravity, (300, 1)), received=~mask)  # braked ones never answer
    np.testing.assert_array_equal(hw.actuator.qm[mask], qm0[mask])
    np.testing.assert_array_equal(hw.commanded_joints(), ~mask)
    diagnostics = hw.diagnostics()
    assert [d['braked'] for d in diagnostics] == mask.tolist()
    assert all(d['fault'] == '' and d['watchdog_trips'] == 0 for d in diagnostics)
    assert np.all(states[-1].tau_m[mask] == 0.0)
    hw.close()


def test_enable_sequence_and_watchdog_fault_close_the_brake():
    hw = ArmHardware({'auto_enable': False, 'command_timeout': 0.02})
    gravity = hw.world.gravity_torques()
    _run(hw, np.tile(gravity, (5, 1)))
    assert not hw.commanded_joints().any()
    ok, _ = hw.enable()
    assert ok
    _run(hw, np.tile(gravity, (4, 1)))
    assert hw.commanded_joints().all()
    # Joint 3 goes silent: its command timeout trips after 20 ms and its brake locks the motor.
    silent = ALL.copy()
    silent[2] = False
    _run(hw, np.tile(gravity, (30, 1)), received=silent)
    joint3 = hw.diagnostics()[2]
    assert joint3['fault'] == 'command timeout'
    assert not hw.commanded_joints()[2]
    held = hw.actuator.qm[2]
    _run(hw, np.tile(gravity, (20, 1)))
    assert hw.actuator.qm[2] == held
    ok, _ = hw.enable()
    assert not ok  # refused while faulted
    assert hw.reset_faults()[0]
    hw.close()


@pytest.mark.parametrize('delay', [0, 1, 2])
def test_a_command_step_reaches_the_motor_exactly_io_delay_cycles_later(delay):
    """u_k acts over [t_(k+d), t_(k+d+1)]: against a run without the step, the torque actual
    and the motor's motion first differ in s_(k+d+1)."""
    runs = []
    for step in (0.0, 40.0):  # 40 Nm breaks joint 4's rotor away from its 22 Nm stiction
        hw = ArmHardware({'io_delay_cycles': delay})
        commands = np.tile(hw.world.gravity_torques(), (20, 1))
        commands[10:, 3] += step
        states, motor = [hw.state()], [hw.actuator.vm]
        for command in commands:
            hw.step(command, ALL)
            states.append(hw.state())
            motor.append(hw.actuator.vm)
        runs.append((np.array([s.tau_m for s in states]), np.array(motor)))
        hw.close()
    (tau_m, vm), (tau_m_step, vm_step) = runs
    first = 11 + delay
    np.testing.assert_array_equal(tau_m_step[:first], tau_m[:first])
    np.testing.assert_array_equal(vm_step[:first], vm[:first])
    assert tau_m_step[first, 3] - tau_m[first, 3] == pytest.approx(227 * 0.176)  # 40 Nm
    assert vm_step[first, 3] != vm[first, 3]
    np.testing.assert_array_equal(np.delete(tau_m_step, 3, axis=1), np.delete(tau_m, 3, axis=1))


def test_torque_actual_is_the_torque_the_plant_got_over_the_last_cycle():
    """tau_m of s_(k+1) (/motor_states effort, 0x6077) is what the drive applied over
    [t_k, t_(k+1)]: the command of cycle k - d, limited and quantised to 1 per mille."""
    hw = ArmHardware({'io_delay_cycles': 2})
    got: list[list[float]] = []
    advance = hw.world.advance

    def recording_advance(actuator, tau_m, dt, locked=None):  # type: ignore[no-untyped-def]
        got.append(list(tau_m))
        advance(actuator, tau_m, dt, locked)

    hw.world.advance = recording_advance  # type: ignore[method-assign]
    t = np.arange(40) * hw.cycle_time
    commands = hw.world.gravity_torques() + 7.3 * np.sin(2 * np.pi * 25.0 * t)[:, None]
    commands[20:, 5] = 95.0  # beyond joint 6's max torque, 2 x 40 Nm
    states = _run(hw, commands)
    step = hw.bus.scaling.torque_step
    maximum = 2000 * step
    expected = np.clip(np.rint(commands / step) * step, -maximum, maximum)
    for k, state in enumerate(states):
        assert state.tau_m.tolist() == got[k]
        # Operation enabled from cycle 3; its first two cycles latch the hold value 0.
        np.testing.assert_array_equal(state.tau_m, expected[k - 2] if k >= 5 else 0.0)
    assert states[-1].tau_m[5] == 80.0
    np.testing.assert_array_equal(hw.bus.txpdo['torque_actual'] * step, states[-1].tau_m)
    hw.close()


def test_frames_lost_for_the_watchdog_time_drop_every_slave_to_safe_op():
    hw = ArmHardware({'watchdog_timeout': 0.02, 'command_timeout': 0.05})
    gravity = hw.world.gravity_torques()
    push = gravity.copy()
    push[3] += 30.0  # beyond joint 4's stiction: its motor turns while the drive holds it
    _run(hw, np.tile(push, (10, 1)))
    hw.bus.frame_loss = 1.0
    trips, qm = [], []
    for _ in range(30):
        _run(hw, gravity[None, :])
        trips.append(hw.diagnostics()[0]['watchdog_trips'])
        qm.append(hw.actuator.qm)
    assert trips.index(1) == 19  # 20 ms after the last frame that wrote the outputs
    diagnostics = hw.diagnostics()
    assert all(d['fault'] == 'sync manager watchdog' and d['al_status_code'] == 0x001B
               and d['command_timeouts'] == 0 for d in diagnostics)
    assert not hw.commanded_joints().any()
    assert qm[18][3] != qm[17][3]  # still held at the last target until the trip
    np.testing.assert_array_equal(qm[-1], qm[19])  # outputs zero: every brake holds
    hw.bus.frame_loss = 0.0
    assert not hw.enable()[0]
    assert hw.reset_faults()[0]
    _run(hw, np.tile(gravity, (2, 1)))
    assert hw.enable()[0]
    _run(hw, np.tile(gravity, (5, 1)))
    assert hw.commanded_joints().all()
    assert all(d['fault'] == '' and d['al_state'] == 'OP' for d in hw.diagnostics())
    hw.close()


def test_nan_command_faults_only_its_drive_and_limits_clamp():
    hw = ArmHardware({'fault.stop_all_on_fault': False})
    gravity = hw.world.gravity_torques()
    _run(hw, np.tile(gravity, (5, 1)))
    command = gravity.copy()
    command[4] = np.nan
    command[5] = 1000.0  # joint 6 is rated 40 Nm, its max torque is 80 Nm
    # The default I/O delay of one cycle: the clamped command acts in the next cycle.
    held, state = _run(hw, np.stack([command, command]))
    diagnostics = hw.diagnostics()
    assert diagnostics[4]['fault'] == 'non-finite target torque'
    assert diagnostics[5]['clamped_commands'] == 2 and diagnostics[5]['fault'] == ''
    assert held.tau_m[5] == pytest.approx(gravity[5], abs=0.02)
    assert state.tau_m[5] == pytest.approx(80.0)
    assert all(d['fault'] == '' for i, d in enumerate(diagnostics) if i != 4)
    hw.close()


def test_sensor_noise_sigma_bias_and_encoder_quantisation():
    hw = ArmHardware({'auto_enable': False, 'joint4.sensor_bias': 1.5,
                      'fault.extra_sensor_noise': 0.05})
    states = _run(hw, np.zeros((1500, 7)))
    tau = np.array([s.tau for s in states])
    truth = hw.actuator.tau_spring  # arm at rest on its springs, brakes closed
    sigma = np.array([hw.parameters[f'{j}.sensor_noise'] for j in JOINTS])
    np.testing.assert_allclose(tau.std(axis=0), np.hypot(sigma, 0.05), rtol=0.1)
    assert tau[:, 3].mean() - truth[3] == pytest.approx(1.5, abs=0.01)
    resolution = hw.parameters['torque_sensor_resolution']
    np.testing.assert_allclose(tau / resolution, np.rint(tau / resolution), atol=1e-6)
    # Motor velocity is the differenced encoder: whole increments per cycle.
    hw.enable()
    moving = _run(hw, np.tile(hw.world.gravity_torques() + 40.0, (50, 1)))
    increment = 2 * np.pi / hw.parameters['encoder_resolution']
    counts = np.array([s.vm for s in moving]) * hw.cycle_time / increment
    np.testing.assert_allclose(counts, np.rint(counts), atol=1e-6)
    assert np.abs(counts).max() > 100
    hw.close()


def test_sensed_torque_uses_the_links_actual_state_after_the_physics_step():
    """tau = Km (qm - q) + Dj (qm' - q') with PyBullet's post-step q, q' (not the link position
    the actuator integration assumed): checked noise-free to the sensor's resolution through
    torque steps that press the tool on the rigid fixture."""
    params = {f'{joint}.sensor_noise': 0.0 for joint in JOINTS}
    params.update({'torque_sensor_resolution': 1e-6, 'environment.type': 'rigid',
                   'environment.gap': 0.0})
    hw = ArmHardware(params)
    gravity = hw.world.gravity_torques()
    off_actual, off_assumed = [], []
    for k in range(300):
        command = gravity.copy()
        command[3] += 25.0 if (k // 100) % 2 else 5.0
        hw.step(command, ALL)
        q, dq = hw.world.joint_state()
        actual = hw.actuator.stiffness * (hw.actuator.qm - q) \
            + hw.actuator.joint_damping * (hw.actuator.vm - dq)
        off_actual.append(np.abs(hw.state().tau - actual).max())
        off_assumed.append(np.abs(hw.actuator.tau_spring - actual).max())
    assert max(off_actual) <= 0.5e-6 + 1e-9
    assert max(off_assumed) > 0.01  # the integration's assumed link differs in transients
    hw.close()


@pytest.mark.parametrize('bits', [20, 12])
def test_link_position_and_velocity_come_from_a_link_encoder_of_its_resolution(bits):
    hw = ArmHardware({'link_encoder_resolution': bits})
    increment = 2 * np.pi / 2**bits
    gravity = hw.world.gravity_torques()
    t = np.arange(200) * hw.cycle_time
    states = _run(hw, gravity + 30.0 * np.sin(2 * np.pi * 2.0 * t)[:, None])
    q = np.array([s.q for s in states])
    dq = np.array([s.dq for s in states])
    np.testing.assert_allclose(q / increment, np.rint(q / increment), rtol=0, atol=1e-6)
    np.testing.assert_allclose(dq[1:], np.diff(q, axis=0) / hw.cycle_time, rtol=0, atol=1e-9)
    counts = dq * hw.cycle_time / increment
    np.testing.assert_allclose(counts, np.rint(counts), atol=1e-6)
    assert np.abs(q[-1] - hw.world.joint_state()[0]).max() <= increment / 2
    assert np.abs(counts).max() >= 1
    hw.close()


def test_dropout_drive_leaves_the_bus_at_its_time():
    hw = ArmHardware({'fault.dropout_joint': 'joint2', 'fault.dropout_time': 0.05})
    gravity = hw.world.gravity_torques()
    _run(hw, np.tile(gravity, (40, 1)))
    assert hw.diagnostics()[1]['fault'] == ''
    _run(hw, np.tile(gravity, (20, 1)))
    joint2 = hw.diagnostics()[1]
    assert joint2['fault'] == 'drive dropped out' and joint2['working_counter'] == 0
    assert not hw.reset_faults()[0]
    hw.close()


def test_a_fault_quick_stops_every_drive_and_reset_enable_recovers_them():
    hw = ArmHardware({})  # fault.stop_all_on_fault defaults to true
    assert hw.parameters['fault.stop_all_on_fault'] is True
    gravity = hw.world.gravity_torques()
    held = _run(hw, np.tile(gravity, (6, 1)))[-1].tau_m
    bad = gravity.copy()
    bad[3] = np.nan
    _run(hw, bad[None, :])
    states = _run(hw, np.tile(gravity + 30.0, (90, 1)))  # pushes that must not move anything
    assert not hw.commanded_joints().any()
    # Quick stop option 7 (the default): every torque off and every brake closed in the cycle
    # of the stop, so no joint is left carrying the arm with its torque going.
    assert hw.parameters['quick_stop.option_code'] == 7 and abs(held[1]) > 30.0  # joint 2 lifts
    assert all(np.all(s.tau_m == 0.0) for s in states)
    assert hw.bus.brake_engaged().all()
    np.testing.assert_array_equal(states[-1].qm, states[1].qm)  # every brake holds its motor
    diagnostics = hw.diagnostics()
    assert [d['state'] for d in diagnostics] == ['Quick stop active'] * 3 + ['Fault'] + [
        'Quick stop active'] * 3
    assert all(d['cause'] == 'quick stop: joint4 faulted' and d['fault'] == ''
               for i, d in enumerate(diagnostics) if i != 3)
    assert diagnostics[3]['fault'] == 'non-finite target torque'
    assert hw.reset_faults()[0]
    _run(hw, np.tile(gravity, (3, 1)))
    assert hw.enable()[0]
    states = _run(hw, np.tile(gravity, (5, 1)))
    assert hw.commanded_joints().all()
    assert np.all(np.abs(states[-1].tau_m - gravity) <= 0.5 * hw.bus.scaling.torque_step + 1e-12)
    assert all(d['cause'] == '' for d in hw.diagnostics())
    hw.close()


def test_stop_all_off_leaves_the_other_drives_running():
    hw = ArmHardware({'fault.stop_all_on_fault': False, 'command_timeout': 0.02})
    gravity = hw.world.gravity_torques() + 2.0  # the 2 Nm stay inside every stick band
    silent = ALL.copy()
    silent[1] = False
    _run(hw, np.tile(gravity, (5, 1)))
    states = _run(hw, np.tile(gravity, (40, 1)), received=silent)
    assert hw.diagnostics()[1]['fault'] == 'command timeout'
    np.testing.assert_array_equal(hw.commanded_joints(), silent)
    assert np.all(states[-1].tau_m[silent] != 0.0) and states[-1].tau_m[1] == 0.0
    hw.close()


def test_each_cycle_publishes_its_own_arrays():
    hw = ArmHardware({'environment.type': 'rigid'})
    gravity = hw.world.gravity_torques()
    first = hw.state()
    kept = {f.name: np.copy(getattr(first, f.name)) for f in dataclasses.fields(HardwareState)}
    second = _run(hw, gravity[None, :])[0]
    for field in dataclasses.fields(HardwareState):
        value = getattr(second, field.name)
        if field.name != 't':
            assert value.dtype == np.float64 and value.shape == kept[field.name].shape
            value[...] = 1e9  # a consumer scribbling on its copy
    third = _run(hw, gravity[None, :])[0]
    for field in dataclasses.fields(HardwareState):
        assert np.array_equal(getattr(first, field.name), kept[field.name]), field.name
        if field.name != 't':
            assert np.all(getattr(third, field.name) != 1e9), field.name
    assert second.q.shape == (7,) and second.wrench.shape == (6,)
    assert second.tool_position.shape == (3,) and second.contact_force.shape == (3,)
    hw.close()


def test_first_state_already_reads_the_gravity_load() -> None:
    """The motors start pre-wound (qm = q + g/Km): cycle 0's torque sensors read the gravity
    torques, not zero, so a servo starting from the first state sees no jump."""
    hw = ArmHardware({'braked_joints': ['joint1', 'joint3', 'joint5', 'joint7'], 'seed': 3})
    try:
        gravity = hw.world.gravity_torques()
        first = hw.state().tau
        loaded = np.abs(gravity) > 5.0
        assert loaded.sum() >= 2
        assert np.allclose(first[loaded], gravity[loaded], rtol=0.02)
    finally:
        hw.close()


def test_diagnostics_version_and_commanded_joints_follow_the_drives():
    """diagnostics_version moves exactly when diagnostics() changes (over an enable sequence, a
    steady stretch, a command timeout with the stop-all and a frame loss); commanded_joints()
    reads the drive states at every version, as a fresh array."""
    hw = ArmHardware({'auto_enable': False, 'command_timeout': 0.005, 'braked_joints':
                      ['joint7']})
    gravity = hw.world.gravity_torques()
    versions, snapshots, commanded = [], [], []
    silent = ALL.copy()
    silent[2] = False
    for k in range(40):
        if k == 2:
            hw.enable()
        if k == 30:
            hw.bus.frame_loss = 1.0
        if k == 31:
            hw.bus.frame_loss = 0.0
        hw.step(gravity, silent if 20 <= k < 27 else ALL)
        versions.append(hw.diagnostics_version)
        snapshots.append(hw.diagnostics())
        commanded.append(hw.commanded_joints())
    for before, after, v0, v1 in zip(snapshots, snapshots[1:], versions, versions[1:]):
        assert (before != after) == (v1 == v0 + 1) and v1 - v0 in (0, 1)
    assert versions[10:20] == [versions[10]] * 10  # enabled and steady
    assert commanded[5].tolist() == [True] * 6 + [False]  # joint7 is braked
    # Joint 3's command timeout trips and the stop-all quick-stops the others: nobody is
    # waited for.
    assert snapshots[-1][2]['fault'] == 'command timeout'
    assert [d['state'] for d in snapshots[-1]] == ['Quick stop active'] * 2 + ['Fault'] \
        + ['Quick stop active'] * 4
    assert not commanded[-1].any()
    assert snapshots[-1][0]['lost_frames'] == 1
    first = hw.commanded_joints()
    first[:] = True
    assert not hw.commanded_joints().any()
    hw.close()
