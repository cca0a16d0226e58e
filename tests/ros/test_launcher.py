"""`ecat-arm run` starts and stops the graph, composed and one process per node, and leaves no
process behind — also when a node is killed; the nodes' lines go to log.txt beside the bag
(errors on the terminal too), and a terminal shows the progress line."""
from __future__ import annotations

import csv
import os
import pty
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from rosbags.rosbag2 import Reader as RosbagsReader

from conftest import cmdline, descendants
from ecat_arm.bag.reader import BagReader
from ecat_arm.cli import main as ecat_arm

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


def _recorded_states(bag: Path) -> int:
    """/joint_states in the bag so far: the recorder flushes a chunk every flush period, and a
    bag still being written reads up to its last complete chunk (its size says little: the
    start-up's parameter events and the run's parameters come first)."""
    try:
        return BagReader(bag).topics['/joint_states'].count
    except (OSError, ValueError, KeyError):  # no bag yet, or no chunk with a state yet
        return 0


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
    # The nodes' lines are in log.txt, not on the (non-terminal) output, and no progress line.
    log = (tmp_path / 'bags' / 'run' / 'log.txt').read_text()
    assert '[hardware]: lock-step at h = 1 ms' in log and '[recorder]: recording' in log
    assert '[INFO]' not in out and 'simulated' not in out, out
    assert out.splitlines()[-2:] == ['bag: bags/run', 'node logs: bags/run/log.txt']
    # The extra file is no part of the bag for other readers, nor for export.
    with RosbagsReader(tmp_path / 'bags' / 'run') as rosbags:
        assert {c.topic: c.msgcount for c in rosbags.connections}['/joint_states'] == 301
    assert ecat_arm(['export', str(tmp_path / 'bags' / 'run'), '--topics', '/joint_states',
                     '--out', str(tmp_path / 'csv')]) == 0
    with (tmp_path / 'csv' / 'joint_states.csv').open(newline='') as f:
        rows = list(csv.reader(f))
    effort = reader.series('/joint_states')['effort'][:, 3]
    column = rows[0].index('joint4.effort')
    np.testing.assert_array_equal([float(r[column]) for r in rows[1:]], effort)


def test_verbose_shows_the_node_lines_and_a_failed_run_its_error(ros_env, processes,
                                                                 tmp_path) -> None:
    p = _start(['torque_step_rigid', '--duration', '0.2', '--bag', 'bags/run', '--verbose'],
               ros_env, processes, tmp_path)
    out, _ = p.communicate(timeout=120)
    assert p.returncode == 0, out
    assert re.search(r'^\[INFO\] \[[0-9.]+\] \[hardware\]: lock-step at h = 1 ms', out, re.M), out
    (tmp_path / 'bad.urdf').write_text('not a robot')  # exists, so only the node finds it bad
    p = _start(['torque_step_rigid', '--duration', '0.2', '--bag', 'bags/failed',
                '--set', 'hardware.urdf=bad.urdf'], ros_env, processes, tmp_path)
    out, _ = p.communicate(timeout=120)
    assert p.returncode == 1, out
    lines = out.splitlines()
    assert 'error: URDF bad.urdf is not valid XML: syntax error: line 1, column 0' in lines
    assert 'ecat-arm run: composed graph exited with code 2: the run failed' in lines
    assert 'ecat-arm run: the last lines of bags/failed/log.txt:' in lines
    assert '[INFO]' not in ''.join(lines[:lines.index('ecat-arm run: the last lines of '
                                                      'bags/failed/log.txt:')])
    assert 'not valid XML' in (tmp_path / 'bags' / 'failed' / 'log.txt').read_text()


def _run_on_a_terminal(args: list[str], env: dict[str, str], processes: list,
                       cwd: Path) -> tuple[int, str]:
    """Run ecat-arm with a pseudo-terminal as stdout and stderr; (exit code, all it wrote)."""
    master, slave = pty.openpty()
    p = subprocess.Popen([*ECAT_ARM, *args], env=env, cwd=cwd, stdin=subprocess.DEVNULL,
                         stdout=slave, stderr=slave, start_new_session=True)
    processes.append(p)
    os.close(slave)
    chunks = []
    while True:
        try:
            chunk = os.read(master, 65536)
        except OSError:  # EIO: every writer has closed the terminal
            break
        if not chunk:
            break
        chunks.append(chunk)
    os.close(master)
    return p.wait(timeout=60), b''.join(chunks).decode(errors='replace')


@pytest.mark.parametrize('mode', [[], ['--processes']], ids=['composed', 'processes'])
def test_a_terminal_shows_the_progress_line(mode, ros_env, processes, tmp_path) -> None:
    code, out = _run_on_a_terminal(['run', 'torque_step_rigid', '--duration', '1.0', '--bag',
                                    'bags/run', *mode], ros_env, processes, tmp_path)
    assert code == 0, out
    frames = [f for f in re.split(r'\r\x1b\[K', out) if ' s simulated' in f]
    assert frames, out
    assert all(re.fullmatch(r'  \d+\.\d / 1\.0 s simulated(, starting|, \d+\.\d\dx real time, '
                            r'ETA \d+:\d\d)?(\r?\n.*)?', f, re.S) for f in frames), frames
    assert re.match(r'  1\.0 / 1\.0 s simulated', frames[-1]), frames[-1]
    assert len(frames) >= 2  # redrawn in place as the run goes, from its start
    assert out.replace('\r\n', '\n').endswith('\nbag: bags/run\nnode logs: bags/run/log.txt\n')


def test_killed_servo_keeps_run_safe_and_ctrl_c_leaves_no_orphans(ros_env, processes,
                                                                 tmp_path) -> None:
    p = _start(['torque_step_rigid', '--duration', '600', '--bag', 'bags/run', '--processes'],
               ros_env, processes, tmp_path)
    bag = tmp_path / 'bags' / 'run'
    assert _wait_for(lambda: _recorded_states(bag) >= 100, 90), 'the graph did not start'
    kids = descendants(p.pid)
    servo = [k for k in kids if 'ecat_arm.nodes.torque_servo ' in ' '.join(cmdline(k))]
    assert len(servo) == 1 and len(kids) >= 4
    os.kill(servo[0], signal.SIGKILL)
    # The run goes on past the kill: the hardware gives the servo up (after
    # lockstep_max_misses lost frames) and the bus runs on, the bag still growing.
    log = bag / 'log.txt'
    assert _wait_for(lambda: log.exists() and 'no command from joint4: no longer waiting'
                     in log.read_text(), 90), 'the hardware did not give the dead servo up'
    states = _recorded_states(bag)
    assert _wait_for(lambda: _recorded_states(bag) > states, 90), 'the run did not go on'
    assert p.poll() is None, 'a dead servo must not end the run'
    os.killpg(p.pid, signal.SIGINT)
    out, _ = p.communicate(timeout=60)
    assert 'node joint4_torque_servo died' in out and 'killing it' not in out, out[-3000:]
    assert p.returncode == 1
    assert _wait_for(lambda: not [k for k in kids if Path(f'/proc/{k}').exists()
                                  and 'Z' not in Path(f'/proc/{k}/stat').read_text()
                                  .rsplit(')', 1)[1].split()[0]], 10)


def test_killed_hardware_ends_the_run_with_its_name(ros_env, processes, tmp_path) -> None:
    p = _start(['torque_step_rigid', '--duration', '600', '--bag', 'bags/run', '--processes'],
               ros_env, processes, tmp_path)
    bag = tmp_path / 'bags' / 'run'
    assert _wait_for(lambda: _recorded_states(bag) >= 100, 90), 'the graph did not start'
    kids = descendants(p.pid)
    hardware = [k for k in kids if 'ecat_arm.nodes.hardware ' in ' '.join(cmdline(k))]
    os.kill(hardware[0], signal.SIGKILL)
    out, _ = p.communicate(timeout=60)
    assert p.returncode == 1
    assert 'hardware exited with code -9' in out
    assert not descendants(p.pid)
    # The recorder was stopped cleanly: the bag is complete and readable.
    assert BagReader(bag).topics['/joint_states'].count > 10


@pytest.mark.parametrize('mode', [[], ['--inprocess']], ids=['composed', 'inprocess'])
def test_ctrl_c_to_the_whole_group_finalises_the_bag(mode, ros_env, processes, tmp_path) -> None:
    """Ctrl-C in a terminal reaches every process of the group, the bag writer's child too:
    the run still ends cleanly with a complete bag, exit code 0, nothing killed. (The composed
    process once hung at exit after finalising its bag, until the launcher killed it: its
    executor never let go of the entities, so they and the DDS participant were torn down only
    while the interpreter exited; a killed child fails the run, so exit code 0 says it
    stopped by itself.)"""
    p = _start(['torque_step_rigid', '--duration', '600', '--bag', 'bags/run', *mode],
               ros_env, processes, tmp_path)
    bag = tmp_path / 'bags' / 'run'
    assert _wait_for(lambda: _recorded_states(bag) >= 100, 90), 'the run did not start'
    os.killpg(p.pid, signal.SIGINT)
    out, _ = p.communicate(timeout=60)
    assert p.returncode == 0, out[-3000:]
    assert 'Traceback' not in out and 'killing it' not in out, out[-3000:]
    assert not descendants(p.pid)
    assert _wait_for(lambda: (bag / 'metadata.yaml').exists(), 10), out[-3000:]
    reader = BagReader(bag)
    assert reader.complete
    assert reader.topics['/joint_states'].count > 100


_NODE = '''
import signal, sys, time
name, code = sys.argv[1], sys.argv[2]

def on_sigint(*_):
    with open(sys.argv[3], 'a') as f:
        f.write(name + '\\n')
    sys.exit(int(code))

signal.signal(signal.SIGINT, signal.SIG_IGN if code == 'ignore' else on_sigint)
print('ready', flush=True)
time.sleep(120)
'''


def test_stop_fails_the_run_for_every_node_that_does_not_end_0(tmp_path, monkeypatch) -> None:
    """After the SIGINT every node must end 0 (its bag finalised): one ending 3 and one that
    ignores the SIGINT (killed after the stop timeout) fail the run, each named; those ending 0
    do not; the recorder gets its SIGINT once the others have ended."""
    from ecat_arm.runtime import launcher
    from ecat_arm.runtime.launcher import Supervisor, plan_run

    monkeypatch.setattr(launcher, 'STOP_TIMEOUT', 2.0)
    lines: list[str] = []
    supervisor = Supervisor(plan_run('torque_step_rigid', bag=str(tmp_path / 'bag')),
                            processes=True, env={'ROS_DOMAIN_ID': '1'}, log=lines.append)
    order = tmp_path / 'sigint_order'
    for name, code in (('hardware', '0'), ('joint4_torque_servo', '3'),
                       ('reference', 'ignore'), ('recorder', '0')):
        child = subprocess.Popen([sys.executable, '-c', _NODE, name, code, str(order)],
                                 stdout=subprocess.PIPE, text=True, start_new_session=True)
        assert child.stdout is not None and child.stdout.readline() == 'ready\n'
        supervisor.children[name] = child
    try:
        supervisor.stop()
    finally:
        for child in supervisor.children.values():
            if child.poll() is None:
                child.kill()
            child.wait()
    assert supervisor.failed == ['joint4_torque_servo', 'reference']
    assert {n: c.returncode for n, c in supervisor.children.items()} == {
        'hardware': 0, 'joint4_torque_servo': 3, 'reference': -signal.SIGKILL, 'recorder': 0}
    assert 'ecat-arm run: joint4_torque_servo ended with exit code 3' in lines
    assert f'ecat-arm run: reference ended with exit code {-signal.SIGKILL}' in lines
    assert any(line.endswith('did not stop: killing it') for line in lines), lines
    # The others get their SIGINT together (in any order they handle it), the recorder after.
    handled = order.read_text().split()
    assert sorted(handled[:2]) == ['hardware', 'joint4_torque_servo'] and handled[2:] == [
        'recorder']

