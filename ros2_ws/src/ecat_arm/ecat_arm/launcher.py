"""The graph launcher behind ``ecat-arm run``: plan a run, start it, supervise it, stop it.

A run is planned from the experiment and the configs (:func:`plan_run`): every node's
parameters are resolved and validated before anything starts, and the wiring a user should not
have to write is derived here — the hardware waits for every other node of the graph, the servos
learn the bus cycle and whether to wait for a desired-torque source, the recorder gets the bag
directory, the experiment, every node's resolved parameters and the git revision.

The graph then runs **composed** (one child process, every node on one
:class:`~ecat_arm.lean_executor.LeanExecutor`; the recorder's writer thread does the writing)
or with **one process per node**. The launcher
supervises the children: the run ends when the hardware finishes its duration (exit 0) or on
Ctrl-C; when the hardware or the recorder dies, everything is stopped and the run fails (exit
1, naming the node); when a servo, impedance or reference node dies the arm is kept safe by the
drives' watchdogs, recording goes on, and the run is reported failed at the end. Children get
SIGKILL from the kernel if the launcher itself dies, so no process outlives a run.
"""
from __future__ import annotations

import ctypes
import datetime
import os
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from ecat_arm import graph
from ecat_arm.environment import apply_defaults
from ecat_arm_core.config import ConfigError, Experiment, dump_parameters, load_experiment, resolve
from ecat_arm_core.parameters import Value

STOP_TIMEOUT = 15.0
_PR_SET_PDEATHSIG = 1


def git_revision() -> str:
    here = Path(__file__).resolve().parent
    try:
        out = subprocess.run(['git', 'rev-parse', 'HEAD'], cwd=here, capture_output=True,
                             text=True, timeout=5)
        rev = out.stdout.strip()
        if out.returncode != 0 or not rev:
            return 'unknown'
        dirty = subprocess.run(['git', 'status', '--porcelain', '--untracked-files=no'],
                               cwd=here, capture_output=True, text=True, timeout=5).stdout.strip()
        return rev + ('-dirty' if dirty else '')
    except (OSError, subprocess.SubprocessError):
        return 'unknown'


@dataclass
class RunPlan:
    experiment: Experiment
    params: dict[str, dict[str, Value]]
    bag_dir: Path | None
    controller: str | None
    notes: list[str] = field(default_factory=list)

    @property
    def nodes(self) -> list[str]:
        return self.experiment.nodes

    def experiment_info(self) -> dict[str, object]:
        """What a report needs to know about the run (stored in the bag)."""
        exp = self.experiment
        hw = self.params['hardware']
        info: dict[str, object] = {'name': exp.name, 'kind': exp.kind, 'duration':
                                   float(hw.get('duration', exp.duration)),  # type: ignore[arg-type]
                                   'seed': hw.get('seed'), 'controller': self.controller,
                                   'environment': hw.get('environment.type'),
                                   'cycle_time': hw.get('cycle_time')}
        if exp.joint:
            info['joint'] = exp.joint
            info['static_friction'] = hw.get(f'{exp.joint}.static_friction')
        info.update(exp.info)
        return info


def plan_run(experiment: str, *, controller: str | None = None, duration: float | None = None,
             seed: int | None = None, sets: Sequence[str] = (), bag: str | None = None,
             realtime: bool = False, bag_root: Path = Path('bags')) -> RunPlan:
    """Resolve and wire every node's parameters; raises ConfigError on bad input."""
    exp = load_experiment(experiment)
    if duration is not None and not duration > 0:
        raise ConfigError('--duration must be positive')
    params = resolve(exp, graph.specs_for, sets=sets, controller=controller, duration=duration,
                     seed=seed)
    hw = params['hardware']
    urdf = str(hw.get('urdf', ''))
    if urdf and not Path(urdf).is_file():
        # Found here, not by the hardware process: nothing starts, no bag is created.
        raise ConfigError(f'hardware.urdf: no such file: {urdf}')
    if realtime:
        hw['mode'] = 'realtime'
    lockstep = hw.get('mode', 'lockstep') == 'lockstep'
    hw['wait_for_nodes'] = [n for n in exp.nodes if n != 'hardware']
    has_source = any(n in exp.nodes for n in ('reference', 'impedance'))
    servos = [n for n in exp.nodes if graph.kind_of(n) == 'servo']
    chosen = sorted({str(params[n]['controller']) for n in servos}) if servos else []
    controller_name = chosen[0] if len(chosen) == 1 else ('mixed' if chosen else None)
    for name in servos:
        params[name]['cycle_time'] = hw['cycle_time']
        params[name]['wait_for_desired'] = lockstep and has_source
    bag_dir = None
    plan = RunPlan(exp, params, None, controller_name)
    if 'recorder' in exp.nodes:
        if bag is None:
            stamp = datetime.datetime.now().strftime('%Y%m%d-%H%M%S')
            suffix = f'_{controller_name}' if controller_name else ''
            bag_dir = bag_root / f'{exp.name}{suffix}_{stamp}'
        else:
            bag_dir = Path(bag)
        if bag_dir.exists() and any(bag_dir.iterdir()):
            raise ConfigError(f'--bag {bag_dir}: exists and is not empty')
        plan.bag_dir = bag_dir
        rec = params['recorder']
        rec['bag_dir'] = str(bag_dir)
        rec['experiment'] = yaml.safe_dump(plan.experiment_info(), sort_keys=True)
        rec['git_revision'] = git_revision()
        rec['run_parameters'] = dump_parameters(
            {n: {k: v for k, v in p.items() if k != 'run_parameters'} for n, p in params.items()})
    return plan


# -- child processes ------------------------------------------------------------------------
def _die_with_parent() -> None:
    """In the child, before exec: SIGKILL when the launcher dies (no orphans)."""
    try:
        ctypes.CDLL('libc.so.6', use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGKILL)
    except OSError:
        pass


def _spawn(cmd: list[str], env: Mapping[str, str]) -> subprocess.Popen:
    return subprocess.Popen(cmd, env=env, start_new_session=True, preexec_fn=_die_with_parent)


def _node_command(node: str, params_file: Path) -> list[str]:
    module = graph.KINDS[graph.kind_of(node) or ''].module
    sim_time = [] if node == 'hardware' else ['-p', 'use_sim_time:=true']  # it is the clock
    return [sys.executable, '-c', f'import sys; from {module} import main; sys.exit(main())',
            '--ros-args', '-r', f'__node:={node}', *sim_time, '--params-file', str(params_file)]


def run_domain_id() -> int:
    """A domain for a run, from the launcher's pid: 100..199 (clear of the default 0 and of
    the ids tests use, 20..99; Fast DDS accepts up to 232)."""
    return 100 + os.getpid() % 100


class Supervisor:
    """Starts the graph's processes and decides, from who exits how, how the run ends."""

    def __init__(self, plan: RunPlan, *, processes: bool, env: dict[str, str] | None = None,
                 log=print) -> None:
        self.plan = plan
        self.processes = processes
        self.log = log
        self.env = apply_defaults(dict(os.environ if env is None else env))  # type: ignore[arg-type]
        if not self.env.get('ROS_DOMAIN_ID'):
            # Two runs on one machine must not hear each other (a servo of one run would
            # answer the other's hardware): each run gets a domain of its own unless the user
            # chose one, e.g. to watch the graph with their own tools.
            self.env['ROS_DOMAIN_ID'] = str(run_domain_id())
            self.log(f'ecat-arm run: graph on ROS_DOMAIN_ID={self.env["ROS_DOMAIN_ID"]} '
                     '(export ROS_DOMAIN_ID to choose one)')
        self.children: dict[str, subprocess.Popen] = {}
        self.failed: list[str] = []
        self._tmp = tempfile.TemporaryDirectory(prefix='ecat_arm_run_')
        self.params_file = Path(self._tmp.name) / 'parameters.yaml'
        if processes:
            # Across processes the other nodes match each other (and the recorder) later
            # than they match the hardware: settle longer before cycle 0, lose nothing.
            plan.params['hardware']['startup_settle'] = max(
                3.0, float(plan.params['hardware'].get('startup_settle', 0.5)))
        self.params_file.write_text(dump_parameters(plan.params))

    def start(self) -> None:
        if self.processes:
            # Everything else first, the hardware last: it waits for the others anyway.
            order = [n for n in self.plan.nodes if n != 'hardware'] + ['hardware']
            for node in order:
                self.children[node] = _spawn(_node_command(node, self.params_file), self.env)
        else:
            cmd = [sys.executable, '-m', 'ecat_arm.composition', str(self.params_file),
                   *self.plan.nodes]
            self.children['composed graph'] = _spawn(cmd, self.env)

    def wait(self) -> int:
        """Supervise until the run ends; returns the exit code (0, or 1 when it failed)."""
        main = 'hardware' if self.processes else 'composed graph'
        try:
            while True:
                for name, child in list(self.children.items()):
                    rc = child.poll()
                    if rc is None or name in self.failed:
                        continue
                    if name == main:
                        if rc != 0:
                            self.log(f'ecat-arm run: {name} exited with code {rc}: the run failed')
                            self.failed.append(name)
                        self.stop()
                        return 1 if self.failed else 0
                    self.failed.append(name)
                    if name == 'recorder':
                        self.log(f'ecat-arm run: recorder died (exit code {rc}): stopping')
                        self.stop()
                        return 1
                    self.log(f'ecat-arm run: node {name} died (exit code {rc}); the drives it '
                             'commanded stop on their watchdog, the run goes on')
                time.sleep(0.05)
        except KeyboardInterrupt:
            self.log('ecat-arm run: stopping (Ctrl-C)')
            self.stop()
            return 1 if self.failed else 0

    def stop(self) -> None:
        """SIGINT to every node, the recorder last so it records until the end; SIGKILL
        whatever has not exited within STOP_TIMEOUT."""
        recorder = self.children.get('recorder')
        others = [c for n, c in self.children.items() if n != 'recorder']
        for group in (others, [recorder] if recorder is not None else []):
            for child in group:
                if child.poll() is None:
                    try:
                        os.killpg(child.pid, signal.SIGINT)
                    except ProcessLookupError:
                        pass
            deadline = time.monotonic() + STOP_TIMEOUT
            for child in group:
                try:
                    child.wait(timeout=max(0.0, deadline - time.monotonic()))
                except subprocess.TimeoutExpired:
                    self.log(f'ecat-arm run: pid {child.pid} did not stop: killing it')
                    try:
                        os.killpg(child.pid, signal.SIGKILL)
                    except ProcessLookupError:
                        pass
                    child.wait()
        self._tmp.cleanup()
