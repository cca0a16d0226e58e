"""Bad configuration and files: `ecat-arm run` refuses a malformed or inconsistent experiment,
an unknown parameter, a missing URDF or a joint that does not exist with one line on stderr and
exit code 2, before anything starts (no bag directory); `ecat-arm replay` refuses a file that is
not a complete MCAP bag the same way. (`ecat-arm report` on bad bags: tests/bag/test_report_cli.py.)
"""
from __future__ import annotations

import subprocess
import sys

import pytest

from ecat_arm.cli import main

GOOD_HEAD = 'experiment: {name: probe, kind: free, duration: 0.1, nodes: [hardware, recorder]}\n'
EXPERIMENTS = {
    'malformed_yaml': ('experiment: {name: probe, nodes: [hardware\n', 'malformed YAML'),
    'unknown_top_level_key': (GOOD_HEAD + 'extras: 1\n', "unknown top-level key 'extras'"),
    'unknown_experiment_key': (
        'experiment: {name: probe, nodes: [hardware], speed: 2}\n', "unknown key 'speed'"),
    'unknown_parameter': (
        GOOD_HEAD + 'parameters: {hardware: {ros__parameters: {bogus: 1}}}\n',
        "unknown parameter 'bogus'"),
    'out_of_range_parameter': (
        GOOD_HEAD + 'parameters: {hardware: {ros__parameters: {cycle_time: 0.5}}}\n',
        'cycle_time'),
    'servo_of_a_missing_joint': (
        'experiment: {name: probe, nodes: [hardware, joint9_torque_servo, recorder]}\n',
        "unknown node 'joint9_torque_servo'"),
    'braked_missing_joint': (
        GOOD_HEAD + 'parameters: {hardware: {ros__parameters: {braked_joints: [joint9]}}}\n',
        "got 'joint9'"),
}


def _assert_refused(code: int, err: str, message: str, tmp_path) -> None:
    assert code == 2
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith('ecat-arm run: ') and message in lines[0]
    assert 'Traceback' not in err
    assert not (tmp_path / 'bag').exists() and not (tmp_path / 'bags').exists()


@pytest.mark.parametrize('case', list(EXPERIMENTS))
def test_bad_experiment_file_exits_2_with_one_line_and_creates_no_bag(case, tmp_path, capsys,
                                                                     monkeypatch) -> None:
    text, message = EXPERIMENTS[case]
    path = tmp_path / 'probe.yaml'
    path.write_text(text)
    monkeypatch.chdir(tmp_path)
    code = main(['run', str(path), '--bag', str(tmp_path / 'bag')])
    _assert_refused(code, capsys.readouterr().err, message, tmp_path)


@pytest.mark.parametrize('sets, message', [
    (['hardware.urdf=/no/such.urdf'], 'hardware.urdf: no such file: /no/such.urdf'),
    (['hardware.braked_joints=[joint9]'], "got 'joint9'"),
    (['joint9_torque_servo.pd_adrc.kp=1.0'], "'joint9_torque_servo' is not a node"),
    (['hardware.fault.frame_loss=1.5'], 'fault.frame_loss'),
    (['joint4_torque_servo.controller=fuzzy'], 'controller'),
], ids=['missing_urdf', 'braked_joint9', 'servo_joint9', 'loss_above_1', 'unknown_controller'])
def test_bad_override_exits_2_with_one_line_and_creates_no_bag(sets, message, tmp_path, capsys,
                                                              monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    argv = ['run', 'torque_step_rigid', '--duration', '0.1', '--bag', str(tmp_path / 'bag')]
    for item in sets:
        argv += ['--set', item]
    code = main(argv)
    _assert_refused(code, capsys.readouterr().err, message, tmp_path)


def test_module_entry_point_reports_bad_input_as_one_line_without_traceback(tmp_path,
                                                                          ros_env) -> None:
    """``python -m ecat_arm.cli`` (the form the tests and the launcher use) behaves as the
    ``ecat-arm`` console script."""
    result = subprocess.run(
        [sys.executable, '-m', 'ecat_arm.cli', 'run', 'torque_step_rigid', '--set',
         'hardware.urdf=/no/such.urdf', '--bag', str(tmp_path / 'bag')],
        env=ros_env, cwd=tmp_path, capture_output=True, text=True, timeout=60)
    _assert_refused(result.returncode, result.stderr, 'no such file: /no/such.urdf', tmp_path)


@pytest.fixture
def bad_bag_files(tmp_path):
    """A text file named .mcap, and a real bag cut after 300 bytes."""
    from ecat_arm.bag.writer import Rosbag2McapWriter
    from ecat_arm.joint_state_codec import JointStateCodec

    not_mcap = tmp_path / 'notes.mcap'
    not_mcap.write_text('hello')
    codec = JointStateCodec(['joint4'])
    with Rosbag2McapWriter(tmp_path / 'good') as w:
        ch = w.add_topic('/joint_states', 'sensor_msgs/msg/JointState')
        for k in range(200):
            w.write(ch, codec.encode(0, k * 1_000_000, [0.0], [0.0], [float(k)]), k, k)
    cut = tmp_path / 'cut.mcap'
    cut.write_bytes((tmp_path / 'good' / 'good_0.mcap').read_bytes()[:300])
    return {'not_mcap': (not_mcap, 'not an MCAP file'),
            'truncated': (cut, 'truncated MCAP file')}


@pytest.mark.parametrize('case', ['not_mcap', 'truncated'])
def test_replay_of_a_bad_bag_exits_2_with_one_line(case, bad_bag_files, capsys) -> None:
    path, message = bad_bag_files[case]
    assert main(['replay', str(path)]) == 2
    err = capsys.readouterr().err
    assert err.count('\n') == 1 and message in err and str(path) in err
