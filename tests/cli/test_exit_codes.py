"""The exit codes of the README, everywhere: 0 success, 1 the run failed (a node died, the graph
did not come up, the bag could not be written), 2 bad input (one line); Ctrl-C is a stop, not a
failure: a command stopped by it ends 0 once it has stopped cleanly, its bag complete
(docs/design.md §9)."""
from __future__ import annotations

import os
import resource
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from conftest import descendants
from ecat_arm.bag.reader import BagReader
from ecat_arm.cli import main as cli_main

pytestmark = [pytest.mark.ros, pytest.mark.slow]
ECAT_ARM = [sys.executable, '-m', 'ecat_arm.cli']
H_NS = 1_000_000  # the experiments' bus cycle
STATE_TOPICS = ('/joint_states', '/motor_states', '/ft_sensor/wrench', '/hardware/true_friction')


class Run:
    """An ``ecat-arm`` process in a session of its own (so a signal to its group is what a
    terminal's Ctrl-C does), its output in files."""

    def __init__(self, args: list[str], env: dict[str, str], cwd: Path,
                 processes: list[subprocess.Popen], preexec: Callable[[], None] | None = None,
                 ) -> None:
        self.out_path, self.err_path = cwd / 'stdout.txt', cwd / 'stderr.txt'
        with self.out_path.open('w') as out, self.err_path.open('w') as err:
            self.proc = subprocess.Popen([*ECAT_ARM, *args], env=env, cwd=cwd, stdout=out,
                                         stderr=err, start_new_session=True,
                                         preexec_fn=preexec)
        processes.append(self.proc)

    def wait_until(self, condition: Callable[[], bool], what: str, timeout: float = 120) -> None:
        deadline = time.monotonic() + timeout
        while not condition():
            if self.proc.poll() is not None:
                pytest.fail(f'ended with {self.proc.returncode} before {what}:\n{self.output()}')
            if time.monotonic() > deadline:
                pytest.fail(f'no {what} within {timeout} s:\n{self.output()}')
            time.sleep(0.05)

    def ctrl_c(self) -> None:
        os.killpg(self.proc.pid, signal.SIGINT)

    def finish(self, timeout: float = 120) -> int:
        try:
            return self.proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            pytest.fail(f'did not end within {timeout} s:\n{self.output()}')

    def output(self) -> str:
        return self.out_path.read_text()[-3000:] + self.err_path.read_text()[-3000:]

    @property
    def stderr(self) -> str:
        return self.err_path.read_text()


def _log_says(bag: Path, text: str) -> Callable[[], bool]:
    """The run's node log (staged beside the bag until the bag file exists) has ``text``."""
    staged = bag.parent / f'.{bag.name}.log.txt'

    def check() -> bool:
        return any(p.exists() and text in p.read_text(errors='replace')
                   for p in (bag / 'log.txt', staged))
    return check


def _recorded(bag: Path, cycles: int) -> Callable[[], bool]:
    """The bag being written already holds ``cycles`` states (read up to its last chunk)."""
    def check() -> bool:
        try:
            info = BagReader(bag).topics.get('/joint_states')
        except Exception:  # not created yet, or read in the middle of a record
            return False
        return info is not None and info.count >= cycles
    return check


def assert_complete_prefix(bag: Path, *, finalised: bool = True) -> int:
    """Each state topic holds cycles 0..count-1, and joint 4's commands 0..m-1: no gap;
    finalised (MCAP summary) unless cut short. Returns n, the cycles every state topic holds.

    A finalised bag holds the same n cycles of every state topic, and each state answered but
    perhaps the last. A bag cut short ends at its last complete chunk, and a chunk may end
    between two messages of one cycle: there the state topics' counts (one publisher, in
    order) differ by one at most, and the commands (another process: the recorder may take
    the state of cycle k+1 before the command answering cycle k) may end a few cycles
    earlier."""
    reader = BagReader(bag)
    assert reader.complete is finalised
    assert (bag / 'metadata.yaml').exists()
    counts = {t: reader.topics[t].count for t in STATE_TOPICS}
    n, most = min(counts.values()), max(counts.values())
    assert most - n <= (0 if finalised else 1), counts
    assert n > 0
    for topic in STATE_TOPICS:
        _log, stamps, _data = reader.raw(topic)
        np.testing.assert_array_equal(np.sort(stamps), np.arange(counts[topic]) * H_NS,
                                      err_msg=topic)
    _log, answered, _data = reader.raw('/joint4/motor_torque_command')
    assert (n - 1 if finalised else 1) <= len(answered) <= most, (len(answered), counts)
    np.testing.assert_array_equal(np.sort(answered), np.arange(len(answered)) * H_NS)
    return n


# -- 1: the run failed ------------------------------------------------------------------------

@pytest.mark.parametrize('mode', [[], ['--processes']], ids=['composed', 'processes'])
def test_a_graph_that_does_not_come_up_exits_1_saying_what_is_missing(
        mode, ros_env, processes, tmp_path) -> None:
    """Joint 4's servo wired to joint 5: the hardware waits for a publisher of joint 4's
    commands that never comes, gives up after startup_timeout and the run fails, once."""
    run = Run(['run', 'torque_step_rigid', '--duration', '0.5', '--bag', 'bags/up', *mode,
               '--set', 'joint4_torque_servo.joint=joint5',
               # long enough for every process to be up on a loaded machine: what is
               # missing then is the joint 4 publisher alone
               '--set', 'hardware.startup_timeout=15.0'], ros_env, tmp_path, processes)
    assert run.finish() == 1, run.output()
    out = run.out_path.read_text()
    missing = 'graph did not come up: /joint4/motor_torque_command: no publisher'
    assert out.count(missing) == 1, out  # said once, not every startup poll
    assert 'the run failed' in out and 'Traceback' not in run.output()
    log = (tmp_path / 'bags' / 'up' / 'log.txt').read_text()
    assert log.count(missing) == 1
    reader = BagReader(tmp_path / 'bags' / 'up')
    assert reader.complete
    assert '/joint_states' not in reader.topics or reader.topics['/joint_states'].count == 0
    assert not descendants(run.proc.pid)


# Bytes a file may grow to before writes fail as on a full disk: a few seconds of the run, and
# room for a whole first chunk (flushed every 0.05 s of wall time: up to ~0.5 MB when the
# lock-step graph runs at several times real time).
ROOM = 4_000_000


def _limited_file_size() -> None:
    """In the run and every process it starts (the bag writer too): files stop at ROOM
    bytes and a write beyond fails (EFBIG) instead of killing the process."""
    resource.setrlimit(resource.RLIMIT_FSIZE, (ROOM, ROOM))
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)


@pytest.mark.parametrize('mode', [[], ['--processes']], ids=['composed', 'processes'])
def test_a_full_disk_under_the_recorder_fails_the_run_with_a_readable_prefix(
        mode, ros_env, processes, tmp_path) -> None:
    """The run would go on for 20 s; the bag fills the disk within its first seconds: it stops
    there with exit code 1 and the recorder's reason, the bag a gap-free prefix."""
    run = Run(['run', 'torque_step_rigid', '--duration', '20', '--bag', 'bags/full', *mode,
               '--set', 'recorder.flush_period=0.05', '--set', 'hardware.lockstep_timeout=30'],
              ros_env, tmp_path, processes, preexec=_limited_file_size)
    assert run.finish(timeout=180) == 1, run.output()
    log = (tmp_path / 'bags' / 'full' / 'log.txt').read_text()
    assert 'File too large' in log, log[-3000:]
    assert 'Traceback' not in run.output() + log
    n = assert_complete_prefix(tmp_path / 'bags' / 'full', finalised=False)
    assert n < 20_000 // 2  # stopped at the full disk, not at the end of the run
    assert not descendants(run.proc.pid)


# -- 2: bad input -----------------------------------------------------------------------------

@pytest.mark.parametrize('args, message', [
    (['report', 'no_such_bag'], 'no_such_bag'),
    (['export', 'no_such_bag'], 'no_such_bag'),
    (['replay', 'no_such_bag'], 'no_such_bag'),
    (['bench', 'table9'], 'table9'),
    (['run', 'torque_step_rigid', '--inprocess', '--realtime'], 'no --realtime'),
    (['perf', '--cycles', '5'], '--cycles'),
    (['sweep', 'torque_step_rigid', '--grid', 'joint4_torque_servo.pd_adrc.w0='], 'grid'),
])
def test_bad_input_is_exit_2_and_one_line_for_every_command(args, message, tmp_path,
                                                             monkeypatch, capsys) -> None:
    monkeypatch.chdir(tmp_path)
    try:
        code = cli_main(args)
    except SystemExit as exc:  # argparse's own refusals
        code = exc.code
    err = capsys.readouterr().err
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], err
    assert not (tmp_path / 'bags').exists() and not (tmp_path / 'reports').exists()


# -- Ctrl-C -----------------------------------------------------------------------------------

@pytest.mark.parametrize('mode', [[], ['--inprocess']], ids=['composed', 'inprocess'])
def test_ctrl_c_of_a_run_is_exit_0_with_its_bag_complete(mode, ros_env, processes,
                                                         tmp_path) -> None:
    bag = tmp_path / 'bags' / 'stop'
    run = Run(['run', 'torque_step_rigid', '--duration', '600', '--bag', str(bag), *mode,
               '--set', 'hardware.lockstep_timeout=30'], ros_env, tmp_path, processes)
    run.wait_until(_recorded(bag, 300), '300 cycles in the bag')
    run.ctrl_c()
    assert run.finish() == 0, run.output()
    assert 'Traceback' not in run.output()
    assert 'stop' in run.output() and 'Ctrl-C' in run.output()
    assert assert_complete_prefix(bag) >= 300
    assert not descendants(run.proc.pid)


@pytest.mark.parametrize('mode', [[], ['--inprocess']], ids=['composed', 'inprocess'])
def test_ctrl_c_of_a_bench_is_exit_0_the_current_bag_complete_and_no_report(
        mode, ros_env, processes, tmp_path) -> None:
    out = tmp_path / 'bench'
    first = out / 'bags' / 'torque_step_rigid_pd_adrc'
    run = Run(['bench', 'table1', '--controllers', 'pd_adrc', '--out', str(out), *mode],
              ros_env, tmp_path, processes)
    run.wait_until(_recorded(first, 300), "300 cycles in the first run's bag")
    run.ctrl_c()
    assert run.finish() == 0, run.output()
    assert 'Traceback' not in run.output()
    assert run.stderr.strip().splitlines()[-1] == 'ecat-arm bench: stopped (Ctrl-C)'
    assert assert_complete_prefix(first) >= 300
    assert not (out / 'bags' / 'torque_step_elastic_pd_adrc').exists()  # nothing after it
    assert not (out / 'report.md').exists()  # all or nothing: no report of half a bench
    assert not descendants(run.proc.pid)


# A Ctrl-C at a chosen moment of start-up, without timing luck: a sitecustomize (imported by
# every Python process before its main code) sends the process a SIGINT from code run by
# exec(), as dataclasses and namedtuples make their methods at import, at the point that
# ECAT_ARM_TEST_CTRL_C names: 'import:MODULE' as MODULE is about to be imported, 'spawn:TEXT'
# as soon as a child whose command line holds TEXT has been started, 'register:MODULE' while
# a class of MODULE is registered with an ABC (Cython's memoryview code does so at import,
# in a bare try/except). Only in the ecat-arm process: the variable is out of the
# environment before any child could inherit it.
_CTRL_C_AT = '''
import abc, os, signal, subprocess, sys

kind, _, name = os.environ.pop('ECAT_ARM_TEST_CTRL_C', '').partition(':')


def ctrl_c():
    exec('os.kill(os.getpid(), signal.SIGINT)\\nfor _ in range(9): pass')


class Finder:
    def find_spec(self, fullname, path=None, target=None):
        if fullname == name:
            sys.meta_path.remove(self)
            ctrl_c()
        return None


popen_init = subprocess.Popen.__init__


def init(self, args, *rest, **kwargs):
    popen_init(self, args, *rest, **kwargs)
    if any(name in str(arg) for arg in args):
        subprocess.Popen.__init__ = popen_init
        ctrl_c()


def register(cls, subclass):
    if getattr(subclass, '__module__', None) == name:
        abc.ABCMeta.register = abc_register
        ctrl_c()
    return abc_register(cls, subclass)


abc_register = abc.ABCMeta.register
if kind == 'import':
    sys.meta_path.insert(0, Finder())
elif kind == 'spawn':
    subprocess.Popen.__init__ = init
elif kind == 'register':
    abc.ABCMeta.register = register
'''


@pytest.mark.parametrize(('mode', 'at', 'said', 'begun'), [
    (['--inprocess'], 'import:argparse', 'ecat-arm: stopped (Ctrl-C)', False),
    (['--inprocess'], 'import:ecat_arm.commands.run', 'ecat-arm: stopped (Ctrl-C)', False),
    (['--inprocess'], 'register:numpy.random._generator', 'ecat-arm run: stopped (Ctrl-C)',
     True),
    (['--inprocess'], 'spawn:ecat_arm.bag.writer_process', 'ecat-arm run: stopped (Ctrl-C)',
     True),
    ([], 'spawn:ecat_arm.runtime.composition', 'ecat-arm run: stopping (Ctrl-C)', None),
    (['--processes'], 'spawn:ecat_arm.nodes.', 'ecat-arm run: stopping (Ctrl-C)', None),
], ids=['cli-imports', 'command-imports', 'plant-imports', 'bag-writer-starting',
        'composed-graph-starting', 'first-node-starting'])
def test_ctrl_c_at_any_moment_of_start_up_is_a_clean_stop(mode, at, said, begun, ros_env,
                                                           processes, tmp_path) -> None:
    """Before the command runs (the CLI's own imports, the command's), while the in-process
    run sets up (its plant's imports, which would swallow the KeyboardInterrupt, its bag
    writer starting) or the graph's processes are starting: exit 0 and the one line saying
    it stopped, never a traceback, nothing left running, and a bag begun is complete with the
    run's topics (``begun``: whether one must be, or None: either)."""
    inject = tmp_path / 'inject'
    inject.mkdir()
    (inject / 'sitecustomize.py').write_text(_CTRL_C_AT)
    path = os.pathsep.join(p for p in (str(inject), ros_env.get('PYTHONPATH')) if p)
    env = {**ros_env, 'ECAT_ARM_TEST_CTRL_C': at, 'PYTHONPATH': path}
    bags = tmp_path / 'bags'
    bag = bags / 'stop'
    run = Run(['run', 'torque_step_rigid', '--duration', '600', '--bag', str(bag), *mode], env,
              tmp_path, processes)
    assert run.finish(timeout=60) == 0, run.output()
    out = run.out_path.read_text()
    assert 'Traceback' not in run.output() and 'exit code' not in out, run.output()
    if said.endswith('stopped (Ctrl-C)'):  # the command unwound to main, which says so
        assert run.stderr.splitlines() == [said], run.output()
    else:  # the graph's supervisor stopped every process it had started, each by itself
        assert said in out.splitlines(), run.output()
    assert not descendants(run.proc.pid)
    if begun is not None:
        assert bag.exists() is begun, run.output()
    if bag.exists():
        reader = BagReader(bag)
        assert reader.complete and '/joint_states' in reader.topics, run.output()
    assert not bags.exists() or not list(bags.glob('.*'))  # no staged node log left behind
