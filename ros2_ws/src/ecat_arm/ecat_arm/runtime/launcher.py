"""The graph launcher behind ``ecat-arm run``: plan a run, start it, supervise it, stop it.

A run is planned from the experiment and the configs (:func:`plan_run`): every node's
parameters are resolved and validated before anything starts, and the wiring a user should not
have to write is derived here — the hardware waits for every other node of the graph, the servos
learn the bus cycle and whether to wait for a desired-torque source, the recorder gets the bag
directory, the experiment, every node's resolved parameters and the git revision.

The graph then runs **composed** (one child process, every node on one
:class:`~ecat_arm.runtime.lean_executor.LeanExecutor`; the recorder's writer process does
the writing) or with **one process per node**. The launcher
supervises the children: the run ends when the hardware finishes its duration (exit 0) or on
Ctrl-C; when the hardware or the recorder dies, everything is stopped and the run fails (exit
1, naming the node); when a servo, impedance or reference node dies the arm is kept safe by the
drives' watchdogs, recording goes on, and the run is reported failed at the end. Children get
SIGKILL from the kernel if the launcher itself dies, so no process outlives a run.

One process per node starts the nodes of :func:`startup_plan`, which the launch file
(``launch/ecat_arm.launch.py``) starts too. What the nodes print goes to ``log.txt`` in the
bag directory (:class:`NodeLog`): warnings and errors are echoed as they come (everything with
``verbose``), and a failed run shows the log's last lines. A ``progress`` callback gets the
simulated time five times a second, read from a file one node process rewrites
(:func:`ecat_arm.runtime.node_runtime.report_progress`).
"""
from __future__ import annotations

import ctypes
import datetime
import os
import re
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import FrameType
from typing import Any

import yaml

from ecat_arm.runtime import graph
from ecat_arm.runtime.environment import PROGRESS_FILE, PROGRESS_PERIOD, apply_defaults
from ecat_arm_core.config import ConfigError, Experiment, dump_parameters, load_experiment, resolve
from ecat_arm_core.hardware import robot_description
from ecat_arm_core.parameters import Value

STOP_TIMEOUT = 15.0
LOG_NAME = 'log.txt'
PROCESSES_SETTLE = 3.0  # s before cycle 0 at least, one process per node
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
                                   float(hw.get('duration', exp.duration)),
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
             realtime: bool = False, bag_root: Path = Path('bags'),
             foxglove: tuple[str, int] | None = None) -> RunPlan:
    """Resolve and wire every node's parameters; raises ConfigError on bad input.
    ``foxglove``: (host, port) of a live view, the ``foxglove`` node added to the graph."""
    exp = load_experiment(experiment)
    if foxglove is not None and 'foxglove' not in exp.nodes:
        exp.nodes = [*exp.nodes, 'foxglove']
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
    # The live view needs no cycle: the hardware does not wait for it. Nodes outside the
    # graph that must get cycle 0 (an external controller) are the user's to add.
    waited = [n for n in exp.nodes if n not in ('hardware', 'foxglove')]
    hw['wait_for_nodes'] = waited + [str(n) for n in hw.get('wait_for_nodes') or []
                                     if n and n not in waited]
    if 'foxglove' in exp.nodes:
        live = params['foxglove']
        if foxglove is not None:
            live['host'], live['port'] = foxglove
        if not live['robot_description']:
            try:
                live['robot_description'], joints = robot_description(hw)
            except ValueError as exc:
                raise ConfigError(str(exc)) from None
            live['urdf_joints'] = list(joints)
        if not live['nodes']:
            live['nodes'] = [n for n in exp.nodes if n != 'foxglove']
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


# -- the start-up plan ----------------------------------------------------------------------
@dataclass(frozen=True)
class NodeStart:
    """One node process of a run: its name, kind and every parameter it starts with."""

    name: str
    kind: graph.NodeKind
    parameters: dict[str, Value]


def startup_plan(plan: RunPlan) -> list[NodeStart]:
    """The graph as one process per node, in start order: what ``--processes`` and the launch
    file both start.

    Every other node first, on simulated time; the hardware last (it waits for the others and is
    the clock), settling at least PROCESSES_SETTLE s once they are matched: across processes the
    nodes match each other and the recorder later than they match the hardware."""
    starts = []
    for name in sorted(plan.nodes, key=lambda n: n == 'hardware'):
        params = dict(plan.params[name])
        if name == 'hardware':
            params['startup_settle'] = max(PROCESSES_SETTLE,
                                           float(params.get('startup_settle', 0.5)))
        else:
            params['use_sim_time'] = True
        starts.append(NodeStart(name, graph.KINDS[graph.kind_of(name) or ''], params))
    return starts


def parameter_file(starts: Sequence[NodeStart]) -> str:
    """The ROS parameter file of a start-up plan (every node's parameters, keyed by name)."""
    return dump_parameters({s.name: s.parameters for s in starts})


# -- child processes ------------------------------------------------------------------------
def die_with_parent() -> None:
    """In a child, before exec: SIGKILL when its parent dies (no orphans)."""
    try:
        ctypes.CDLL('libc.so.6', use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGKILL)
    except OSError:
        pass


def _child_setup() -> None:
    """In the child, before exec: SIGKILL when the launcher dies (no orphans); SIGINT blocked
    (the mask survives exec) until the node's stop handler is installed and unblocks it
    (:class:`~ecat_arm.runtime.node_runtime.StopRequest`), so a stop sent while the child is
    still starting is a stop request once it can take one, not a KeyboardInterrupt in the
    middle of an import."""
    signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    die_with_parent()


def _spawn(cmd: list[str], env: Mapping[str, str], output: int | None) -> subprocess.Popen:
    """Start a child in a session of its own; ``output`` (a file descriptor) takes its stdout
    and stderr, None leaves them on the launcher's."""
    return subprocess.Popen(cmd, env=env, stdout=output, stderr=output, start_new_session=True,
                            preexec_fn=_child_setup)


def _node_command(start: NodeStart, params_file: Path) -> list[str]:
    return [sys.executable, '-c', f'import sys; from {start.kind.module} import main; '
            'sys.exit(main())', '--ros-args', '-r', f'__node:={start.name}',
            '--params-file', str(params_file)]


def run_domain_id() -> int:
    """A domain for a run, from the launcher's pid: 100..199 (clear of the default 0 and of
    the ids tests use, 20..99; Fast DDS accepts up to 232)."""
    return 100 + os.getpid() % 100


# rcutils' console format, '[SEVERITY] [time] [node]: message', and run_node's 'error: ...'.
_ALARM = re.compile(rb'^(\[(WARN|ERROR|FATAL)\]|error:)')
TAIL_LINES = 20


class NodeLog:
    """What the nodes of a run print: one file, ``log.txt`` in the bag directory.

    The bag writer refuses a directory that is not empty, so the log starts beside it (a hidden
    ``.<bag>.log.txt``, same file system) and is moved in once the bag file exists; the children
    keep writing to the same file. :meth:`poll` echoes each new line that is a warning or an
    error (every line when ``verbose``) through ``echo``, and keeps the last lines it did not
    echo, which :meth:`close` shows when the run failed."""

    def __init__(self, bag_dir: Path, echo: Callable[[str], None], verbose: bool) -> None:
        self.bag_dir = bag_dir
        self.path = bag_dir / LOG_NAME
        bag_dir.parent.mkdir(parents=True, exist_ok=True)
        self._staged: Path | None = bag_dir.parent / f'.{bag_dir.name}.{LOG_NAME}'
        self._staged.unlink(missing_ok=True)  # left by a launcher that was killed
        self._writer = self._staged.open('ab')  # O_APPEND: the children's lines do not collide
        self._reader = self._staged.open('rb')
        self._echo = echo
        self._verbose = verbose
        self._partial = b''
        self.unshown: deque[str] = deque(maxlen=TAIL_LINES)

    @property
    def fd(self) -> int:
        """The file descriptor children write to (stdout and stderr)."""
        return self._writer.fileno()

    def poll(self) -> None:
        data = self._partial + self._reader.read()
        *lines, self._partial = data.split(b'\n')
        for raw in lines:
            line = raw.decode(errors='replace').rstrip()
            if not line:
                continue
            if self._verbose or _ALARM.match(raw):
                self._echo(line)
            else:
                self.unshown.append(line)
        if self._staged is not None and any(self.bag_dir.glob('*.mcap')):
            self._move_in()

    def _move_in(self) -> None:
        assert self._staged is not None
        os.replace(self._staged, self.path)
        self._staged = None

    def close(self, failed: bool) -> None:
        """Read the rest, put the log in the bag directory (an empty log of a run that made no
        bag is not kept) and, when the run failed, show the lines not shown yet. Once."""
        if self._writer.closed:
            return
        self._partial += b'\n'
        self.poll()
        self._writer.close()
        self._reader.close()
        if self._staged is not None:
            if self.bag_dir.exists() or self._staged.stat().st_size:
                self.bag_dir.mkdir(parents=True, exist_ok=True)
                self._move_in()
            else:
                self._staged.unlink()
        if failed and self.path.exists():
            if self.unshown:
                self._echo(f'ecat-arm run: the last lines of {self.path}:')
                for line in self.unshown:
                    self._echo(f'  {line}')
            else:
                self._echo(f'ecat-arm run: node logs in {self.path}')


class Supervisor:
    """Starts the graph's processes and decides, from who exits how, how the run ends.

    ``log`` prints the launcher's lines and the node lines it echoes; ``verbose`` echoes every
    node line; ``progress(t)`` is called with the simulated time (s) as the run goes."""

    def __init__(self, plan: RunPlan, *, processes: bool, env: dict[str, str] | None = None,
                 log: Callable[[str], None] = print, verbose: bool = False,
                 progress: Callable[[float], None] | None = None) -> None:
        self.plan = plan
        self.processes = processes
        self.log = log
        self.progress = progress
        self.env: dict[str, str] = dict(os.environ if env is None else env)
        apply_defaults(self.env)
        self.env.pop(PROGRESS_FILE, None)  # set for one child only, below
        self.env.setdefault('PYTHONUNBUFFERED', '1')  # node lines reach the log as printed
        # Two runs on one machine must not hear each other (a servo of one run would answer
        # the other's hardware): each run gets a domain of its own unless the user chose one,
        # e.g. to watch the graph with their own tools.
        self.domain_chosen = not self.env.get('ROS_DOMAIN_ID')
        if self.domain_chosen:
            self.env['ROS_DOMAIN_ID'] = str(run_domain_id())
        self.children: dict[str, subprocess.Popen] = {}
        self.failed: list[str] = []
        self._tmp = tempfile.TemporaryDirectory(prefix='ecat_arm_run_')
        self.params_file = Path(self._tmp.name) / 'parameters.yaml'
        self._progress_file = Path(self._tmp.name) / 'progress'
        self._progress_read = 0.0
        self._starts = startup_plan(plan) if processes else []
        self.params_file.write_text(parameter_file(self._starts) if processes
                                    else dump_parameters(plan.params))
        self.verbose = verbose
        self.node_log: NodeLog | None = None
        # The caller's SIGINT handler while start() holds a Ctrl-C (None: not holding).
        self._sigint_handler: Callable[[int, FrameType | None], Any] | int | None = None
        self._sigint_held = False

    def start(self) -> None:
        """Start the graph's processes. From here until :meth:`wait` supervises them, a
        Ctrl-C is held, not raised (it would leave a graph half started and unsupervised):
        wait() then hands it on, which stops the graph. A second one is raised at once."""
        self._hold_sigint()
        try:
            self._start_children()
        except BaseException:
            self._sigint_held = False  # the error is raised anyway
            self._release_sigint()
            raise

    def _start_children(self) -> None:
        if self.plan.bag_dir is not None:
            self.node_log = NodeLog(self.plan.bag_dir, self.log, self.verbose)
        output = None if self.node_log is None else self.node_log.fd
        if self.processes:
            # The progress file from a node on /clock: the recorder's process when there is one.
            on_clock = [s.name for s in self._starts if s.name != 'hardware']
            reporter = 'recorder' if 'recorder' in on_clock else next(iter(on_clock), None)
            for start in self._starts:
                env = self._child_env(start.name == reporter)
                self.children[start.name] = _spawn(_node_command(start, self.params_file), env,
                                                   output)
        else:
            cmd = [sys.executable, '-m', 'ecat_arm.runtime.composition', str(self.params_file),
                   *self.plan.nodes]
            self.children['composed graph'] = _spawn(cmd, self._child_env(True), output)

    def _child_env(self, reports_progress: bool) -> dict[str, str]:
        if not (reports_progress and self.progress is not None):
            return self.env
        return {**self.env, PROGRESS_FILE: str(self._progress_file)}

    def wait(self) -> int:
        """Supervise until the run ends; returns the exit code (0, or 1 when it failed)."""
        try:
            self._release_sigint()
            return self._supervise()
        except KeyboardInterrupt:
            self.log('ecat-arm run: stopping (Ctrl-C)')
            self.stop()
            return 1 if self.failed else 0

    def _hold_sigint(self) -> None:
        if threading.current_thread() is not threading.main_thread():
            return  # signals reach the main thread only

        def hold(_signum: int, _frame: object) -> None:
            if self._sigint_held:
                raise KeyboardInterrupt
            self._sigint_held = True

        self._sigint_handler = signal.signal(signal.SIGINT, hold)

    def _release_sigint(self) -> None:
        """Put the caller's SIGINT handler back and give it the Ctrl-C held, if one came."""
        if self._sigint_handler is None:
            return
        handler, self._sigint_handler = self._sigint_handler, None
        signal.signal(signal.SIGINT, handler)
        if self._sigint_held:
            self._sigint_held = False
            signal.raise_signal(signal.SIGINT)

    def _supervise(self) -> int:
        main = 'hardware' if self.processes else 'composed graph'
        while True:
            self._watch()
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

    def _watch(self) -> None:
        """Echo what the nodes printed; pass on the simulated time when it was rewritten."""
        if self.node_log is not None:
            self.node_log.poll()
        now = time.monotonic()
        if self.progress is None or now - self._progress_read < PROGRESS_PERIOD:
            return
        self._progress_read = now
        try:
            t_ns = int(self._progress_file.read_text())
        except (OSError, ValueError):
            return  # not written yet
        self.progress(t_ns * 1e-9)

    def stop(self) -> None:
        """SIGINT to every node, the recorder last so it records until the end; SIGKILL
        whatever has not exited within STOP_TIMEOUT. A node that then ended with a code other
        than 0 (killed, or its bag not finalised) failed the run. Then the node log is closed
        (its last lines shown if a node failed)."""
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
        for name, child in self.children.items():  # a clean stop is exit code 0 (bag complete)
            if child.returncode != 0 and name not in self.failed:
                self.log(f'ecat-arm run: {name} ended with exit code {child.returncode}')
                self.failed.append(name)
        if self.node_log is not None:
            self.node_log.close(failed=bool(self.failed))
        self._tmp.cleanup()
        self._release_sigint()  # stopped without wait(): a Ctrl-C held goes on now
