"""The tables of docs/design.md that come straight from the code, generated from it.

Each table is a block of docs/design.md between ``<!-- NAME:begin -->`` and ``<!-- NAME:end -->``;
tests/core/test_design_doc.py regenerates every block and checks that the document holds it
verbatim, so the document cannot drift from the code.

    python scripts/design_tables.py            # print every block, with its markers
    python scripts/design_tables.py --write    # rewrite the blocks of docs/design.md in place
    python scripts/design_tables.py --check    # exit 1 when docs/design.md is out of date
    python scripts/design_tables.py --json     # {block: text, or null when not available}

Blocks: ``actuator-table`` (ecat_arm_core.actuator.ACTUATORS), ``hardware-parameters`` and
``joint-parameters`` (ecat_arm_core.hardware.HARDWARE_PARAMETERS), ``environments``
(ecat_arm_core.arm_world.ENVIRONMENTS), ``servo-parameters`` (the servo's parameter specs and
ecat_arm_core.control.tuning.default_gains for every actuator), ``experiments``
(config/experiments/*.yaml) and, when the module
``ecat_arm.topics`` is installed, ``topics`` (names, types and QoS of the graph's topics).
"""
from __future__ import annotations

import argparse
import importlib
import json
import math
import re
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

DOC = Path(__file__).resolve().parents[1] / 'docs' / 'design.md'

#: Every servo parameter in table order, with what it is (unit). A parameter the code has and
#: this list lacks (or the reverse) stops the generator: the document must name it.
SERVO_MEANING = {
    'joint': 'joint the servo drives (fixed; follows from the node name)',
    'controller': 'the torque law, switched live without a bump',
    'dm_hat': 'plant knowledge: rotor inertia D_m, link-referred (kg m²)',
    'km_hat': 'plant knowledge: joint stiffness K_m (Nm/rad)',
    'tau_limit': 'saturation of the motor torque command (Nm)',
    'td.r0': 'TD speed factor: acceleration bound of the filtered torque (Nm/s²)',
    'td.h0': 'TD filter factor (s), at least the cycle time',
    'use_dtau_d': 'differentiate tau_d with a second TD (else dtau_d = ddtau_d = 0)',
    'blend_time': 'time constant of the bumpless-transfer offset (s)',
    'pd_adrc.kp': 'outer PD: P gain ((rad/s)/Nm)',
    'pd_adrc.kd': 'outer PD: D gain ((rad/s)/(Nm/s))',
    'pd_adrc.w0': 'velocity ESO bandwidth ω_0 (rad/s)',
    'pd_adrc.wc': 'velocity loop bandwidth ω_c (rad/s); k_AP = ω_c·dm_hat',
    'pd_adrc.use_vff': 'add the velocity feed-forward v_ff (eq. 17)',
    'adrc.w0': 'torque ESO bandwidth (rad/s)',
    'adrc.wc': 'torque loop bandwidth (rad/s)',
    'dlr.k_t': 'torque feedback gain K_T (-)',
    'dlr.d_s': 'torque derivative gain D_S (s)',
    'tdc.m': 'inertia estimate M ≈ D_m/K_m (s²); stable for M < 2·D_m/K_m',
    'tdc.k_p': 'error stiffness K_P (1/s²)',
    'tdc.k_d': 'error damping K_D (1/s)',
    'pid.kp': 'proportional gain (-)',
    'pid.ki': 'integral gain (1/s)',
    'pid.kd': 'derivative gain on the sensed torque (s)',
}

#: The graph's topics: publisher → subscribers, QoS ('state': the graph's STATE_QOS), what it
#: carries. ``/joint{i}/motor_torque_command`` stands for the seven servo command topics.
COMMAND = '/joint{i}/motor_torque_command'
TOPIC_ROWS: dict[str, tuple[str, str, str]] = {
    '/clock': ('hardware → the time source of the other nodes, reference, recorder', 'state',
               't_k, published first in each cycle'),
    '/joint_states': ('hardware → servos, impedance, recorder', 'state',
                      'link position q, link velocity (differenced encoder), effort = sensed '
                      'joint torque'),
    '/motor_states': ('hardware → servos, recorder', 'state',
                      'motor position (link-referred), motor velocity v_m, effort = torque '
                      'actual (what the drive applied over the previous cycle)'),
    '/ft_sensor/wrench': ('hardware → recorder', 'state',
                          'wrist F/T sensor, frame `ft_sensor` (monitoring only)'),
    '/hardware/true_friction': ('hardware → recorder', 'state',
                                'ground truth: effort = motor friction per joint, then '
                                '`contact_force_x/y/z` (world, N)'),
    '/diagnostics': ('hardware → recorder', 'state',
                     'one status per drive and one for the bus; on a drive state change and '
                     'every `diagnostics_period`'),
    COMMAND: ('servo i → hardware, recorder', 'state',
              'effort[0] = motor torque command; stamp = the state it answers'),
    '/desired_joint_torques': ('reference or impedance → servos, recorder', 'state',
                               'effort = tau_d, velocity = v_ff (reference: empty) of the joints '
                               'it names'),
    '/impedance/pose': ('impedance → recorder', 'state', 'tool pose X, frame `world`'),
    '/impedance/reference_pose': ('impedance → recorder', 'state',
                                  'reference pose X_r, frame `world`'),
    '/recorder/progress': ('recorder → hardware', 'reliable, volatile, keep_last 10 (not '
                           'recorded)', 'stamp of the last message written to the bag (its '
                           'receive time if it has none or a later one)'),
    '/parameter_events': ('every node → recorder', 'rclpy default', 'accepted parameter changes'),
    '/rosout': ('every node → recorder', 'rclpy default', 'log lines'),
}


# -- formatting ---------------------------------------------------------------------------------

def _number(value: object) -> str:
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, float):
        return f'{value:.6g}'
    return str(value)


def _value(value: object) -> str:
    if isinstance(value, str):
        return f"`'{value}'`" if not value else f'`{value}`'
    if isinstance(value, list):
        return '`[' + ', '.join(_number(v) for v in value) + ']`'
    return _number(value)


def _range(spec: Any) -> str:
    choices, low, high = spec.choices, spec.low, spec.high
    if choices:
        return ' \\| '.join(f'`{c}`' if c else "`''`" for c in choices)
    if low is not None and high is not None:
        return f'{_number(low)} … {_number(high)}'
    return 'bool' if isinstance(spec.default, bool) else '—'


def _cell(text: str) -> str:
    return text.replace('|', '\\|')


def _table(header: Sequence[str], rows: Sequence[Sequence[str]],
           align: Sequence[str] | None = None) -> str:
    align = align or ['---'] * len(header)
    lines = ['| ' + ' | '.join(header) + ' |', '|' + '|'.join(align) + '|']
    lines += ['| ' + ' | '.join(row) + ' |' for row in rows]
    return '\n'.join(lines) + '\n'


def _joint_groups() -> list[tuple[list[str], object]]:
    """Consecutive joints with the same actuator data, in joint order."""
    from ecat_arm_core.actuator import ACTUATORS
    groups: list[tuple[list[str], object]] = []
    for joint, data in ACTUATORS.items():
        if groups and groups[-1][1] == data:
            groups[-1][0].append(joint)
        else:
            groups.append(([joint], data))
    return groups


def _group_label(joints: list[str]) -> str:
    return ', '.join(j.removeprefix('joint') for j in joints)


# -- the blocks -----------------------------------------------------------------------------------

def actuator_table() -> str:
    """ACTUATORS (link-referred SI), with the PDO torque resolution and sqrt(Km/Dm)."""
    from ecat_arm_core.pdo import PERMILLE
    header = ['joints', 'tau_max Nm', 'D_m kg·m²', 'K_m Nm/rad', 'B_m Nm·s/rad', 'F_c Nm',
              'F_s Nm', 'v_s rad/s', 'D_j Nm·s/rad', 'sensor σ Nm', 'torque step Nm',
              '√(K_m/D_m) rad/s']
    rows = []
    for joints, a in _joint_groups():
        rows.append([_group_label(joints), *(_number(float(getattr(a, name))) for name in (
            'tau_max', 'rotor_inertia', 'stiffness', 'motor_damping', 'coulomb_friction',
            'static_friction', 'stribeck_velocity', 'joint_damping', 'sensor_noise')),
            _number(a.tau_max / PERMILLE), f'{math.sqrt(a.stiffness / a.rotor_inertia):.1f}'])
    return _table(header, rows, ['---'] + ['---:'] * (len(header) - 1))


def _hardware_specs(per_joint: bool) -> list[Any]:
    from ecat_arm_core.hardware import HARDWARE_PARAMETERS
    if per_joint:
        return [s for s in HARDWARE_PARAMETERS if s.name.startswith('joint4.')]
    return [s for s in HARDWARE_PARAMETERS if not re.match(r'^joint\d\.', s.name)]


def hardware_parameters() -> str:
    """The world, bus and fault parameters of the hardware (all fixed while it runs)."""
    rows = [[f'`{s.name}`', _value(s.default), _range(s), _cell(s.description)]
            for s in _hardware_specs(per_joint=False)]
    return _table(['parameter', 'default', 'range', 'what'], rows)


def joint_parameters() -> str:
    """The per-joint plant parameters ``jointN.*`` (joint 4's defaults)."""
    rows = [[f'`jointN.{s.name.partition(".")[2]}`', _value(s.default), _range(s),
             _cell(s.description.replace('the 4. revolute', 'the N-th revolute'))]
            for s in _hardware_specs(per_joint=True)]
    return _table(['parameter', 'joint 4 default', 'range', 'what'], rows)


def environments() -> str:
    """Nominal contact stiffness and damping per environment type."""
    from ecat_arm_core.arm_world import ENVIRONMENTS
    rows = [[f'`{name}`', '—' if nominal is None else _number(nominal[0]),
             '—' if nominal is None else _number(nominal[1])]
            for name, nominal in ENVIRONMENTS.items()]
    return _table(['`environment.type`', 'stiffness N/m', 'damping N·s/m'], rows,
                  ['---', '---:', '---:'])


def _servo_specs() -> dict[str, Any]:
    """The servo's parameter specs by name, in table order."""
    from ecat_arm_core.control.servo import servo_parameters as specs_of_the_servo
    specs = {s.name: s for s in specs_of_the_servo()}
    missing, unknown = set(SERVO_MEANING) - set(specs), set(specs) - set(SERVO_MEANING)
    if missing or unknown:
        raise SystemExit(f'design_tables: servo parameters changed: not in the code '
                         f'{sorted(missing)}, not in SERVO_MEANING {sorted(unknown)}')
    return {name: specs[name] for name in SERVO_MEANING}


def servo_parameters() -> str:
    """Every servo parameter: range, default per actuator (tuning.default_gains at the default
    cycle time, the spec's default where tuning has no rule), what it is."""
    from ecat_arm_core.control.tuning import PlantKnowledge, default_gains
    from ecat_arm_core.hardware import HARDWARE_PARAMETERS
    h = float(next(s.default for s in HARDWARE_PARAMETERS if s.name == 'cycle_time'))
    groups = _joint_groups()
    tuned = []
    for _joints, a in groups:
        gains = default_gains(PlantKnowledge(a.rotor_inertia, a.stiffness, a.tau_max, h))
        tuned.append(gains)
    header = ['parameter', 'range', *(f'joints {_group_label(j)}' if len(j) > 1
                                      else f'joint {_group_label(j)}' for j, _ in groups), 'what']
    rows = []
    for name, spec in _servo_specs().items():
        if name == 'joint':
            cells = [', '.join(f'`{j}`' for j in joints) for joints, _ in groups]
            limits = '`joint1` … `joint7`'
        else:
            cells = [_value(gains.get(name, spec.default)) for gains in tuned]
            limits = _range(spec)
        rows.append([f'`{name}`', limits, *cells, SERVO_MEANING[name]])
    return _table(header, rows)


def _qos_text(profile: Any) -> str:
    return (f'{profile.reliability.short_key}, {profile.durability.short_key}, '
            f'{profile.history.short_key} {profile.depth}')


def topics() -> str | None:
    """The graph's topics (None when ``ecat_arm.topics`` is not installed)."""
    try:
        module = importlib.import_module('ecat_arm.topics')
    except ImportError:
        return None
    known = dict(module.GRAPH_TOPICS)
    known[module.RECORDER_PROGRESS] = 'rosgraph_msgs/msg/Clock'
    commands = {name: t for name, t in known.items()
                if re.fullmatch(r'/joint[1-7]/motor_torque_command', name)}
    if len(commands) != 7 or len(set(commands.values())) != 1:
        raise SystemExit(f'design_tables: expected 7 command topics of one type, got {commands}')
    for name in commands:
        del known[name]
    known[COMMAND] = next(iter(commands.values()))
    if set(known) != set(TOPIC_ROWS):
        raise SystemExit(f'design_tables: topics changed: not in the code '
                         f'{sorted(set(TOPIC_ROWS) - set(known))}, not in TOPIC_ROWS '
                         f'{sorted(set(known) - set(TOPIC_ROWS))}')
    state_qos = _qos_text(module.STATE_QOS)
    rows = [[f'`{name}`', f'`{known[name]}`', path, state_qos if qos == 'state' else qos,
             content] for name, (path, qos, content) in TOPIC_ROWS.items()]
    return _table(['topic', 'type', 'publisher → subscribers', 'QoS offered', 'content'], rows)


def experiments() -> str:
    """The experiments of config/experiments (this repository's, whatever ECAT_ARM_CONFIG says)."""
    from ecat_arm_core.config import load_experiment
    rows = []
    for path in sorted((DOC.parents[1] / 'config' / 'experiments').glob('*.yaml')):
        exp = load_experiment(str(path))
        servos = [n.removeprefix('joint').removesuffix('_torque_servo') for n in exp.nodes
                  if re.fullmatch(r'joint[1-7]_torque_servo', n)]
        others = [n for n in exp.nodes if not re.fullmatch(r'joint[1-7]_torque_servo', n)]
        nodes = ', '.join(others[:1] + ([f'servo{"s" if len(servos) > 1 else ""} '
                                         + ', '.join(servos)] if servos else []) + others[1:])
        settings = '; '.join(
            f'{node}: ' + ', '.join(f'{k}={_number(v) if not isinstance(v, list) else v}'
                                    for k, v in params.items())
            for node, params in exp.parameters.items())
        rows.append([f'`{exp.name}`', exp.kind, _number(exp.duration), str(exp.seed),
                     str(exp.controller or '—'), nodes,
                     _cell(settings.replace("'", '')) or '—'])
    return _table(['experiment', 'kind', 'duration s', 'seed', 'controller', 'nodes',
                   'overrides of config/*.yaml'], rows)


BLOCKS: dict[str, Callable[[], str | None]] = {
    'actuator-table': actuator_table,
    'joint-parameters': joint_parameters,
    'environments': environments,
    'hardware-parameters': hardware_parameters,
    'servo-parameters': servo_parameters,
    'experiments': experiments,
    'topics': topics,
}


def blocks() -> dict[str, str]:
    """Every block that can be generated here, by name."""
    out = {}
    for name, make in BLOCKS.items():
        text = make()
        if text is not None:
            out[name] = text
    return out


def marked(name: str, text: str) -> str:
    return f'<!-- {name}:begin -->\n{text}<!-- {name}:end -->'


def updated(document: str, generated: dict[str, str]) -> str:
    """``document`` with every generated block replaced (a missing marker pair is an error)."""
    for name, text in generated.items():
        begin, end = (re.escape(f'<!-- {name}:{edge} -->') for edge in ('begin', 'end'))
        pattern = re.compile(rf'{begin}\n.*?{end}', re.DOTALL)
        if not pattern.search(document):
            raise SystemExit(f'design_tables: {DOC.name} has no block {name}')
        document = pattern.sub(lambda _m, n=name, t=text: marked(n, t), document)
    return document


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    what = parser.add_mutually_exclusive_group()
    what.add_argument('--write', action='store_true', help=f'update {DOC.name} in place')
    what.add_argument('--check', action='store_true', help=f'exit 1 if {DOC.name} is stale')
    what.add_argument('--json', action='store_true', help='every block as JSON (null: not '
                      'available here)')
    args = parser.parse_args(argv)
    if args.json:
        print(json.dumps({name: make() for name, make in BLOCKS.items()}))
        return 0
    generated = blocks()
    if not (args.write or args.check):
        print('\n\n'.join(marked(n, t) for n, t in generated.items()))
        return 0
    document = DOC.read_text()
    new = updated(document, generated)
    if args.check:
        if new != document:
            print(f'{DOC.name} is out of date: run python scripts/design_tables.py --write',
                  file=sys.stderr)
            return 1
        return 0
    DOC.write_text(new)
    return 0


if __name__ == '__main__':
    sys.exit(main())
