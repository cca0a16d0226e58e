"""One start-up plan: `ecat-arm run --processes` and launch/ecat_arm.launch.py start the same
nodes, in the same order, with the same parameters (use_sim_time, the hardware's settle). The
launch file runs here against stand-ins of the `launch` packages, which pip does not install."""
from __future__ import annotations

import runpy
import subprocess
import sys
import types
from pathlib import Path

import pytest

from ecat_arm.runtime import graph, launcher
from ecat_arm_core.config import load_param_file

LAUNCH_FILE = Path(launcher.__file__).resolve().parents[2] / 'launch' / 'ecat_arm.launch.py'


def test_every_node_but_the_hardware_first_on_sim_time_the_hardware_settling(tmp_path) -> None:
    plan = launcher.plan_run('torque_step_rigid', duration=0.5, bag=str(tmp_path / 'bag'))
    assert plan.params['hardware']['startup_settle'] < launcher.PROCESSES_SETTLE
    starts = launcher.startup_plan(plan)
    assert [s.name for s in starts] == [n for n in plan.nodes if n != 'hardware'] + ['hardware']
    for s in starts:
        assert s.kind == graph.KINDS[graph.kind_of(s.name) or '']
        changed = {k: v for k, v in s.parameters.items() if plan.params[s.name].get(k) != v}
        if s.name == 'hardware':
            assert changed == {'startup_settle': launcher.PROCESSES_SETTLE}
        else:
            assert changed == {'use_sim_time': True}
    assert 'use_sim_time' not in plan.params['joint4_torque_servo']  # the plan is left alone
    assert load_param_file_text(launcher.parameter_file(starts), tmp_path) == {
        s.name: s.parameters for s in starts}


def load_param_file_text(text: str, tmp_path: Path) -> dict:
    path = tmp_path / 'p.yaml'
    path.write_text(text)
    return load_param_file(path)


def test_processes_run_starts_the_plan(tmp_path, monkeypatch) -> None:
    started: list[list[str]] = []

    def spawn(cmd, env, output):  # record instead of starting the node
        started.append(cmd)
        return subprocess.Popen(['true'])

    monkeypatch.setattr(launcher, '_spawn', spawn)
    plan = launcher.plan_run('torque_step_rigid', duration=0.5, bag=str(tmp_path / 'bag'))
    supervisor = launcher.Supervisor(plan, processes=True, log=lambda line: None)
    expected = launcher.parameter_file(launcher.startup_plan(plan))
    assert supervisor.params_file.read_text() == expected
    supervisor.start()
    supervisor.stop()
    assert [cmd[cmd.index('-r') + 1] for cmd in started] == [
        f'__node:={s.name}' for s in launcher.startup_plan(plan)]
    assert {cmd[cmd.index('--params-file') + 1] for cmd in started} == {
        str(supervisor.params_file)}
    assert not list(tmp_path.iterdir())  # no bag was made, and the empty log is not kept


class _Stand:
    """A stand-in for a launch action: keeps what it was made with."""

    def __init__(self, *args, **kwargs) -> None:
        self.args, self.kwargs = args, kwargs


@pytest.fixture
def launch_stand_ins(monkeypatch) -> None:
    class LaunchConfiguration(_Stand):
        def perform(self, context):
            return context[self.args[0]]

    modules = {'launch': {'LaunchDescription': _Stand},
               'launch.actions': {'DeclareLaunchArgument': _Stand, 'OpaqueFunction': _Stand},
               'launch.substitutions': {'LaunchConfiguration': LaunchConfiguration},
               'launch_ros': {}, 'launch_ros.actions': {'Node': _Stand}}
    for name, attributes in modules.items():
        module = types.ModuleType(name)
        module.__dict__.update(attributes)
        monkeypatch.setitem(sys.modules, name, module)


def test_launch_file_starts_the_same_plan(launch_stand_ins, monkeypatch, tmp_path) -> None:
    planned = []
    plan_for_real = launcher.plan_run

    def plan_run(*args, **kwargs):
        planned.append(plan_for_real(*args, bag=str(tmp_path / 'bag'), **kwargs))
        return planned[-1]

    monkeypatch.setattr(launcher, 'plan_run', plan_run)  # the launch file imports it from there
    description = runpy.run_path(str(LAUNCH_FILE))['generate_launch_description']()
    graph_action = [a for a in description.args[0] if 'function' in a.kwargs][0]
    nodes = graph_action.kwargs['function']({'experiment': 'torque_step_elastic',
                                             'controller': 'dlr'})
    starts = launcher.startup_plan(planned[0])
    assert planned[0].controller == 'dlr'
    assert [(n.kwargs['name'], n.kwargs['executable']) for n in nodes] == [
        (s.name, s.kind.executable) for s in starts]
    files = {p for n in nodes for p in n.kwargs['parameters']}
    assert len(files) == 1 and all(n.kwargs['parameters'] == [*files] for n in nodes)
    path = Path(files.pop())
    try:
        assert path.read_text() == launcher.parameter_file(starts)
    finally:
        path.unlink()
