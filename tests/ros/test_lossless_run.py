"""A 10 s lock-step run at 1 kHz loses no message on any topic of the graph (issue: bags)."""
from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from ecat_arm.bag.reader import BagReader

pytestmark = [pytest.mark.ros, pytest.mark.slow]


def test_ten_seconds_at_1khz_every_cycle_recorded_once(ros_env, tmp_path) -> None:
    result = subprocess.run([sys.executable, '-m', 'ecat_arm.cli', 'run', 'torque_step_elastic',
                             '--duration', '10', '--bag', 'bags/ten'], env=ros_env,
                            cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stdout[-2000:] + result.stderr[-2000:]
    reader = BagReader(tmp_path / 'bags' / 'ten')
    assert reader.complete
    expected = np.arange(10001) * 1_000_000  # t_0 .. t_10000, ns
    for topic in ('/clock', '/joint_states', '/motor_states', '/ft_sensor/wrench',
                  '/hardware/true_friction', '/joint4/motor_torque_command',
                  '/desired_joint_torques'):
        _log, stamps, _data = reader.raw(topic)
        assert np.array_equal(np.sort(stamps), expected), topic
    # Diagnostics at 10 Hz of simulated time (plus the drives' enable transitions).
    assert 101 <= reader.topics['/diagnostics'].count <= 120
