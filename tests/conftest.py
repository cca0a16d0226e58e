"""Shared fixtures. Tests that start ROS nodes get a domain of their own and localhost discovery,
so tests never hear each other, and every process they start is torn down."""
from __future__ import annotations

import itertools
import os
import shutil
import signal
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest
from hypothesis import settings

REPO = Path(__file__).resolve().parents[1]

# A shell without job control starts a background job (`make test &` in a script) with SIGINT
# ignored, and an ignored signal stays ignored across exec: `ecat-arm run` would then never
# see the Ctrl-C the tests send it. The tests act as a terminal does, so they undo that.
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)

# Hypothesis draws the same examples on every run (seeded by each test) and keeps no example
# database, so a failure reproduces and a pass is not luck; HYPOTHESIS_PROFILE=explore draws
# fresh examples for a local search.
settings.register_profile('derandomized', derandomize=True, database=None)
settings.register_profile('explore', derandomize=False)
settings.load_profile(os.environ.get('HYPOTHESIS_PROFILE', 'derandomized'))
_domains = itertools.count(os.getpid() % 80)

# The actuator's compiled loop costs every process that builds a plant ~0.7 s to load, more
# than the short runs of the suite gain from it: the suite runs the pure-Python loop, which
# tests/core/test_actuator_kernel.py shows gives the compiled loop's results bit for bit (and
# runs the compiled one end to end). An exported value wins.
os.environ.setdefault('ECAT_ARM_COMPILED', '0')


def _next_domain() -> int:
    # 20..99: clear of the default domain 0 and of the 100..199 that `ecat-arm run` picks.
    return 20 + next(_domains) % 80


@pytest.fixture
def ros_env() -> dict[str, str]:
    """An environment for child processes: own ROS_DOMAIN_ID, localhost only, Fast DDS."""
    env = dict(os.environ)
    env.update({
        'ROS_DOMAIN_ID': str(_next_domain()),
        'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST',
        'RMW_IMPLEMENTATION': 'rmw_fastrtps_cpp',
        'AMENT_PREFIX_PATH': sys.prefix,
        'PYTHONUNBUFFERED': '1',
    })
    return env


@pytest.fixture
def rclpy_context(ros_env: dict[str, str]) -> Iterator[object]:
    """rclpy initialised in this process on a domain of its own; shut down afterwards."""
    os.environ.update({k: ros_env[k] for k in ('ROS_AUTOMATIC_DISCOVERY_RANGE',
                                                'RMW_IMPLEMENTATION', 'AMENT_PREFIX_PATH')})
    import rclpy
    from rclpy.context import Context

    context = Context()
    rclpy.init(context=context, domain_id=int(ros_env['ROS_DOMAIN_ID']))
    try:
        yield context
    finally:
        rclpy.shutdown(context=context)


@pytest.fixture
def processes() -> Iterator[list[subprocess.Popen]]:
    """Processes a test starts: appended here, killed (with their process groups) at teardown."""
    started: list[subprocess.Popen] = []
    yield started
    killed = False
    for p in started:
        if p.poll() is None:
            killed = True
            try:
                os.killpg(p.pid, 9)
            except (ProcessLookupError, PermissionError):
                p.kill()
        p.wait(timeout=10)
    if killed or any(p.returncode < 0 for p in started):
        # Killed nodes leave Fast DDS shared memory behind, which a later test's node of the
        # same domain and participant id would reuse. Every process of this test is gone now.
        clean_shared_memory()


def clean_shared_memory() -> bool:
    """``fastdds shm clean``: remove the Fast DDS shared-memory ports and segments no live
    process holds (a node killed by a signal leaves its own behind). Only between tests: run
    while a graph runs, it would unlink a dead node's port that the live ones still write to,
    and a node started again in its place would then create a new one they never reach.
    False when the tool is not installed."""
    tool = shutil.which('fastdds', path=os.pathsep.join(
        [str(Path(sys.prefix) / 'bin'), os.environ.get('PATH', '')]))
    if tool is None:
        return False
    return subprocess.run([tool, 'shm', 'clean'], stdout=subprocess.DEVNULL,
                          stderr=subprocess.DEVNULL, timeout=30).returncode == 0


@pytest.fixture(scope='session', autouse=True)
def _no_stale_shared_memory() -> None:
    """Start from Fast DDS shared memory that live processes hold only (an earlier run may
    have left a killed node's behind)."""
    clean_shared_memory()


def descendants(pid: int) -> list[int]:
    """Every live (not zombie) descendant of ``pid``, from /proc."""
    parents: dict[int, int] = {}
    for entry in Path('/proc').iterdir():
        if entry.name.isdigit():
            try:
                fields = (entry / 'stat').read_text().rsplit(')', 1)[1].split()
            except OSError:
                continue
            if fields[0] != 'Z':
                parents[int(entry.name)] = int(fields[1])
    found, frontier = [], [pid]
    while frontier:
        parent = frontier.pop()
        kids = [c for c, pp in parents.items() if pp == parent]
        found += kids
        frontier += kids
    return found


def cmdline(pid: int) -> list[str]:
    """The arguments a process was started with ([] once it is gone)."""
    try:
        return Path(f'/proc/{pid}/cmdline').read_bytes().decode().split('\0')
    except OSError:
        return []



def run_experiment(args: list[str], env: dict[str, str], cwd: Path) -> None:
    """``ecat-arm run ARGS`` in ``cwd``; fails the test with its output's tail unless exit 0."""
    result = subprocess.run([sys.executable, '-m', 'ecat_arm.cli', 'run', *args], env=env,
                            cwd=cwd, capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]


def messages_by_stamp(reader, topic: str) -> list[tuple[int, bytes]]:
    """A bag topic's (header stamp, message bytes), in stamp order."""
    _log, publish, data = reader.raw(topic)
    return sorted(zip(publish.tolist(), data))
