"""`ecat-arm sweep`: an in-process grid on Ray whose numbers come from each point's bag."""
from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import pytest

from ecat_arm.analysis.report import analyse_bag

ECAT_ARM = [sys.executable, '-m', 'ecat_arm.cli']
WC = 'joint4_torque_servo.pd_adrc.wc'


@pytest.mark.slow
def test_grid_runs_every_point_and_reports_the_best(ros_env, tmp_path: Path) -> None:
    out = tmp_path / 'sweep'
    result = subprocess.run(
        [*ECAT_ARM, 'sweep', 'torque_step_rigid', '--grid', f'{WC}=60,240', '--duration', '1.6',
         '--jobs', '2', '--out', str(out), '--keep-bags'],
        env=ros_env, capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stderr[-3000:]
    rows = list(csv.DictReader((out / 'results.csv').open()))
    assert sorted(r[WC] for r in rows) == ['240', '60']
    doc = json.loads((out / 'sweep.json').read_text())
    for row in rows:
        recomputed = analyse_bag(out / 'bags' / row['key']).metrics['step']['ess_nm']
        assert float(row['step.ess_nm']) == recomputed  # the row holds the bag's number
    best = min(rows, key=lambda r: float(r['step.ess_nm']))
    assert doc['best'][WC] == best[WC]
    assert f'best: {WC}={best[WC]}' in result.stdout
    # Different gains, different responses: the sweep really changed the controller.
    rise = [float(r['step.rise_time_ms']) for r in rows]
    assert rise[0] != rise[1]
    # Without --keep-bags only the numbers are kept.
    lean = tmp_path / 'lean'
    again = subprocess.run(
        [*ECAT_ARM, 'sweep', 'torque_step_rigid', '--grid', f'{WC}=60', '--duration', '1.6',
         '--jobs', '1', '--out', str(lean)], env=ros_env, capture_output=True, text=True,
        timeout=600)
    assert again.returncode == 0, again.stderr[-3000:]
    assert sorted(p.name for p in lean.iterdir()) == ['results.csv', 'sweep.json']
    kept = next(r for r in rows if r[WC] == '60')
    assert list(csv.DictReader((lean / 'results.csv').open()))[0]['step.ess_nm'] \
        == kept['step.ess_nm']


@pytest.mark.parametrize('grid, message', [
    ('joint4_torque_servo.pd_adrc.wc', 'expected NODE.PARAM=V1,V2'),
    ('joint4_torque_servo.pd_adrc.wc=-5,10', 'below its range'),
    ('joint9_torque_servo.pd_adrc.wc=1,2', 'not a node'),
    ('joint4_torque_servo.wc=1,2', 'joint4_torque_servo.wc: renamed, use pd_adrc.wc'),
])
def test_bad_grid_exit_2(grid, message, ros_env, tmp_path: Path) -> None:
    result = subprocess.run([*ECAT_ARM, 'sweep', 'torque_step_rigid', '--grid', grid,
                             '--out', str(tmp_path / 's')], env=ros_env, capture_output=True,
                            text=True, timeout=120)
    assert result.returncode == 2 and message in result.stderr
    assert not (tmp_path / 's').exists()
