"""The emulated EtherCAT arm: bus and CiA 402 drives, flexible-joint actuators, PyBullet arm.

:class:`ArmHardware` is what the ``hardware`` node (and the in-process runner) drives, one bus
cycle of length ``h`` per :meth:`ArmHardware.step`::

    state s_k (sensors at t_k = k h)  ->  commands u_k  ->  bus exchange at t_k (CiA 402, PDO
    scaling, frame loss, watchdogs)  ->  the drives apply tau_m = the targets of cycle k - d
    ->  actuators + links integrated from t_k to t_{k+1} (eq. 1-2, see arm_world)  ->  s_{k+1}

I/O delay ``d = io_delay_cycles`` (0..4, default 1): the command ``u_k`` answering the state of
cycle ``k`` acts over ``[t_{k+d}, t_{k+d+1}]``, as on a DC-synchronous bus whose outputs are
latched at a later SYNC0 than the inputs they answer (the RxPDO target of cycle ``k`` is latched
at the SYNC0 of cycle ``k + d``; see :mod:`ecat_arm_core.bus`). It shows first in ``s_{k+d+1}``:
a step of the command at cycle ``k`` moves the torque actual ``tau_m`` of ``s_{k+d+1}``.
``d = 0`` is the zero-latency loop: ``u_k`` acts over ``[t_k, t_{k+1}]``. Before a drive
produces torque (and after it stopped) the targets in flight are the hold value 0: the first
``d`` cycles in Operation enabled apply zero torque. Each drive clamps the target it applies to
its max torque 0x6072 (``jointN.max_torque``, per mille of the rated torque
``jointN.torque_limit``, the 1000 per mille of the PDO torques; default 2000).

Sensors (all from the plant at t_k, i.e. after the physics step that ended there):

- joint torque sensor ``tau = Km (qm - q) + Dj (qm' - q') + bias + noise`` of the motor state
  and PyBullet's actual link state ``q``, ``q'`` at t_k, noise white Gaussian with sigma
  ``sensor_noise`` (+ ``fault.extra_sensor_noise``), quantised to ``torque_sensor_resolution``
  in the TxPDO;
- motor position ``qm`` (link-referred) quantised to ``encoder_resolution`` increments per
  revolution (a 19-bit motor encoder behind the 100:1 gear); motor velocity the backward
  difference of the quantised position over one cycle;
- link position from a link-side absolute encoder of ``link_encoder_resolution`` bits
  (2^bits increments per link revolution, default 20: 6.0e-6 rad), link velocity the backward
  difference of that over one cycle (steps of 2 pi / 2^bits / h, 6.0e-3 rad/s at 20 bits and
  1 ms);
- F/T sensor: the wrench of the environment on the tool (arm_world) + white noise;
- ground truth for analysis: motor friction torque, contact force, tool point.

Brakes: a drive that is not in Operation enabled (nor ramping its torque down in a quick stop,
``quick_stop.*``) has its holding brake closed, which locks the motor (``qm`` fixed); the link
then rests on the joint spring, and its torque sensor reads the reaction. Joints listed in
``braked_joints`` keep their brake closed for the whole run; the master sends their drives a
zero target every cycle (so their command timeout never trips) and the lock-step does not wait for
their commands.

At construction the links rest at ``initial_positions`` and the motors are wound so that the
springs carry gravity (``qm = q + g(q)/Km``): the arm starts in static equilibrium, brakes closed.
Noise and frame losses come from ``np.random.default_rng(seed)`` only (two spawned streams), so
the same parameters and commands give bit-identical state streams.

The per-cycle path (``step`` + ``state``, 1 kHz) runs on plain Python floats and lists, which for 7
joints is several times cheaper than numpy on 7-element arrays: the bus, the PDO scaling, the
actuators and the F/T sensor all have list forms of their numpy methods, and the state is one
array per cycle whose fields are views of it.
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from ecat_arm_core.actuator import ACTUATORS, FlexibleJointActuator
from ecat_arm_core.arm_world import (
    DEFAULT_INITIAL_POSITIONS,
    ENVIRONMENTS,
    ArmWorld,
    ToolSpec,
    default_urdf,
    urdf_with_tool,
)
from ecat_arm_core.bus import MAX_IO_DELAY_CYCLES, EthercatBus
from ecat_arm_core.parameters import ParamSpec, Value, defaults, joint_names, spec_table, validate
from ecat_arm_core.pdo import rint

JOINTS = tuple(joint_names(7))

# Per-joint defaults: docs/design.md §3's table (ecat_arm_core.actuator.ACTUATORS). The viscous
# friction defaults to 0 because Bm already is the viscous term of eq. (2).
#: Cycles of sensor noise drawn at once.
_NOISE_BLOCK = 1000
#: Link-referred encoder: a 19-bit motor encoder behind a 100:1 harmonic drive.
DEFAULT_ENCODER_RESOLUTION = 2**19 * 100
#: Max torque 0x6072: twice the rated torque (real drives allow 200-300 %).
DEFAULT_MAX_TORQUE_PERMILLE = 2000
#: Link-side absolute encoder: 20 bits per link revolution.
DEFAULT_LINK_ENCODER_BITS = 20


def _joint_specs(joint: str) -> tuple[ParamSpec, ...]:
    a = ACTUATORS[joint]
    limit, dm, km, bm = a.tau_max, a.rotor_inertia, a.stiffness, a.motor_damping
    fc, fs, sigma, dj = a.coulomb_friction, a.static_friction, a.sensor_noise, a.joint_damping
    return (
        ParamSpec(f'{joint}.rotor_inertia', dm, 'Dm: link-referred rotor inertia (kg m^2)',
                  1e-3, 100.0, read_only=True),
        ParamSpec(f'{joint}.motor_damping', bm, 'Bm: motor viscous damping (Nm s/rad)',
                  0.0, 1e3, read_only=True),
        ParamSpec(f'{joint}.stiffness', km, 'Km: joint stiffness (Nm/rad)', 10.0, 1e7,
                  read_only=True),
        ParamSpec(f'{joint}.coulomb_friction', fc, 'F_c: Coulomb friction (Nm)', 0.0, 500.0,
                  read_only=True),
        ParamSpec(f'{joint}.static_friction', fs, 'F_s: static (break-away) friction (Nm), >= F_c',
                  0.0, 500.0, read_only=True),
        ParamSpec(f'{joint}.stribeck_velocity', a.stribeck_velocity,
                  'v_s: Stribeck velocity (rad/s)',
                  1e-4, 10.0, read_only=True),
        ParamSpec(f'{joint}.viscous_friction', 0.0,
                  'F_v: viscous friction on top of Bm (Nm s/rad)', 0.0, 1e3, read_only=True),
        ParamSpec(f'{joint}.joint_damping', dj, 'Dj: structural damping of the joint spring '
                  '(Nm s/rad)', 0.0, 1e3, read_only=True),
        ParamSpec(f'{joint}.torque_limit', limit, 'rated torque 0x6076 of the drive (Nm): the '
                  '1000 per mille of target torque and torque actual', 1.0, 2000.0,
                  read_only=True),
        ParamSpec(f'{joint}.max_torque', DEFAULT_MAX_TORQUE_PERMILLE, 'max torque 0x6072 (per '
                  'mille of torque_limit): the drive clamps the target it applies there',
                  1, 32767, read_only=True),
        ParamSpec(f'{joint}.sensor_noise', sigma, 'joint torque sensor noise sigma (Nm)',
                  0.0, 10.0, read_only=True),
        ParamSpec(f'{joint}.sensor_bias', 0.0, 'joint torque sensor offset (Nm)', -100.0, 100.0,
                  read_only=True),
        ParamSpec(f'{joint}.urdf_joint', '', 'URDF joint driven by this joint (empty: the '
                  f'{joint[5:]}. revolute joint of the URDF)', read_only=True),
    )


HARDWARE_PARAMETERS: tuple[ParamSpec, ...] = tuple(
    spec for joint in JOINTS for spec in _joint_specs(joint)) + (
    # The world.
    ParamSpec('urdf', '', 'arm URDF (empty: the KUKA iiwa of pybullet_data)', read_only=True),
    ParamSpec('environment.type', 'free', 'contact environment under the tool',
              choices=tuple(ENVIRONMENTS), read_only=True),
    ParamSpec('environment.stiffness', 0.0, 'contact stiffness (N/m); 0: nominal of the type '
              '(rigid 1e6, elastic 5e3)', 0.0, 1e8, read_only=True),
    ParamSpec('environment.damping', 0.0, 'contact damping (N s/m); 0: nominal of the type '
              '(rigid 2e3, elastic 50)', 0.0, 1e6, read_only=True),
    ParamSpec('environment.gap', 0.001, 'surface distance below the tool at the initial pose (m)',
              0.0, 0.5, read_only=True),
    ParamSpec('environment.friction', 1.0, 'surface Coulomb coefficient (times the tool\'s)',
              0.0, 5.0, read_only=True),
    ParamSpec('initial_positions', list(DEFAULT_INITIAL_POSITIONS),
              'link positions at start (rad), joint1..joint7', -6.3, 6.3, item_type=float,
              read_only=True),
    ParamSpec('tool.flange_offset', 0.045, 'F/T sensor origin along the flange z axis (m)',
              0.0, 0.5, read_only=True),
    ParamSpec('tool.length', 0.06, 'sensor origin to wheel centre (m)', 0.0, 0.5,
              read_only=True),
    ParamSpec('tool.wheel_radius', 0.03, 'tool wheel radius (m)', 0.001, 0.2, read_only=True),
    ParamSpec('tool.mass', 0.3, 'tool mass behind the sensor (kg)', 0.001, 20.0, read_only=True),
    ParamSpec('tool.friction', 0.05, 'wheel Coulomb coefficient along the surface (rolling)',
              0.0, 2.0, read_only=True),
    ParamSpec('ft_sensor.force_noise', 0.05, 'F/T force noise sigma (N)', 0.0, 10.0,
              read_only=True),
    ParamSpec('ft_sensor.torque_noise', 0.002, 'F/T moment noise sigma (Nm)', 0.0, 1.0,
              read_only=True),
    ParamSpec('physics_time_step', 5e-4, 'longest PyBullet link step (s); each cycle runs '
              'ceil(cycle_time / physics_time_step) of them', 5e-5, 2e-3, read_only=True),
    ParamSpec('actuator_substep', 1e-4, 'longest actuator sub-step (s)', 1e-6, 1e-4,
              read_only=True),
    # The bus.
    ParamSpec('cycle_time', 0.001, 'bus cycle h (s)', 0.00025, 0.004, read_only=True),
    ParamSpec('io_delay_cycles', 1, 'bus cycles from a state to the SYNC0 that applies the '
              'command answering it: u_k acts over [t_(k+d), t_(k+d+1)]', 0,
              MAX_IO_DELAY_CYCLES, read_only=True),
    ParamSpec('mode', 'lockstep', 'lockstep (simulated time) or realtime (wall clock)',
              choices=('lockstep', 'realtime'), read_only=True),
    ParamSpec('seed', 0, 'seed of sensor noise and frame losses', 0, 2**31 - 1, read_only=True),
    ParamSpec('braked_joints', [], 'joints held by their brake for the whole run',
              choices=JOINTS, item_type=str, read_only=True),
    ParamSpec('watchdog_timeout', 0.1, 'ESC sync-manager watchdog (s, at least two cycles): no '
              'frame wrote a drive\'s outputs for this long -> SAFE-OP, AL status 0x001B, '
              'outputs zero', 0.0005, 10.0, read_only=True),
    ParamSpec('command_timeout', 0.01, 'drive command timeout (s, at least two cycles): '
              'Operation enabled without a new target for this long -> fault 0x8250',
              0.0005, 10.0, read_only=True),
    ParamSpec('quick_stop.option_code', 7, 'quick stop option code 0x605A of every drive: 0 '
              'torque off, 1/2 torque ramp, 3/4 torque off, each then Switch on disabled; 5/6 '
              'ramp, 7/8 torque off, each then staying in Quick stop active', 0, 8,
              read_only=True),
    ParamSpec('quick_stop.torque_slope', 10000.0, 'quick stop torque ramp (per mille of rated '
              'torque per second, 0x6087): rated torque to zero in 0.1 s', 1.0, 1e7,
              read_only=True),
    ParamSpec('auto_enable', True, 'enable every drive at start (else wait for ~/enable)',
              read_only=True),
    ParamSpec('encoder_resolution', DEFAULT_ENCODER_RESOLUTION,
              'position increments per link revolution (motor encoder x gear ratio)',
              1024, 2**30, read_only=True),
    ParamSpec('link_encoder_resolution', DEFAULT_LINK_ENCODER_BITS,
              'link-side encoder resolution (bits per link revolution)', 10, 32,
              read_only=True),
    ParamSpec('torque_sensor_resolution', 0.01, 'joint torque sensor resolution (Nm per count)',
              1e-6, 1.0, read_only=True),
    ParamSpec('bus', 'memory', 'memory: the in-memory master and drives; wire: a real '
              'EtherCAT master (SOEM through pysoem) of the emulated segment on a veth pair in a '
              'network namespace of its own (needs CAP_NET_ADMIN)', choices=('memory', 'wire'),
              read_only=True),
    ParamSpec('wire.frame_timeout', 0.002, 'wire: how long the master waits for a cycle\'s '
              'frame before it counts it lost (s; in lock-step, from when the slaves are done '
              'with it)', 1e-4, 10.0, read_only=True),
    # Fault injection.
    ParamSpec('fault.frame_loss', 0.0, 'probability that a bus cycle\'s frame is lost',
              0.0, 1.0, read_only=True),
    ParamSpec('fault.extra_sensor_noise', 0.0, 'extra joint torque sensor noise sigma on every '
              'joint (Nm)', 0.0, 10.0, read_only=True),
    ParamSpec('fault.dropout_joint', '', 'drive that drops off the bus (empty: none)',
              choices=('',) + JOINTS, read_only=True),
    ParamSpec('fault.dropout_time', 0.0, 'when fault.dropout_joint drops out (s)', 0.0, 1e6,
              read_only=True),
    ParamSpec('fault.stop_all_on_fault', True, 'when a drive faults, quick-stop every other '
              'enabled drive (brakes close) until reset_faults + enable', read_only=True),
)
_SPECS = spec_table(HARDWARE_PARAMETERS)


@dataclass
class HardwareState:
    """One cycle's published data (fresh arrays every cycle, views of one buffer; shape (n,)
    unless noted).

    ``q``, ``dq``: link position (rad) and velocity (rad/s); ``tau``: sensed joint torque (Nm);
    ``qm``, ``vm``: motor position (link-referred, quantised encoder) and velocity (differenced
    encoder); ``tau_m``: the torque actual value 0x6077, i.e. the motor torque the drive applied
    over the last cycle [t_(k-1), t_k] (the target it latched after the I/O delay, limited and
    quantised to 1 per mille of rated torque, zero while it produces no torque; as the master
    read it, so a lost frame shows the previous value); ``wrench`` (6,): F/T sensor
    fx fy fz (N) tx ty tz (Nm) in the sensor frame; ``tool_position`` (3,): world position of
    the tool point (ground truth); ``friction``: true motor friction torque; ``contact_force``
    (3,): true force of the tool on the environment, world frame (N).
    """

    t: float
    q: np.ndarray
    dq: np.ndarray
    tau: np.ndarray
    qm: np.ndarray
    vm: np.ndarray
    tau_m: np.ndarray
    wrench: np.ndarray
    tool_position: np.ndarray
    friction: np.ndarray
    contact_force: np.ndarray


def _per_joint(values: Mapping[str, Value], name: str) -> np.ndarray:
    return np.array([float(values[f'{joint}.{name}']) for joint in JOINTS])


def resolve_parameters(params: Mapping[str, Value]) -> dict[str, Value]:
    """Validated hardware parameters with defaults filled in; ValueError names the culprit."""
    values = defaults(HARDWARE_PARAMETERS)
    values.update(validate(_SPECS, params, 'hardware'))
    for joint in JOINTS:
        fc = values[f'{joint}.coulomb_friction']
        fs = values[f'{joint}.static_friction']
        if fs < fc:
            raise ValueError(f'hardware: {joint}.static_friction={fs:g} is below '
                             f'{joint}.coulomb_friction={fc:g}')
    if len(values['initial_positions']) != len(JOINTS):
        raise ValueError(f'hardware: initial_positions must have {len(JOINTS)} values, got '
                         f'{values["initial_positions"]}')
    cycle = float(values['cycle_time'])
    for name in ('watchdog_timeout', 'command_timeout'):
        if float(values[name]) < 2.0 * cycle:
            raise ValueError(f'hardware: {name}={values[name]:g} must be at least two cycles '
                             f'({2.0 * cycle:g} s)')
    return values


def actuator_from_parameters(values: Mapping[str, Value]) -> FlexibleJointActuator:
    """The 7 actuators of resolved hardware parameters (see :func:`resolve_parameters`)."""
    return FlexibleJointActuator(
        _per_joint(values, 'rotor_inertia'), _per_joint(values, 'motor_damping'),
        _per_joint(values, 'stiffness'), _per_joint(values, 'coulomb_friction'),
        _per_joint(values, 'static_friction'), _per_joint(values, 'stribeck_velocity'),
        _per_joint(values, 'viscous_friction'), _per_joint(values, 'joint_damping'),
        substep=float(values['actuator_substep']))


def _tool(values: Mapping[str, Value]) -> ToolSpec:
    return ToolSpec(*(float(values[f'tool.{name}'])
                      for name in ('flange_offset', 'length', 'wheel_radius', 'mass',
                                   'friction')))


def _urdf_joints(values: Mapping[str, Value]) -> tuple[str, ...]:
    mapped = [str(values[f'{joint}.urdf_joint']) for joint in JOINTS]
    if any(mapped) and not all(mapped):
        raise ValueError('hardware: set urdf_joint for every joint or for none')
    return tuple(mapped) if all(mapped) else ()


def robot_description(params: Mapping[str, Value]) -> tuple[str, tuple[str, ...]]:
    """The URDF text of the plant as the hardware loads it (arm, F/T sensor joint and tool) and
    the URDF joints that joint1 … joint7 drive (empty: the revolute joints in URDF order), from
    hardware parameters by flat dotted name (missing names take their defaults, names that are
    no plant parameter are ignored)."""
    values = resolve_parameters({k: v for k, v in params.items() if k in _SPECS})
    tool = _tool(values)
    tool.validate()
    return urdf_with_tool(str(values['urdf']) or default_urdf(), tool)[0], _urdf_joints(values)


def world_from_parameters(values: Mapping[str, Value]) -> ArmWorld:
    """The PyBullet arm and environment of resolved hardware parameters."""
    world = ArmWorld(
        urdf=str(values['urdf']), joints=_urdf_joints(values),
        environment=str(values['environment.type']),
        stiffness=float(values['environment.stiffness']),
        damping=float(values['environment.damping']),
        gap=float(values['environment.gap']),
        surface_friction=float(values['environment.friction']),
        initial_positions=values['initial_positions'],
        tool=_tool(values), max_time_step=float(values['physics_time_step']))
    if world.n != len(JOINTS):
        world.close()
        raise ValueError(f'hardware: the URDF has {world.n} revolute joints, '
                         f'the hardware drives {len(JOINTS)}')
    return world


class ArmHardware:
    """The emulated arm at the bus level (see the module docstring); ``params`` are hardware
    parameters by flat dotted name (missing names take their defaults)."""

    def __init__(self, params: Mapping[str, Value]) -> None:
        values = resolve_parameters(params)
        self.parameters = values
        self.joint_names: tuple[str, ...] = JOINTS
        self.n = n = len(JOINTS)
        self.cycle_time = h = float(values['cycle_time'])
        self.cycle = 0
        root = np.random.default_rng(int(values['seed']))
        bus_rng, self._noise_rng = root.spawn(2)
        self._noise_rows: list[list[float]] = []
        dropout_joint = str(values['fault.dropout_joint'])
        dropout_time = float(values['fault.dropout_time'])
        self.actuator = actuator_from_parameters(values)
        self.bus = EthercatBus(
            _per_joint(values, 'torque_limit'), h,
            encoder_resolution=int(values['encoder_resolution']),
            torque_sensor_resolution=float(values['torque_sensor_resolution']),
            watchdog_timeout=float(values['watchdog_timeout']),
            command_timeout=float(values['command_timeout']),
            frame_loss=float(values['fault.frame_loss']),
            rng=bus_rng, names=JOINTS,
            dropout=(JOINTS.index(dropout_joint), dropout_time) if dropout_joint else None,
            stop_all_on_fault=bool(values['fault.stop_all_on_fault']),
            io_delay_cycles=int(values['io_delay_cycles']),
            max_torque=_per_joint(values, 'max_torque'),
            quick_stop_option=int(values['quick_stop.option_code']),
            quick_stop_slope=float(values['quick_stop.torque_slope']))
        self.world = world_from_parameters(values)
        q0, _ = self.world.joint_state()
        self.actuator.reset(q0 + self.world.gravity_torques(q0) / self.actuator.stiffness, q=q0)
        self._braked_list: list[bool] = [j in values['braked_joints'] for j in JOINTS]
        self._any_braked = any(self._braked_list)
        extra = float(values['fault.extra_sensor_noise'])
        # Independent noise sources add in quadrature. The per-cycle path runs on plain floats
        # (cheaper than numpy for 7 values, and the same IEEE arithmetic).
        self._sensor_sigma: list[float] = np.hypot(_per_joint(values, 'sensor_noise'),
                                                   extra).tolist()
        self._sensor_bias: list[float] = _per_joint(values, 'sensor_bias').tolist()
        self._ft_sigma = [float(values['ft_sensor.force_noise'])] * 3 \
            + [float(values['ft_sensor.torque_noise'])] * 3
        self._angle_step = self.bus.scaling.angle_step
        link_bits = int(values['link_encoder_resolution'])
        self._link_angle_step = 2.0 * np.pi / 2.0**link_bits
        self._tau_m = [0.0] * n
        # Slices of one cycle's data array: q, dq, tau, qm, vm, tau_m, wrench, tool_position,
        # friction, contact_force.
        ends = np.cumsum([0, n, n, n, n, n, n, 6, 3, n, 3]).tolist()
        self._state_layout = tuple(slice(a, b) for a, b in zip(ends[:-1], ends[1:]))
        self._state_size = ends[-1]
        # The previous cycle's quantised motor and link positions (for the differenced
        # velocities); None at cycle 0, where the arm is at rest.
        self._previous: tuple[list[float], list[float]] | None = None
        self._commanded = np.zeros(n, dtype=bool)
        self._commanded_version = -1
        if values['auto_enable']:
            self.bus.enable()
        self._state = self._measure()

    # -- device control ----------------------------------------------------------------------

    def enable(self) -> tuple[bool, str]:
        """Bring every drive to Operation enabled over the next cycles (refused if faulted)."""
        return self.bus.enable()

    def disable(self) -> tuple[bool, str]:
        """Disable every drive (brakes close at the next cycle)."""
        return self.bus.disable()

    def reset_faults(self) -> tuple[bool, str]:
        """Reset the faulted drives (they then wait in Switch on disabled for enable)."""
        return self.bus.reset_faults()

    def commanded_joints(self) -> np.ndarray:
        """bool (n,): joints whose command the lock-step waits for (not braked, enabled)."""
        # Drive states change only with the diagnostics: rebuilt when their version moves.
        version = self.bus.diagnostics_version
        if version != self._commanded_version:
            self._commanded = np.array([d.torque_enabled and not b
                                        for d, b in zip(self.bus.drives, self._braked_list)])
            self._commanded_version = version
        return self._commanded.copy()

    @property
    def diagnostics_version(self) -> int:
        """Grows by one whenever what :meth:`diagnostics` returns changed since the previous
        read of it, unchanged otherwise (see
        :attr:`~ecat_arm_core.bus.EthercatBus.diagnostics_version`): build the diagnostics
        only when it moved."""
        return self.bus.diagnostics_version

    def diagnostics(self) -> list[dict]:
        """Per drive: the bus's diagnostics (name, state, statusword, fault_code, fault_cause,
        al_state, al_status_code, working_counter, lost_frames, missed_commands,
        clamped_commands, watchdog_trips, command_timeouts, ...) plus ``fault`` (the drive's
        fault cause, or 'sync manager watchdog' while its slave is in SAFE-OP; empty when
        healthy) and ``braked`` (held by configuration)."""
        out = self.bus.diagnostics()
        for entry, braked in zip(out, self._braked_list, strict=True):
            entry['fault'] = entry['fault_cause'] or (
                entry['cause'] if entry['al_state'] != 'OP' else '')
            entry['braked'] = braked
        return out

    # -- the cycle ---------------------------------------------------------------------------

    def state(self) -> HardwareState:
        """The sensors of the current cycle k (the same object until the next :meth:`step`)."""
        return self._state

    def step(self, command: ArrayLike, received: ArrayLike) -> None:
        """Apply the motor torque commands (Nm) of the drives with ``received[i]`` through the
        bus (quantisation, clamp, NaN -> fault, frame loss, watchdogs), then integrate the plant
        from t_k to t_{k+1}."""
        commands = np.asarray(command, dtype=float)
        fresh = np.asarray(received, dtype=bool)
        if commands.shape != (self.n,) or fresh.shape != (self.n,):
            raise ValueError(f'step: command and received must have shape ({self.n},)')
        command_list: list[float] = commands.tolist()
        fresh_list: list[bool] = fresh.tolist()
        braked = self._braked_list
        if self._any_braked:
            command_list = [0.0 if b else u for u, b in zip(command_list, braked)]
            fresh_list = [b or r for r, b in zip(fresh_list, braked)]
        self._advance(self.bus.exchange_lists(self.cycle * self.cycle_time, command_list,
                                              fresh_list))

    def step_outputs(self, buffers: list[tuple[int, int, float] | None], fresh: list[bool],
                     op: list[bool]) -> None:
        """One cycle whose master is outside (the EtherCAT wire): the drives take the outputs
        its frame wrote (see :meth:`~ecat_arm_core.bus.EthercatBus.exchange_outputs`), then the
        plant is integrated from t_k to t_{k+1}. Braked joints stay braked."""
        self._advance(self.bus.exchange_outputs(self.cycle * self.cycle_time, buffers, fresh, op))

    def drive_inputs(self) -> list[bytes]:
        """Each drive's TxPDO of the current state, as the drive writes it (the wire's inputs)."""
        state = self._state
        return self.bus.drive_inputs(state.qm.tolist(), state.vm.tolist(), state.tau_m.tolist(),
                                     state.tau.tolist())

    def _advance(self, applied: list[float]) -> None:
        """Integrate the plant from t_k to t_{k+1} under the torques the drives applied."""
        bus, braked = self.bus, self._braked_list
        # The brake is closed in every state but Operation enabled (where a steady bus holds
        # every drive).
        if bus.steady:
            locked = braked if self._any_braked else None
        else:
            locked = [d.brake_engaged or b for d, b in zip(bus.drives, braked)]
        self.world.advance(self.actuator, applied, self.cycle_time, locked)
        self._tau_m = applied
        self.cycle += 1
        self._state = self._measure()

    def _measure(self) -> HardwareState:
        h = self.cycle_time
        step, link_step = self._angle_step, self._link_angle_step
        q_true, dq_true = self.world.joint_state_lists()
        # Encoder quantisation as the PDO scaling does it (rint of increments).
        q_link = [rint(x / link_step) * link_step for x in q_true]
        qm_true, _, _, tau_friction = self.actuator.state_lists()
        qm_q = [rint(x / step) * step for x in qm_true]
        tau_spring = self.actuator.transmitted_torque_lists(q_true, dq_true)
        # One row of draws per cycle: n joint torque sensors, then the six F/T channels.
        if not self._noise_rows:
            # Drawn for many cycles at once: the same numbers as one draw per cycle (the
            # generator fills an array in order), a fraction of the cost.
            self._noise_rows = self._noise_rng.standard_normal(
                (_NOISE_BLOCK, self.n + 6)).tolist()
            self._noise_rows.reverse()
        noise = self._noise_rows.pop()
        sensed = [tau + bias + sigma * z for tau, bias, sigma, z in
                  zip(tau_spring, self._sensor_bias, self._sensor_sigma, noise)]
        # Differencing needs the previous quantised positions; at cycle 0 the arm is at rest.
        previous_qm, previous_q = (qm_q, q_link) if self._previous is None else self._previous
        self._previous = (qm_q, q_link)
        # qm_q is on the encoder grid and tau_m is what the bus applied: the bus need not
        # round them again.
        qm, vm, tau_m, tau = self.bus.feedback_lists(
            qm_q, [(a - b) / h for a, b in zip(qm_q, previous_qm)], self._tau_m, sensed,
            on_grid=True)
        wrench, tool_position, contact_force = self.world.tool_readings_lists()
        # One array for the cycle, the fields (in HardwareState's order) are views of it: one
        # allocation instead of ten.
        data = np.fromiter([
            *q_link, *[(a - b) / h for a, b in zip(q_link, previous_q)], *tau, *qm, *vm, *tau_m,
            *[w + sigma * z for w, sigma, z in zip(wrench, self._ft_sigma, noise[self.n:])],
            *tool_position, *tau_friction, *contact_force], float, self._state_size)
        at_q, at_dq, at_tau, at_qm, at_vm, at_tau_m, at_wrench, at_tool, at_friction, \
            at_force = self._state_layout
        return HardwareState(self.cycle * h, data[at_q], data[at_dq], data[at_tau], data[at_qm],
                             data[at_vm], data[at_tau_m], data[at_wrench], data[at_tool],
                             data[at_friction], data[at_force])

    def bus_statistics(self) -> dict[str, object]:
        """What the bus counted that the diagnostics do not show (the wire has more)."""
        return {'bus': 'memory'}

    def close(self) -> None:
        """Release the physics client."""
        self.world.close()
