"""`ecat-arm run` starts and stops the graph, composed and one process per node, and leaves no
process behind — also when a node is killed."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from conftest import cmdline, descendants
from ecat_arm.bag.reader import BagReader

pytestmark = [pytest.mark.ros, pytest.mark.slow]
ECAT_ARM = [sys.executable, '-m', 'ecat_arm.cli']


def _start(args, ros_env, processes, tmp_path):
    p = subprocess.Popen([*ECAT_ARM, 'run', *args], env=ros_env, cwd=tmp_path,
                         stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                         start_new_session=True)
    processes.append(p)
    return p


def _wait_for(predicate, timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.1)
    return False


def _mcap_bytes(bag: Path) -> int:
    files = list(bag.glob('*.mcap'))
    return files[0].stat().st_size if files else 0


@pytest.mark.parametrize('mode', [[], ['--processes']], ids=['composed', 'processes'])
def test_run_to_duration_records_and_exits_clean(mode, ros_env, processes, tmp_path) -> None:
    p = _start(['torque_step_rigid', '--duration', '0.3', '--bag', 'bags/run', *mode],
               ros_env, processes, tmp_path)
    out, _ = p.communicate(timeout=120)
    assert p.returncode == 0, out
    assert not descendants(p.pid)
    reader = BagReader(tmp_path / 'bags' / 'run')
    counts = {t: i.count for t, i in reader.topics.items()}
    assert counts['/joint_states'] == 301  # states of cycles 0..300
    assert counts['/joint4/motor_torque_command'] == 301  # every state is answered
    assert counts['/desired_joint_torques'] == 301


def test_killed_servo_keeps_run_safe_and_ctrl_c_leaves_no_orphans(ros_env, processes,
                                                                 tmp_path) -> None:
    p = _start(['torque_step_rigid', '--duration', '600', '--bag', 'bags/run', '--processes'],
               ros_env, processes, tmp_path)
    bag = tmp_path / 'bags' / 'run'
    assert _wait_for(lambda: _mcap_bytes(bag) > 50_000, 90), 'the graph did not start'
    kids = descendants(p.pid)
    servo = [k for k in kids if 'torque_servo_node' in ' '.join(cmdline(k))]
    assert len(servo) == 1 and len(kids) >= 4
    os.kill(servo[0], signal.SIGKILL)
    time.sleep(2.0)
    assert p.poll() is None, 'a dead servo must not end the run'
    os.killpg(p.pid, signal.SIGINT)
    out, _ = p.communicate(timeout=60)
    assert 'node joint4_torque_servo died' in out
    assert p.returncode == 1
    assert _wait_for(lambda: not [k for k in kids if Path(f'/proc/{k}').exists()
                                  and 'Z' not in Path(f'/proc/{k}/stat').read_text()
                                  .rsplit(')', 1)[1].split()[0]], 10)


def test_killed_hardware_ends_the_run_with_its_name(ros_env, processes, tmp_path) -> None:
    p = _start(['torque_step_rigid', '--duration', '600', '--bag', 'bags/run', '--processes'],
               ros_env, processes, tmp_path)
    bag = tmp_path / 'bags' / 'run'
    assert _wait_for(lambda: _mcap_bytes(bag) > 50_000, 90), 'the graph did not start'
    kids = descendants(p.pid)
    hardware = [k for k in kids if 'hardware_node' in ' '.join(cmdline(k))]
    os.kill(hardware[0], signal.SIGKILL)
    out, _ = p.communicate(timeout=60)
    assert p.returncode == 1
    assert 'hardware exited with code -9' in out
    assert not descendants(p.pid)
    # The recorder was stopped cleanly: the bag is complete and readable.
    assert BagReader(bag).topics['/joint_states'].count > 10


# One rerun: once in six full-suite runs here the composed process hung for the launcher's
# 15 s stop timeout after its recorder had finalised the bag (teardown, cause not found).
@pytest.mark.flaky(reruns=1)
@pytest.mark.parametrize('mode', [[], ['--inprocess']], ids=['composed', 'inprocess'])
def test_ctrl_c_to_the_whole_group_finalises_the_bag(mode, ros_env, processes, tmp_path) -> None:
    """Ctrl-C in a terminal reaches every process of the group, the bag writer's child too:
    the run still ends cleanly with a complete bag."""
    p = _start(['torque_step_rigid', '--duration', '600', '--bag', 'bags/run', *mode],
               ros_env, processes, tmp_path)
    bag = tmp_path / 'bags' / 'run'
    assert _wait_for(lambda: _mcap_bytes(bag) > 50_000, 90), 'the run did not start'
    os.killpg(p.pid, signal.SIGINT)
    out, _ = p.communicate(timeout=60)
    assert 'Traceback' not in out, out[-3000:]
    assert _wait_for(lambda: (bag / 'metadata.yaml').exists(), 10), out[-3000:]
    reader = BagReader(bag)
    assert reader.complete
    assert reader.topics['/joint_states'].count > 100
