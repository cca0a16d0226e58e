"""A gain changed on a running lock-step graph shows in the next cycles' commands and in the
bag (/parameter_events); a refused one changes nothing."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from ecat_arm.bag.reader import BagReader

pytestmark = [pytest.mark.ros, pytest.mark.slow]
ECAT_ARM = [sys.executable, '-m', 'ecat_arm.cli']


def _commands(bag: Path) -> dict[int, bytes]:
    _log, stamps, data = BagReader(bag).raw('/joint4/motor_torque_command')
    return dict(zip(stamps.tolist(), data))


def test_gain_change_is_applied_next_cycle_and_recorded(ros_env, processes, tmp_path) -> None:
    run = subprocess.Popen([*ECAT_ARM, 'run', 'torque_step_elastic', '--duration', '600',
                            '--bag', 'bags/live'], env=ros_env, cwd=tmp_path,
                           stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                           start_new_session=True)
    processes.append(run)
    param = [*ECAT_ARM, 'param', 'set', 'joint4_torque_servo']
    deadline = time.monotonic() + 90
    while time.monotonic() < deadline:  # wait for the graph, then let it run a little
        if subprocess.run([*ECAT_ARM, 'param', 'get', 'joint4_torque_servo', 'pd_adrc.kp'],
                          env=ros_env, capture_output=True, timeout=60).returncode == 0:
            break
    time.sleep(1.5)
    refused = subprocess.run([*param, 'pd_adrc.kp', '-3'], env=ros_env, capture_output=True,
                             text=True, timeout=60)
    assert refused.returncode == 1 and 'refused' in refused.stdout
    accepted = subprocess.run([*param, 'pd_adrc.kp', '0.002'], env=ros_env, capture_output=True,
                              text=True, timeout=60)
    assert accepted.returncode == 0, accepted.stdout + accepted.stderr
    time.sleep(1.5)
    os.killpg(run.pid, signal.SIGINT)
    run.communicate(timeout=60)
    bag = tmp_path / 'bags' / 'live'
    events = [m for m in BagReader(bag).messages(['/parameter_events'], raw=False)
              if m.data.node == '/joint4_torque_servo' and m.data.changed_parameters]
    assert len(events) == 1  # the refused value never became an event
    change = events[0].data.changed_parameters[0]
    assert change.name == 'pd_adrc.kp' and change.value.double_value == 0.002
    changed_at = events[0].data.stamp.sec * 10**9 + events[0].data.stamp.nanosec
    # The same run without the change: the in-process runner is bit-identical to the graph.
    duration = f'{changed_at * 1e-9 + 1.0:.3f}'
    subprocess.run([*ECAT_ARM, 'run', 'torque_step_elastic', '--duration', duration, '--bag',
                    'bags/reference', '--inprocess'], env=ros_env, cwd=tmp_path, check=True,
                   capture_output=True, timeout=600)
    live, reference = _commands(bag), _commands(tmp_path / 'bags' / 'reference')
    common = sorted(set(live) & set(reference))
    first_difference = next(t for t in common if live[t] != reference[t])
    h = 1_000_000
    # Identical up to the change, different from the next cycles on.
    assert changed_at - 3 * h <= first_difference <= changed_at + 3 * h
