"""No recorded data is lost when the graph outruns the recorder (README, Performance): the real
recorder of an ``ecat-arm run``, its bag writer slowed by the ECAT_ARM_WRITER_DELAY test hook
(a sleep per message before each batch is written, a slow disk), falls behind; the lock-step
hardware holds the bus until it catches up, and the bag has every message of every cycle."""
from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from ecat_arm.bag.reader import BagReader
from ecat_arm.bag.writer_process import DELAY_ENV

pytestmark = [pytest.mark.ros, pytest.mark.slow]
ECAT_ARM = [sys.executable, '-m', 'ecat_arm.cli']
DURATION = 0.6
CYCLES = 601          # states of cycles 0..600
DELAY = 0.001         # s per message: ~9 a cycle (7 + /rosout, /parameter_events), ~110 cycles/s
PER_CYCLE = ['/clock', '/joint_states', '/motor_states', '/ft_sensor/wrench',
             '/hardware/true_friction', '/joint4/motor_torque_command', '/desired_joint_torques']


@pytest.mark.parametrize('mode', [[], ['--processes']], ids=['composed', 'processes'])
def test_a_slow_writer_holds_the_bus_and_loses_nothing(mode, ros_env, tmp_path) -> None:
    stats = tmp_path / 'stats.json'
    env = {**ros_env, DELAY_ENV: str(DELAY)}
    # The bus may run only 0.1 s ahead of what the recorder has written; lockstep_timeout:
    # no servo frame counts lost on a loaded machine, and the recorder is never given up on.
    result = subprocess.run(
        [*ECAT_ARM, 'run', 'torque_step_rigid', '--duration', str(DURATION), '--bag', 'bags/slow',
         *mode, '--set', 'hardware.recorder_max_lag=0.1', '--set', f'hardware.stats_file={stats}',
         '--set', 'hardware.lockstep_timeout=30'],
        env=env, cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    held = json.loads(stats.read_text())
    assert held['cycles'] == CYCLES - 1
    assert held['recorder_holds'] > 0 and held['recorder_hold_s'] > 0.0, held
    assert held['lockstep_timeouts'] == 0
    reader = BagReader(tmp_path / 'bags' / 'slow')
    assert reader.complete
    for topic in PER_CYCLE:
        _log, stamps, _data = reader.raw(topic)
        np.testing.assert_array_equal(np.sort(stamps), np.arange(CYCLES) * 1_000_000,
                                      err_msg=topic)
    # Every 0.1 s and at every drive state change: what the in-process runner records too.
    _log, stamps, _data = reader.raw('/diagnostics')
    assert len(set(stamps.tolist())) == len(stamps) >= 7
    log = (tmp_path / 'bags' / 'slow' / 'log.txt').read_text()
    assert 'no longer waiting' not in log  # the recorder was waited for, not given up on
