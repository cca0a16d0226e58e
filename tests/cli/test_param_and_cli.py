"""`ecat-arm` argument handling and `ecat-arm param` against a running servo node."""
from __future__ import annotations

import subprocess
import sys
import time

import pytest

ECAT_ARM = [sys.executable, '-m', 'ecat_arm.cli']


def _cli(args, env, timeout=60):
    if args[0] == 'param' and '--timeout' not in args:
        # The node is up: give a loaded machine's discovery time (the call returns as soon
        # as the node answers), instead of the 5 s default a user waits at a terminal.
        args = [*args, '--timeout', '30']
    return subprocess.run([*ECAT_ARM, *args], env=env, capture_output=True, text=True,
                          timeout=timeout)


def test_help_lists_every_subcommand(ros_env) -> None:
    out = _cli(['--help'], ros_env)
    assert out.returncode == 0
    for name in ('run', 'bench', 'report', 'replay', 'param', 'perf', 'sweep'):
        assert name in out.stdout


@pytest.mark.parametrize('args, message', [
    (['frobnicate'], 'invalid choice'),
    (['run'], 'the following arguments are required'),
    (['run', 'no_such_experiment'], 'unknown experiment'),
    (['run', 'torque_step_rigid', '--set', 'hardware.joint4.static_friction=-3'], 'below'),
    (['run', 'torque_step_rigid', '--set', 'joint9_torque_servo.pd_adrc.w0=3'], 'not a node'),
    (['run', 'torque_step_rigid', '--set', 'joint4_torque_servo.kp=0.05'],
     '--set joint4_torque_servo.kp: renamed, use pd_adrc.kp'),
    (['run', 'torque_step_rigid', '--controller', 'lqr'], 'must be one of'),
    (['run', 'torque_step_rigid', '--duration', '-1'], 'positive'),
    (['param', 'get', 'joint4_torque_servo'], 'needs a parameter NAME'),
])
def test_bad_input_is_one_line_and_exit_2(args, message, ros_env, tmp_path) -> None:
    out = subprocess.run([*ECAT_ARM, *args], env=ros_env, cwd=tmp_path, capture_output=True,
                         text=True, timeout=60)
    assert out.returncode == 2, out.stdout + out.stderr
    assert message in out.stderr
    assert 'Traceback' not in out.stderr and len(out.stderr.strip().splitlines()) == 1
    assert not (tmp_path / 'bags').exists()  # nothing half-written


GET_W0 = ('param', 'get', 'joint4_torque_servo', 'pd_adrc.w0')


@pytest.mark.ros
def test_param_list_get_set_and_refusals(ros_env, processes) -> None:
    servo = subprocess.Popen(
        [sys.executable, '-c', 'import sys; from ecat_arm.nodes.torque_servo import main; '
         'sys.exit(main())', '--ros-args', '-r', '__node:=joint4_torque_servo',
         '-p', 'joint:=joint4'], env=ros_env, stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL, start_new_session=True)  # a pipe nobody reads could fill
    processes.append(servo)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        out = _cli([*GET_W0, '--timeout', '2'], ros_env)
        if out.returncode == 0:
            break
    assert out.returncode == 0, out.stdout + out.stderr
    default_w0 = float(out.stdout)
    assert default_w0 > 0
    listed = _cli(['param', 'list', 'joint4_torque_servo'], ros_env)
    assert listed.returncode == 0
    assert 'controller:' in listed.stdout and 'pd_adrc.kp:' in listed.stdout
    ok = _cli(['param', 'set', 'joint4_torque_servo', 'pd_adrc.w0', '400'], ros_env)  # int → double
    assert ok.returncode == 0, ok.stdout + ok.stderr
    assert float(_cli([*GET_W0], ros_env).stdout) == 400.0
    for name, value, reason in (('pd_adrc.w0', '-1', 'out of range'),
                                ('pd_adrc.w0', '.nan', 'value: nan'),
                                ('controller', 'lqr', 'must be one of'),
                                ('joint', 'joint2', 'read-only'),
                                ('pd_adrc.w0', 'fast', 'type')):
        bad = _cli(['param', 'set', 'joint4_torque_servo', name, value], ros_env)
        assert bad.returncode == 1, (name, value, bad.stdout)
        assert 'refused' in bad.stdout and reason in bad.stdout.lower(), bad.stdout
    assert float(_cli([*GET_W0], ros_env).stdout) == 400.0
    assert servo.poll() is None  # the node keeps running
    missing = _cli(['param', 'get', 'joint4_torque_servo', 'no_such'], ros_env)
    assert missing.returncode == 1 and 'no parameter' in missing.stdout
    renamed = _cli(['param', 'set', 'joint4_torque_servo', 'kp', '0.05'], ros_env)
    assert renamed.returncode == 1
    assert 'no parameter kp (renamed, use pd_adrc.kp)' in renamed.stdout
    absent = _cli(['param', 'list', 'ghost_node', '--timeout', '1'], ros_env)
    assert absent.returncode == 1 and 'not running' in absent.stdout


def _node_process(module: str, args: list[str], env):
    return subprocess.Popen(
        [sys.executable, '-c', f'import sys; from {module} import main; sys.exit(main())',
         '--ros-args', *args], env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        start_new_session=True)


def _wait_for_param(node: str, name: str, env) -> subprocess.CompletedProcess:
    deadline = time.monotonic() + 60
    while True:
        out = _cli(['param', 'get', node, name, '--timeout', '2'], env)
        if out.returncode == 0 or time.monotonic() > deadline:
            return out


@pytest.mark.ros
def test_every_parameter_readable_and_settable_empty_lists_included(ros_env, processes) -> None:
    """The hardware started on its own, as the README shows, has empty-list parameters; the
    impedance node has one that can be set live."""
    from ecat_arm.nodes.hardware import PARAMETERS as HARDWARE
    processes.append(_node_process('ecat_arm.nodes.hardware', [], ros_env))
    processes.append(_node_process('ecat_arm.nodes.impedance', [], ros_env))
    got = _wait_for_param('hardware', 'wait_for_nodes', ros_env)
    assert got.returncode == 0 and got.stdout.strip() == '[]', got.stdout + got.stderr
    listed = _cli(['param', 'list', 'hardware'], ros_env)
    assert listed.returncode == 0, listed.stdout + listed.stderr
    lines = listed.stdout.splitlines()
    rclpy_own = {'use_sim_time', 'start_type_description_service'}
    assert {line.split(':')[0] for line in lines} == {s.name for s in HARDWARE} | rclpy_own
    assert 'wait_for_nodes: []' in lines and 'braked_joints: []' in lines
    assert _wait_for_param('impedance', 'damping', ros_env).stdout.strip() == '[]'
    ok = _cli(['param', 'set', 'impedance', 'damping', '[60, 60, 60, 5, 5, 5]'], ros_env)
    assert ok.returncode == 0, ok.stdout + ok.stderr
    assert _cli(['param', 'get', 'impedance', 'damping'], ros_env).stdout.strip() == \
        '[60.0, 60.0, 60.0, 5.0, 5.0, 5.0]'
    assert _cli(['param', 'set', 'impedance', 'damping', '[]'], ros_env).returncode == 0
    assert _cli(['param', 'get', 'impedance', 'damping'], ros_env).stdout.strip() == '[]'
    bad = _cli(['param', 'set', 'impedance', 'damping', '[60, 60]'], ros_env)
    assert bad.returncode == 1 and 'refused' in bad.stdout and 'damping' in bad.stdout
    assert 'damping: []' in _cli(['param', 'list', 'impedance'], ros_env).stdout.splitlines()
