"""Real-time mode without timing assumptions: what the process asks of the kernel and the garbage
collector (ecat_arm.runtime.realtime), and the closing lines of a run (ecat_arm.commands.run)."""
from __future__ import annotations

import gc
import json
import subprocess
import sys

import pytest

from ecat_arm.commands.run import pacing_lines
from ecat_arm.runtime.realtime import IdleCollection


@pytest.fixture
def collector_state():
    """Whatever a test does to the collector, this process gets its own back."""
    thresholds, enabled = gc.get_threshold(), gc.isenabled()
    yield
    gc.set_threshold(*thresholds)
    gc.enable() if enabled else gc.disable()


def test_idle_collection_collects_only_when_due_and_no_timer_is_close(collector_state) -> None:
    gc.collect()
    gc.set_threshold(100, 10, 10)
    idle = IdleCollection()
    assert not gc.isenabled()
    junk = [[i] for i in range(150)]  # 150 young containers: past the threshold of 100
    assert idle.due()
    idle.collect(lambda: IdleCollection.margin / 2)  # a timer due sooner than the margin
    assert idle.collections == [0, 0, 0] and gc.get_count()[0] >= 100
    idle.collect(lambda: None)                        # no timer at all: collect
    assert idle.collections == [1, 0, 0] and gc.get_count()[0] < 100
    del junk
    # No idle time for too long: past hard_factor x threshold it collects anyway.
    junk = [[i] for i in range(IdleCollection.hard_factor * 100 + 500)]
    idle.collect(lambda: 0.0)
    assert idle.forced == 1 and sum(idle.collections) == 2
    del junk
    idle.stop()
    assert gc.isenabled()


def test_entering_real_time_reports_what_it_got_and_never_fails() -> None:
    # In a child: the scheduling policy and affinity of the test process stay as they are.
    code = ('import os, sys; from ecat_arm.runtime.realtime import enter, scheduling\n'
            'print(enter(0, -1)); print(sys.getswitchinterval())\n'
            'print(enter(0, 100000))\n'
            'print(enter(99, sorted(os.sched_getaffinity(0))[0]))\n')
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                         timeout=60, check=True).stdout.splitlines()
    assert out[0].startswith('SCHED_OTHER, CPUs ')
    assert float(out[1]) == pytest.approx(0.0002)
    assert 'CPU 100000 is not one of' in out[2]
    # Granted (root, CAP_SYS_NICE) or refused with the reason: either way one line, no error.
    assert out[3].startswith('SCHED_FIFO 99, CPUs ') or 'SCHED_FIFO 99 refused' in out[3]


def _realtime_stats(**changes) -> dict:
    stats = {'mode': 'realtime', 'cycles': 4000, 'wall_s': 4.1, 'cycle_time': 0.001,
             'frames': 3990, 'deadline_misses': 10, 'lockstep_timeouts': 0,
             'joint_names': [f'joint{i}' for i in range(1, 8)],
             'missed_commands': [0, 0, 0, 399, 0, 0, 1], 'scheduling': 'SCHED_FIFO 80, CPUs 0,1',
             'p50_us': 250.0, 'p99_us': 1230.0, 'max_us': 4721.2}
    stats.update(changes)
    return stats


def test_closing_lines_of_a_real_time_run_count_every_miss() -> None:
    lines = pacing_lines(_realtime_stats())
    assert lines == [
        'real time: 4000 cycles in 4.1 s; deadlines missed: 10 of 4000 (0.2 %); '
        'scheduling: SCHED_FIFO 80, CPUs 0,1',
        'commands missed (the drive applied an older one): joint4 399 of 3990 (10.0 %); '
        'joint7 1 of 3990 (0.0 %)',
        'state to command: p50 250 us, p99 1230 us, max 4721 us']
    quiet = pacing_lines(_realtime_stats(missed_commands=[0] * 7, p50_us=None))
    assert quiet[1].endswith('none') and len(quiet) == 2


def test_closing_line_of_a_lock_step_run_says_its_speed_and_lost_frames() -> None:
    stats = {'mode': 'lockstep', 'cycles': 2000, 'wall_s': 4.0, 'cycle_time': 0.001,
             'lockstep_timeouts': 0}
    assert pacing_lines(stats) == ['lock-step: 2000 cycles in 4.0 s, 0.50x real time; '
                                   'no frame lost']
    stats['lockstep_timeouts'] = 3
    assert pacing_lines(stats)[0].endswith(
        '3 frames lost (a command came later than lockstep_timeout)')
    assert json.loads(json.dumps(stats)) == stats  # what the hardware writes: plain JSON


@pytest.mark.ros
@pytest.mark.slow
def test_a_real_time_run_counts_its_misses_consistently_and_says_them(ros_env, tmp_path) -> None:
    """Whatever this machine's timing (nothing here depends on it), the statistics of a
    real-time run add up: one frame per cycle, a missed command only for the drive that has a
    servo, one latency per command answering a state, the same on /diagnostics as counted by
    then, and the closing lines say it."""
    from rosbags.typesys import Stores, get_typestore

    from ecat_arm.bag.reader import BagReader

    stats_file = tmp_path / 'stats.json'
    result = subprocess.run(
        [sys.executable, '-m', 'ecat_arm.cli', 'run', 'torque_step_rigid', '--realtime',
         '--duration', '2', '--bag', str(tmp_path / 'bag'),
         '--set', f'hardware.stats_file={stats_file}'],
        env=ros_env, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr[-3000:]
    stats = json.loads(stats_file.read_text())
    assert stats['mode'] == 'realtime' and stats['cycles'] == 2000
    assert stats['frames'] == 2000  # one frame per cycle run; skipped periods are misses
    joint4 = stats['joint_names'].index('joint4')
    missed = stats['missed_commands']
    assert len(missed) == 7 and all(m == 0 for i, m in enumerate(missed) if i != joint4)
    assert 0 <= missed[joint4] <= 2000
    answered = sum(stats['latency_histogram_us'].values())
    assert 0 < answered <= 2001  # at most one per state, late ones included
    assert stats['p50_us'] <= stats['p99_us'] <= max(stats['max_us'], stats['p99_us'])
    # joint4's commands in the bag answer states; fewer than the states only if some were
    # skipped, never more
    reader = BagReader(tmp_path / 'bag')
    assert answered <= reader.topics['/joint4/motor_torque_command'].count <= 2001
    store = get_typestore(Stores.ROS2_JAZZY)
    last = store.deserialize_cdr(reader.raw('/diagnostics')[2][-1],
                                 'diagnostic_msgs/msg/DiagnosticArray')
    bus = {kv.key: kv.value for kv in last.status[-1].values}
    by_drive = [int(x) for x in bus['missed_commands_by_drive'].split()]
    assert len(by_drive) == 7 and by_drive[joint4] <= missed[joint4]
    assert int(bus['missed_commands']) == sum(by_drive)
    histogram = dict(item.split(':') for item in bus['latency_histogram_us'].split())
    assert list(histogram) == list(stats['latency_histogram_us'])
    out = result.stdout
    assert ('real time: 2000 cycles in ' in out
            and f'scheduling: {stats["scheduling"]}' in out), out
    assert 'commands missed (the drive applied an older one): ' in out
