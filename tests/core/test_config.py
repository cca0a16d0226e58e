"""The config loader: layering, validation and one-line errors for every kind of bad input."""
from __future__ import annotations

from pathlib import Path

import pytest

from ecat_arm_core.config import (
    ConfigError,
    dump_parameters,
    load_experiment,
    load_param_file,
    parse_set,
    resolve,
)
from ecat_arm_core.control.registry import RENAMED
from ecat_arm_core.control.servo import servo_parameters
from ecat_arm_core.parameters import ParamSpec

SPECS = {
    'hardware': (ParamSpec('duration', 0.0, 'd', 0.0, 1e6), ParamSpec('seed', 0, 's', 0, 2**31),
                 ParamSpec('joint4.static_friction', 22.0, 'Fs', 0.0, 500.0),
                 ParamSpec('braked_joints', [], 'b', item_type=str)),
    'joint4_torque_servo': (ParamSpec('controller', 'pd_adrc', 'c',
                                      choices=('pd_adrc', 'dlr')),
                            ParamSpec('pd_adrc.w0', 300.0, 'w0', 1.0, 1e5)),
}


def specs_for(name):
    return SPECS.get(name)


def _experiment(tmp_path: Path, text: str) -> Path:
    path = tmp_path / 'exp.yaml'
    path.write_text(text)
    return path


GOOD = """
experiment:
  name: step
  kind: torque_step
  duration: 2.5
  seed: 7
  nodes: [hardware, joint4_torque_servo]
  controller: dlr
parameters:
  hardware:
    ros__parameters:
      joint4: {static_friction: 25.0}
      braked_joints: [joint1]
"""


def test_layers_resolve_in_order(tmp_path: Path) -> None:
    exp = load_experiment(str(_experiment(tmp_path, GOOD)))
    base = {'joint4_torque_servo': {'pd_adrc.w0': 400.0},
            'hardware': {'joint4.static_friction': 30.0}}
    out = resolve(exp, specs_for, base=base, sets=['joint4_torque_servo.pd_adrc.w0=500'])
    assert out['hardware'] == {'duration': 2.5, 'seed': 7, 'joint4.static_friction': 25.0,
                               'braked_joints': ['joint1']}
    assert out['joint4_torque_servo'] == {'controller': 'dlr', 'pd_adrc.w0': 500.0}
    assert isinstance(out['joint4_torque_servo']['pd_adrc.w0'], float)
    out = resolve(exp, specs_for, base=base, controller='pd_adrc', duration=1.0, seed=3)
    assert out['joint4_torque_servo']['controller'] == 'pd_adrc'
    assert (out['hardware']['duration'], out['hardware']['seed']) == (1.0, 3)


@pytest.mark.parametrize('sets, message', [
    (['joint4_torque_servo.pd_adrc.w0=-1'], 'below its range'),
    (['joint4_torque_servo.pd_adrc.w0=.nan'], 'finite'),
    (['joint4_torque_servo.pd_adrc.w0=abc'], 'must be a number'),
    (['joint4_torque_servo.bogus=1'], "unknown parameter 'bogus'"),
    (['impedance.x=1'], "'impedance' is not a node"),
    (['joint4_torque_servo.controller=lqr'], 'must be one of pd_adrc, dlr'),
    (['w0=3'], 'expected NODE.PARAM=VALUE'),
])
def test_bad_overrides_are_one_clear_line(tmp_path: Path, sets, message) -> None:
    exp = load_experiment(str(_experiment(tmp_path, GOOD)))
    with pytest.raises(ConfigError) as info:
        resolve(exp, specs_for, base={}, sets=sets)
    assert message in str(info.value) and '\n' not in str(info.value)


def _servo_specs_for(name):
    return servo_parameters() if name == 'joint4_torque_servo' else SPECS.get(name)


@pytest.mark.parametrize('old', sorted(RENAMED))
def test_an_old_servo_parameter_name_is_refused_with_its_new_name(tmp_path: Path, old) -> None:
    exp = load_experiment(str(_experiment(tmp_path, GOOD)))
    with pytest.raises(ConfigError) as info:
        resolve(exp, _servo_specs_for, base={}, sets=[f'joint4_torque_servo.{old}=1.0'])
    assert str(info.value) == f'--set joint4_torque_servo.{old}: renamed, use {RENAMED[old]}'


def test_an_old_name_in_a_file_is_refused_with_the_file_and_the_new_name(tmp_path: Path) -> None:
    path = _experiment(tmp_path, GOOD + '  joint4_torque_servo:\n'
                                        '    ros__parameters: {K_T: 20.0}\n')
    with pytest.raises(ConfigError) as info:
        resolve(load_experiment(str(path)), _servo_specs_for, base={})
    assert str(info.value) == f'{path}: joint4_torque_servo.K_T: renamed, use dlr.k_t'
    exp = load_experiment(str(_experiment(tmp_path, GOOD)))
    with pytest.raises(ConfigError) as info:
        resolve(exp, _servo_specs_for, base={'joint4_torque_servo': {'kp': 0.05}})
    assert str(info.value) == 'config: joint4_torque_servo.kp: renamed, use pd_adrc.kp'


def test_nested_servo_parameters_resolve_to_dotted_names(tmp_path: Path) -> None:
    path = _experiment(tmp_path, GOOD + '  joint4_torque_servo:\n'
                                        '    ros__parameters: {dlr: {k_t: 20}, td: {h0: 0.002}}\n')
    out = resolve(load_experiment(str(path)), _servo_specs_for, base={})['joint4_torque_servo']
    assert (out['dlr.k_t'], out['td.h0'], out['controller']) == (20.0, 0.002, 'dlr')


def test_an_old_name_of_a_node_without_its_new_name_is_just_unknown(tmp_path: Path) -> None:
    exp = load_experiment(str(_experiment(tmp_path, GOOD)))
    with pytest.raises(ConfigError, match="hardware: unknown parameter 'kp'"):
        resolve(exp, _servo_specs_for, base={}, sets=['hardware.kp=1'])


@pytest.mark.parametrize('text, message', [
    ('experiment: [1, 2', 'malformed YAML'),
    ('foo: 1', 'expected an "experiment:" section'),
    ('experiment: {nodes: [hardware], colour: red}', "unknown key 'colour'"),
    ('experiment: {nodes: [joint4_torque_servo]}', 'must include hardware'),
    ('experiment: {nodes: [hardware], kind: dance}', 'experiment.kind'),
    ('experiment: {nodes: [hardware]}\nparameters: {impedance: {ros__parameters: {a: 1}}}',
     'not in experiment.nodes'),
    ('experiment: {nodes: [hardware]}\nparameters: {hardware: {a: 1}}', 'ros__parameters'),
    ('experiment: {nodes: [hardware], duration: -1}', 'positive'),
])
def test_bad_experiment_files(tmp_path: Path, text, message) -> None:
    with pytest.raises(ConfigError) as info:
        load_experiment(str(_experiment(tmp_path, text)))
    assert message in str(info.value)


def test_unknown_node_and_missing_file(tmp_path: Path) -> None:
    exp = load_experiment(str(_experiment(tmp_path, 'experiment: {nodes: [hardware, ghost]}')))
    with pytest.raises(ConfigError, match="unknown node 'ghost'"):
        resolve(exp, specs_for, base={})
    with pytest.raises(ConfigError, match='no such experiment file'):
        load_experiment(str(tmp_path / 'missing.yaml'))
    with pytest.raises(ConfigError, match='unknown experiment'):
        load_experiment('no_such_experiment_name')


def test_param_file_round_trip(tmp_path: Path) -> None:
    resolved = {'hardware': {'duration': 1.0, 'braked_joints': [], 'joint4.static_friction': 2.0}}
    path = tmp_path / 'p.yaml'
    path.write_text(dump_parameters(resolved))
    assert load_param_file(path) == resolved  # empty lists too


def test_parse_set_reads_yaml_values() -> None:
    assert parse_set(['hardware.braked_joints=[joint1, joint2]', 'a.b=true', 'a.c=28']) == {
        'hardware': {'braked_joints': ['joint1', 'joint2']}, 'a': {'b': True, 'c': 28}}


def test_dump_quotes_strings_that_yaml_1_1_reads_as_booleans() -> None:
    """rcl's parameter-file parser is YAML 1.1: a bare y/n/on/off is a bool there."""
    text = dump_parameters({'impedance': {'task_axes': ['x', 'y', 'z'], 'mode': 'on',
                                          'note': 'n'}})
    for word in ('y', 'on', 'n'):
        assert f"'{word}'" in text
    assert "- y\n" not in text
