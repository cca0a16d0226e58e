"""``ecat-arm sweep`` and ``ecat-arm robustness`` on Ray.

- A 20-point sweep on a two-node cluster (a head and one worker node, started by the test on
  127.0.0.1, in a network namespace of its own that has only loopback) gives the rows of the
  same sweep on the local instance, exactly; with its worker node killed mid-sweep it still
  does, every point once.
- A sweep stopped with Ctrl-C keeps the points it finished; run again into the same directory
  it runs only the others.
- A robustness study reports its yield and its worst sample, and the command it prints for
  that sample makes the same run again.
- Bad ``--vary`` input: one line, exit 2, nothing written.
"""
from __future__ import annotations

import csv
import json
import os
import re
import signal
import subprocess
import sys
import time
import uuid
from pathlib import Path

import pytest

from conftest import REPO, descendants

pytestmark = pytest.mark.slow
ECAT_ARM = [sys.executable, '-m', 'ecat_arm.cli']
WC, KP = 'joint4_torque_servo.pd_adrc.wc', 'joint4_torque_servo.pd_adrc.kp'
#: 5 x 4 = 20 points of a short torque step.
SWEEP = ['sweep', 'torque_step_rigid', '--grid', f'{WC}=15,20,25,30,35', '--grid',
         f'{KP}=0.012,0.014,0.016,0.018', '--duration', '1.2']


def _rows(out: Path) -> dict[str, dict[str, str]]:
    """results.csv by key, without the wall time (the only column a machine changes)."""
    with (out / 'results.csv').open(newline='') as f:
        rows = list(csv.DictReader(f))
    keyed = {r['key']: {k: v for k, v in r.items() if k != 'wall_s'} for r in rows}
    assert len(keyed) == len(rows), 'a point was written twice'
    return keyed


@pytest.fixture(scope='module')
def local_sweep(tmp_path_factory) -> dict[str, dict[str, str]]:
    out = tmp_path_factory.mktemp('local') / 'sweep'
    run = subprocess.run([*ECAT_ARM, *SWEEP, '--out', str(out), '--jobs', '2'],
                         capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stderr[-3000:]
    rows = _rows(out)
    assert len(rows) == 20 and not any(r['error'] for r in rows.values())
    assert len({r['step.ess_nm'] for r in rows.values()}) > 10  # the gains change the runs
    return rows


@pytest.fixture
def loopback_namespace():
    """A network namespace with only loopback up; removed afterwards whatever happens."""
    name = f'ecat_ray_{uuid.uuid4().hex[:8]}'
    subprocess.run(['ip', 'netns', 'add', name], check=True)
    try:
        subprocess.run(['ip', 'netns', 'exec', name, 'ip', 'link', 'set', 'lo', 'up'],
                       check=True)
        yield name
    finally:
        subprocess.run(['ip', 'netns', 'delete', name], check=False)


def test_a_two_node_cluster_gives_the_local_rows_even_when_its_worker_dies(
        local_sweep, loopback_namespace, tmp_path) -> None:
    run = subprocess.run(
        ['ip', 'netns', 'exec', loopback_namespace, sys.executable,
         str(REPO / 'tests' / 'cli' / 'ray_cluster_sweep.py'), str(tmp_path),
         *ECAT_ARM, *SWEEP], capture_output=True, text=True, timeout=900)
    assert run.returncode == 0, run.stderr[-3000:]
    report = json.loads(run.stdout.strip().splitlines()[-1])
    for name in ('whole', 'killed'):
        assert report[name]['code'] == 0, report[name]['stderr']
        assert _rows(tmp_path / name) == local_sweep, name
    assert 4 <= report['rows_when_killed'] < 20


def test_ctrl_c_keeps_the_finished_points_and_a_rerun_runs_only_the_rest(
        local_sweep, tmp_path) -> None:
    out = tmp_path / 'sweep'
    results = out / 'results.csv'
    run = subprocess.Popen([*ECAT_ARM, *SWEEP, '--out', str(out), '--jobs', '2'],
                           stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        deadline = time.monotonic() + 300
        while run.poll() is None and (not results.exists()
                                      or len(results.read_text().splitlines()) < 4):
            assert time.monotonic() < deadline, 'no points finished'
            time.sleep(0.05)
        os.kill(run.pid, signal.SIGINT)
        _, stderr = run.communicate(timeout=120)
    finally:
        if run.poll() is None:
            os.killpg(run.pid, signal.SIGKILL)
    assert run.returncode == 0, stderr[-3000:]
    assert 'stopped (Ctrl-C)' in stderr
    assert not descendants(run.pid)
    kept = _rows(out)
    assert 3 <= len(kept) < 20
    assert all(local_sweep[k] == row for k, row in kept.items())
    again = subprocess.run([*ECAT_ARM, *SWEEP, '--out', str(out), '--jobs', '2'],
                           capture_output=True, text=True, timeout=600)
    assert again.returncode == 0, again.stderr[-3000:]
    progress = re.findall(r'^\[(\d+)/(\d+)\]', again.stderr, re.MULTILINE)
    assert {int(total) for _, total in progress} == {20 - len(kept)}
    assert len(progress) == 20 - len(kept)
    assert _rows(out) == local_sweep


def test_a_robustness_study_reports_its_yield_and_reproduces_its_worst_sample(tmp_path) -> None:
    out = tmp_path / 'study'
    friction = 'hardware.joint4.coulomb_friction,hardware.joint4.static_friction'
    run = subprocess.run(
        [*ECAT_ARM, 'robustness', 'torque_step_rigid', '--controller', 'pd_adrc', '--samples',
         '6', '--duration', '2.2', '--seed', '3', '--out', str(out), '--jobs', '2',
         '--vary', f'{friction}=factor:uniform:0.7:1.3',
         '--vary', 'hardware.environment.stiffness=loguniform:1e3:1e6',
         '--vary', 'hardware.io_delay_cycles=choice:1,2'],
        capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stderr[-3000:]
    doc = json.loads((out / 'robustness.json').read_text())
    rows = list(csv.DictReader((out / 'results.csv').open(newline='')))
    assert len(rows) == 6
    # One draw for both friction levels: their ratio stays the plant's (22/15).
    for r in rows:
        ratio = float(r['hardware.joint4.static_friction']) / float(
            r['hardware.joint4.coulomb_friction'])
        assert ratio == pytest.approx(22.0 / 15.0, rel=1e-12)
        assert 1e3 <= float(r['hardware.environment.stiffness']) <= 1e6
        assert r['hardware.io_delay_cycles'] in ('1', '2')
    met = sum(float(r['step.ess_nm']) <= 0.1 and float(r['step.friction_reduction_pct']) >= 99.5
              for r in rows)
    assert doc['yield'] == pytest.approx(met / 6)
    worst = max(rows, key=lambda r: float(r['step.ess_nm']))
    assert doc['worst']['row']['key'] == worst['key']
    command = doc['worst']['command']
    assert f'worst (step.ess_nm = {worst["step.ess_nm"]}): {command}' in run.stdout
    report = (out / 'report.md').read_text()
    assert 'Yield' in report and command in report and (out / 'hist_step_ess_nm.png').exists()
    # The printed command makes the worst sample's run again (in-process: the same bag).
    args = command.split()[2:]
    bag = tmp_path / 'again'
    again = subprocess.run([*ECAT_ARM, 'run', *args, '--inprocess', '--bag', str(bag)],
                           capture_output=True, text=True, timeout=600)
    assert again.returncode == 0, again.stderr[-3000:]
    from ecat_arm.analysis.report import analyse_bag
    assert analyse_bag(bag).metrics['step']['ess_nm'] == float(worst['step.ess_nm'])


@pytest.mark.parametrize('vary, message', [
    ('hardware.environment.stiffness=uniform:5:1', 'uniform needs a < b'),
    ('hardware.environment.stiffness=gauss:1:2', "unknown distribution 'gauss'"),
    ('hardware.environment.stiffness=loguniform:0:10', 'loguniform needs 0 < a'),
    ('hardware.environment.stiffness', 'expected NODE.PARAM'),
    ('hardware.environment.stiffness=normal:1:x', 'normal wants two numbers'),
    ('hardware.environment.stiffness=uniform:-5:-1', 'sample 0: '),
    ('hardware.no_such_thing=uniform:1:2', 'sample 0: '),
    ('hardware.environment.stiffness=uniform:1e3:1e4 --seed -1', '--seed must be at least 0'),
    ('hardware.environment.stiffness=uniform:1e3:1e4 --address 127.0.0.1:9',
     'Ray cluster 127.0.0.1:9: '),
])
def test_bad_vary_is_one_line_and_exit_2(tmp_path, vary, message) -> None:
    out = tmp_path / 'study'
    vary, *extra = vary.split()
    run = subprocess.run([*ECAT_ARM, 'robustness', 'torque_step_rigid', '--samples', '3',
                          '--vary', vary, '--out', str(out), *extra], capture_output=True,
                         text=True, timeout=300)
    assert run.returncode == 2, run.stderr
    assert len(run.stderr.strip().splitlines()) == 1 and message in run.stderr
    assert not out.exists() or not (out / 'report.md').exists()


def test_tune_judges_each_trial_on_the_same_plants_and_a_rerun_asks_the_same_gains(
        tmp_path) -> None:
    out = tmp_path / 'tune'
    command = [*ECAT_ARM, 'tune', 'torque_step_rigid', '--search', f'{WC}=uniform:15:35',
               '--trials', '4', '--plants', '2', '--vary',
               'hardware.environment.stiffness=loguniform:1e4:1e6', '--duration', '1.2',
               '--jobs', '2', '--aggregate', 'worst', '--seed', '5', '--out', str(out)]
    run = subprocess.run(command, capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stderr[-3000:]
    doc = json.loads((out / 'tune.json').read_text())
    rows = list(csv.DictReader((out / 'results.csv').open(newline='')))
    assert len(doc['trials']) == 4 and len(rows) == 8
    # Plant j is the same plant, with the same seed, in every trial.
    plants: dict[int, set[tuple[str, str]]] = {}
    for r in rows:
        plants.setdefault(int(r['point']) % 2, set()).add(
            (r['hardware.environment.stiffness'], r['seed']))
    assert all(len(p) == 1 for p in plants.values()) and len(plants) == 2
    for trial in doc['trials']:
        mine = [r for r in rows if int(r['point']) // 2 == trial['trial']]
        assert {float(r[WC]) for r in mine} == {trial[WC]}
        assert trial['value'] == max(float(r['step.ess_nm']) for r in mine)
    best = min(doc['trials'], key=lambda t: t['value'])
    assert doc['best']['trial'] == best['trial']
    assert f'--set {WC}={best[WC]!r}' in run.stdout
    again = subprocess.run(command, capture_output=True, text=True, timeout=600)
    assert again.returncode == 0, again.stderr[-3000:]
    assert not re.findall(r'^\[\d+/\d+\]', again.stderr, re.MULTILINE)  # nothing ran again
    assert json.loads((out / 'tune.json').read_text())['trials'] == doc['trials']
