"""``ecat-arm report`` on synthetic bags with known responses; bad input exits 2 with one line
and leaves nothing written."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest
from synthetic_bags import write_polishing_bag, write_torque_bag

from ecat_arm.bag import Rosbag2McapWriter
from ecat_arm.cli import main

DT = 1e-3
STEP = {'name': 'torque_step_rigid', 'kind': 'torque_step', 'joint': 'joint4',
        'controller': 'pd_adrc', 'environment': 'rigid'}


def _second_order(s, wn=30.0, zeta=0.4):
    wd = wn * math.sqrt(1 - zeta**2)
    return 1 - np.exp(-zeta * wn * s) * (np.cos(wd * s) + zeta / math.sqrt(1 - zeta**2)
                                         * np.sin(wd * s))


def _square(t, response, low=5.0, high=25.0, period=2.0):
    r = np.where((t % period) < period / 2, low, high)
    y = np.full_like(t, low)
    edges = np.flatnonzero(np.diff(r)) + 1
    for a, b in zip(edges, list(edges[1:]) + [t.size]):
        y[a:b] = r[a - 1] + (r[a] - r[a - 1]) * response(t[a:b] - t[a])
    return r, y


@pytest.fixture(scope='module')
def step_bags(tmp_path_factory):
    root = tmp_path_factory.mktemp('step')
    t = np.arange(0, 4, DT)
    r, y = _square(t, lambda s: 1 - np.exp(-s / 0.05))
    first = write_torque_bag(root / 'first_order', t, r, y, dict(STEP, controller='adrc'),
                             {'hardware': {'ros__parameters': {'joint4.static_friction': 22.0}}})
    r, y = _square(t, _second_order)
    second = write_torque_bag(root / 'second_order', t, r, y - 0.17 * (r == 25.0), STEP)
    return first, second


def test_report_of_a_first_order_step_bag_gives_its_analytic_metrics(step_bags, tmp_path):
    out = tmp_path / 'out'
    assert main(['report', str(step_bags[0]), '--out', str(out)]) == 0
    run, = json.loads((out / 'metrics.json').read_text())['runs']
    assert (run['experiment'], run['controller']) == ('torque_step_rigid', 'adrc')
    step = run['step']
    assert step['rise_time_ms'] == pytest.approx(1e3 * 0.05 * math.log(9), abs=1.0)
    assert step['settling_time_ms'] == pytest.approx(1e3 * 0.05 * math.log(50), abs=1.0)
    assert step['overshoot_pct'] == 0.0
    assert step['n_steps'] == 3
    # F_s from the stored hardware parameters
    assert step['friction_reduction_pct'] == pytest.approx(100 * (1 - step['ess_nm'] / 22.0))
    assert set(run) == {'bag', 'experiment', 'controller', 'step', 'step_ensemble', 'step_worst'}
    # Three steps of two kinds (up, down, up): the mean of a noise-free response is the response.
    assert run['step_ensemble']['n_kinds'] == 2
    assert run['step_ensemble']['rise_time_ms'] == pytest.approx(step['rise_time_ms'], abs=1.0)
    assert run['step_worst']['settling_time_ms'] >= step['settling_time_ms']
    assert (out / 'torque_torque_step_rigid.png').stat().st_size > 10_000
    assert '| torque_step_rigid | adrc (rigid) | 110.0 | 0.0 | 196.0 |' in (
        out / 'report.md').read_text()


def test_report_of_two_bags_compares_them_in_one_table_and_one_figure(step_bags, tmp_path):
    out = tmp_path / 'cmp'
    assert main(['report', *map(str, step_bags), '--out', str(out)]) == 0
    runs = json.loads((out / 'metrics.json').read_text())['runs']
    assert [r['controller'] for r in runs] == ['adrc', 'pd_adrc']
    second = runs[1]['step']
    # second order wn=30, zeta=0.4, falling 0.17 Nm short in the high level
    # (the 0.17 Nm shortfall lowers the two upward peaks by 0.85 % of the 20 Nm step)
    assert second['overshoot_pct'] == pytest.approx(
        100 * math.exp(-0.4 * math.pi / math.sqrt(1 - 0.16)), abs=1.0)
    assert second['ess_nm'] == pytest.approx(2 * 0.17 / 3, abs=2e-3)  # 2 of 3 steps fall short
    assert second['friction_reduction_pct'] is None  # no F_s stored
    table = (out / 'report.md').read_text()
    step_table = table.split('## Step response (Table 1)')[1].split('## ')[0]
    rows = [line for line in step_table.splitlines() if line.startswith('| torque_step_rigid |')]
    assert [row.split(' | ')[1] for row in rows] == ['adrc (rigid)', 'pd_adrc (rigid)']
    # the worst step of the second bag: a high level 0.17 Nm short
    assert runs[1]['step_worst']['ess_nm'] == pytest.approx(0.17, abs=2e-3)
    assert rows[1].split(' | ')[6] == '–'  # friction reduction unknown without F_s
    assert sorted(p.name for p in out.glob('*.png')) == ['torque_torque_step_rigid.png']


def test_report_of_a_harmonic_bag_gives_rms_and_lag(tmp_path):
    t = np.arange(0, 3, DT)
    r = 25 + 20 * np.sin(2 * np.pi * t)
    y = 25 + 20 * np.sin(2 * np.pi * (t - 0.04))
    bag = write_torque_bag(tmp_path / 'harmonic', t, r, y,
                           {'name': 'harmonic_1hz', 'kind': 'harmonic', 'joint': 'joint4',
                            'controller': 'tdc', 'frequency': 1.0})
    assert main(['report', str(bag), '--out', str(tmp_path / 'out')]) == 0
    tracking = json.loads((tmp_path / 'out' / 'metrics.json').read_text())['runs'][0]['tracking']
    assert tracking['lag_ms'] == pytest.approx(40.0, abs=0.1)
    assert tracking['rms_nm'] == pytest.approx(40 * math.sin(np.pi * 0.04) / math.sqrt(2),
                                               rel=2e-3)


def test_report_of_a_polishing_bag_gives_table_2_errors_over_the_stroke(tmp_path):
    t = np.arange(0, 30, 5 * DT)
    stroke = (t >= 3.0) & (t <= 27.0)
    x_ref = np.where(stroke, 0.05 * (1 - np.cos(2 * np.pi * (t - 3.0) / 24)), 0.0)
    x = x_ref + np.where(stroke, 1e-3 * np.sin(2 * np.pi * (t - 3.0) / 24 * 4), 0.0)
    fz = -20.0 + np.where(stroke, 0.4, 5.0)  # the approach (outside the stroke) is not counted
    bag = write_polishing_bag(tmp_path / 'polish', t, fz, x, x_ref,
                              {'name': 'polishing', 'kind': 'polishing', 'controller': 'pd_adrc'},
                              {'impedance': {'ros__parameters': {'force.fz_desired': -20.0}}})
    assert main(['report', str(bag), '--out', str(tmp_path / 'out')]) == 0
    p = json.loads((tmp_path / 'out' / 'metrics.json').read_text())['runs'][0]['polishing']
    assert p['fz_max_n'] == pytest.approx(0.4, abs=1e-9)
    assert p['fz_mean_n'] == pytest.approx(0.4, abs=1e-9)
    assert p['x_max_mm'] == pytest.approx(1.0, abs=1e-3)
    assert p['x_mean_mm'] == pytest.approx(2 / math.pi, rel=2e-3)
    assert p['vx_max_mms'] == pytest.approx(2 * math.pi * 4 / 24, rel=2e-3)
    assert (tmp_path / 'out' / 'polishing_polishing.png').exists()


@pytest.fixture(scope='module')
def bad_bags(tmp_path_factory, step_bags):
    tmp_path = tmp_path_factory.mktemp('bad')
    not_mcap = tmp_path / 'notes.mcap'
    not_mcap.write_text('hello')
    cut = tmp_path / 'cut.mcap'
    cut.write_bytes((step_bags[0] / 'first_order_0.mcap').read_bytes()[:300])
    with Rosbag2McapWriter(tmp_path / 'no_topics') as w:
        w.add_run_info(experiment='{name: s, kind: torque_step, joint: joint4}')
    with Rosbag2McapWriter(tmp_path / 'no_experiment') as w:
        w.add_topic('/joint_states', 'sensor_msgs/msg/JointState')
    t = np.arange(0, 1, DT)
    write_torque_bag(tmp_path / 'no_joint', t, t, t, {'name': 's', 'kind': 'torque_step'})
    write_torque_bag(tmp_path / 'wrong_joint', t, t, t,
                     {'name': 's', 'kind': 'torque_step', 'joint': 'joint9'})
    write_torque_bag(tmp_path / 'no_step', t, np.full_like(t, 5.0), t,
                     {'name': 's', 'kind': 'torque_step', 'joint': 'joint4'})
    return {
        'missing': (tmp_path / 'nope', 'no such file or directory'),
        'not_mcap': (not_mcap, 'not an MCAP file'),
        'truncated': (cut, 'truncated MCAP file without one complete chunk'),
        'no_topics': (tmp_path / 'no_topics', 'no topic /desired_joint_torques in the bag'),
        'no_experiment': (tmp_path / 'no_experiment', 'no experiment definition stored'),
        'no_joint': (tmp_path / 'no_joint', 'needs the joint name'),
        'wrong_joint': (tmp_path / 'wrong_joint', "has no joint 'joint9'"),
        'no_step': (tmp_path / 'no_step', 'the reference never changes'),
    }


@pytest.mark.parametrize('case', ['missing', 'not_mcap', 'truncated', 'no_topics',
                                  'no_experiment', 'no_joint', 'wrong_joint', 'no_step'])
def test_each_bad_bag_exits_2_with_one_line_and_writes_nothing(case, step_bags, bad_bags,
                                                              tmp_path, capsys):
    bad, message = bad_bags[case]
    out = tmp_path / 'out'
    # a good bag first: its report must not be written either
    assert main(['report', str(step_bags[0]), str(bad), '--out', str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith('ecat-arm report: ') and err.count('\n') == 1
    assert message in err and str(bad) in err
    assert not out.exists()
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith('.out')] == []
