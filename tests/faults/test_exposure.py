"""Exposure: the project's processes discover peers on this machine only, unless the user
exported a wider ROS_AUTOMATIC_DISCOVERY_RANGE; the launcher passes that to every child."""
from __future__ import annotations

import subprocess
import sys

import pytest

from ecat_arm.runtime import launcher
from ecat_arm.runtime.environment import apply_defaults


def test_discovery_defaults_to_localhost_and_fast_dds() -> None:
    env = apply_defaults({'PATH': '/usr/bin'})
    assert env['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'
    assert env['RMW_IMPLEMENTATION'] == 'rmw_fastrtps_cpp'
    assert sys.prefix in env['AMENT_PREFIX_PATH'].split(':')
    assert env['PATH'] == '/usr/bin'


@pytest.mark.parametrize('user_range', ['SUBNET', 'OFF', 'SYSTEM_DEFAULT'])
def test_a_range_the_user_exported_wins(user_range: str) -> None:
    env = apply_defaults({'ROS_AUTOMATIC_DISCOVERY_RANGE': user_range,
                          'AMENT_PREFIX_PATH': '/opt/ros/jazzy'})
    assert env['ROS_AUTOMATIC_DISCOVERY_RANGE'] == user_range
    assert env['AMENT_PREFIX_PATH'].split(':') == ['/opt/ros/jazzy', sys.prefix]


def test_every_child_of_a_run_gets_localhost_discovery(tmp_path, monkeypatch) -> None:
    spawned: dict[str, dict[str, str]] = {}

    def spawn(cmd, env, output):  # record instead of starting the node
        spawned[cmd[cmd.index('-r') + 1].removeprefix('__node:=')] = dict(env)
        return subprocess.Popen(['true'])

    monkeypatch.setattr(launcher, '_spawn', spawn)
    plan = launcher.plan_run('torque_step_rigid', duration=0.1, bag=str(tmp_path / 'bag'))
    supervisor = launcher.Supervisor(plan, processes=True, env={'PATH': '/usr/bin'})
    supervisor.start()
    supervisor.stop()
    assert sorted(spawned) == sorted(plan.nodes)
    assert {env['ROS_AUTOMATIC_DISCOVERY_RANGE'] for env in spawned.values()} == {'LOCALHOST'}
    assert not (tmp_path / 'bag').exists()
