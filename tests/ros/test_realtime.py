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
