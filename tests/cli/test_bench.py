"""``ecat-arm bench``: shortened experiments end to end (in-process and through the composed
graph), the JSON tables against metrics recomputed from the bags, the report next to the
paper's numbers, failed runs (exit 1) and bad input (exit 2, one line, nothing run)."""
from __future__ import annotations

import json
import math
import subprocess
import sys

import control
import numpy as np
import pytest

from ecat_arm.analysis.bench import documents, explanations, paper, planning
from ecat_arm.analysis.report import analyse_bag
from ecat_arm.bag import BagReader
from ecat_arm.cli import main
from ecat_arm_core import metrics
from ecat_arm_core.control import tuning

STEP_DURATION = 3.0  # the square wave starts high: steps 25 -> 5 at 1 s and 5 -> 25 at 2 s
JOINT = 3  # joint4


def _torque_series(bag):
    reader = BagReader(bag)
    states = reader.series('/joint_states')
    ref = reader.series('/desired_joint_torques')
    t = states['t']
    keep = t >= ref['t'][0]
    r = metrics.hold_at(ref['t'], ref['effort'][:, 0], t[keep])
    return t[keep], states['effort'][keep, JOINT], r


@pytest.fixture(scope='module')
def table1_inprocess(tmp_path_factory):
    out = tmp_path_factory.mktemp('table1') / 'report'
    code = main(['bench', 'table1', '--controllers', 'dlr,pd_adrc', '--inprocess',
                 '--duration', str(STEP_DURATION), '--out', str(out)])
    return code, out


def test_table1_inprocess_writes_every_file_and_one_bag_per_run(table1_inprocess):
    code, out = table1_inprocess
    assert code == 0
    for name in ('report.md', 'table1.json', 'metrics.json', 'torque_torque_step_rigid.png',
                 'torque_torque_step_elastic.png'):
        assert (out / name).stat().st_size > 0, name
    assert not (out / 'table2.json').exists()
    bags = sorted(p.name for p in (out / 'bags').iterdir())
    # The bench's own runs, DLR and PD-ADRC with the ideal loop beside them, and PD-ADRC with
    # a longer delay.
    variants = {('dlr', ''): 1, ('pd_adrc', ''): 1, ('dlr', 'ideal_loop'): 0,
                ('pd_adrc', 'ideal_loop'): 0, ('pd_adrc', 'io_delay_2'): 2}
    assert bags == sorted(f'torque_step_{env}_{c}' + (f'_{env}_{v}' if v else '')
                          for env in ('rigid', 'elastic') for c, v in variants)
    for env in ('rigid', 'elastic'):
        for (controller, variant), delay in variants.items():
            bag = out / 'bags' / (f'torque_step_{env}_{controller}'
                                  + (f'_{env}_{variant}' if variant else ''))
            run = analyse_bag(bag)
            assert (run.controller, run.experiment['environment']) == (controller, env)
            hardware = BagReader(bag).run_info().run_parameters['hardware']
            assert hardware['ros__parameters']['io_delay_cycles'] == delay
    report = (out / 'report.md').read_text()
    assert report.count('| PD-ADRC | rigid | ideal |') == 1
    assert report.count('| DLR | elastic | io_delay_cycles = 1 |') == 1
    assert report.count('| PD-ADRC | elastic | io_delay_cycles = 2 |') == 1
    assert report.count('| DLR | elastic | io_delay_cycles = 2 |') == 0


def test_table1_json_equals_step_metrics_recomputed_from_each_bag(table1_inprocess):
    _, out = table1_inprocess
    table = json.loads((out / 'table1.json').read_text())
    assert set(table) == {'dlr', 'pd_adrc'}
    for controller, by_env in table.items():
        assert set(by_env) == {'rigid', 'elastic'}
        for env, row in by_env.items():
            t, y, r = _torque_series(out / 'bags' / f'torque_step_{env}_{controller}')
            m = metrics.step_metrics(t, y, r, static_friction=22.0)
            assert len(m.steps) == 2
            assert row['rise_time_ms'] == pytest.approx(1e3 * m.rise_time, rel=1e-12)
            assert row['overshoot_pct'] == pytest.approx(m.overshoot_pct, rel=1e-12)
            assert row['ess_nm'] == pytest.approx(m.ess, rel=1e-12)
            assert row['friction_reduction_pct'] == pytest.approx(
                100.0 * (1.0 - m.ess / 22.0), rel=1e-12)
            if math.isfinite(m.settling_time):
                assert row['settling_time_ms'] == pytest.approx(1e3 * m.settling_time)
            else:
                assert row['settling_time_ms'] is None
    # the physics, not just the bookkeeping: PD-ADRC removes the 22 Nm stiction
    for env in ('rigid', 'elastic'):
        assert table['pd_adrc'][env]['ess_nm'] < 0.2
        assert table['pd_adrc'][env]['friction_reduction_pct'] > 99.0


def test_table1_report_prints_the_papers_numbers_next_to_ours(table1_inprocess):
    _, out = table1_inprocess
    text = (out / 'report.md').read_text()
    table = json.loads((out / 'table1.json').read_text())
    rows = [line for line in text.splitlines() if line.startswith('|  | e_ss [Nm] |')]
    assert len(rows) == 2  # rigid, elastic
    for row, env in zip(rows, ('rigid', 'elastic')):
        cells = [c.strip() for c in row.strip('|').split('|')]
        # columns: '', metric, DLR, paper, PD-ADRC, paper
        assert cells[2] == f'{table["dlr"][env]["ess_nm"]:.3f}'
        assert cells[3] == f'{paper.TABLE1["dlr"][env]["ess_nm"]:.3f}'
        assert cells[4] == f'{table["pd_adrc"][env]["ess_nm"]:.3f}'
        assert cells[5] == f'{paper.TABLE1["pd_adrc"][env]["ess_nm"]:.3f}'
    assert 'Shortened runs' in text
    assert '| e_ss rigid [Nm] | ≤ 0.1 |' in text  # the targets
    assert '![torque_torque_step_elastic](torque_torque_step_elastic.png)' in text
    assert '| torque_step_rigid | pd_adrc | in-process | 3 |' in text  # per-run wall time


def test_composed_graph_gives_the_inprocess_numbers(table1_inprocess, tmp_path, ros_env):
    _, inprocess_out = table1_inprocess
    out = tmp_path / 'composed'
    proc = subprocess.run(
        [sys.executable, '-m', 'ecat_arm.cli', 'bench', 'table1', '--controllers', 'pd_adrc',
         '--duration', str(STEP_DURATION), '--out', str(out)],
        env=ros_env, capture_output=True, text=True, timeout=150)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert '[6/6 |' in proc.stdout and 'e_ss' in proc.stdout  # progress per run, variants too
    composed = json.loads((out / 'table1.json').read_text())
    expected = json.loads((inprocess_out / 'table1.json').read_text())
    assert composed == {'pd_adrc': expected['pd_adrc']}
    assert '| composed |' in (out / 'report.md').read_text()


def test_harmonic_json_equals_tracking_metrics_recomputed_from_each_bag(tmp_path):
    out = tmp_path / 'harmonic'
    assert main(['bench', 'harmonic', '--controllers', 'pid,pd_adrc', '--inprocess',
                 '--duration', '1.2', '--out', str(out)]) == 0
    table = json.loads((out / 'harmonic.json').read_text())
    assert set(table) == {'pid', 'pd_adrc'}
    for controller, by_f in table.items():
        assert set(by_f) == {'0.1hz', '1hz'}
        for key, frequency in (('0.1hz', 0.1), ('1hz', 1.0)):
            t, y, r = _torque_series(out / 'bags' / f'torque_sine_{key}_{controller}')
            m = metrics.tracking_metrics(t, y, r, max_lag=0.5 / frequency)
            assert by_f[key]['rms_nm'] == pytest.approx(m.rms, rel=1e-12)
            assert by_f[key]['lag_ms'] == pytest.approx(1e3 * m.lag, rel=1e-9, abs=1e-9)
    # the response lags the reference, and by less than the loop's own time scale
    assert 0.0 < table['pd_adrc']['1hz']['lag_ms'] < 200.0
    text = (out / 'report.md').read_text()
    assert '## Fig. 11' in text and "TDC's lag approaches a quarter period" in text


def test_table2_through_the_composed_graph(tmp_path, ros_env):
    out = tmp_path / 'table2'
    proc = subprocess.run(
        [sys.executable, '-m', 'ecat_arm.cli', 'bench', 'table2', '--controllers',
         'dlr,pd_adrc', '--duration', '1.0', '--out', str(out)],
        env=ros_env, capture_output=True, text=True, timeout=150)
    assert proc.returncode == 0, proc.stderr[-2000:]
    table = json.loads((out / 'table2.json').read_text())
    assert set(table) == {'dlr', 'pd_adrc'}
    for controller, row in table.items():
        recomputed = analyse_bag(out / 'bags' / f'polishing_{controller}').metrics['polishing']
        assert row == pytest.approx({k: recomputed[k] for k in documents.TABLE2_KEYS}, rel=1e-12)
        assert row['fz_max_n'] >= row['fz_mean_n'] > 0.0
    assert table['dlr'] != table['pd_adrc']
    text = (out / 'report.md').read_text()
    row = next(line for line in text.splitlines() if line.startswith('| mean \\|F_z error'))
    assert f'| {table["pd_adrc"]["fz_mean_n"]:.2f} | 0.42 |' in row
    assert (out / 'polishing_polishing.png').stat().st_size > 0


def test_a_failed_run_exits_1_names_it_and_keeps_the_others(tmp_path, monkeypatch, capsys):
    import ecat_arm.runtime.inprocess as inprocess
    real = inprocess.simulate

    def simulate(plan, **kwargs):
        if plan.controller == 'dlr':
            raise RuntimeError('drive 4 dropped out')
        return real(plan, **kwargs)

    monkeypatch.setattr(inprocess, 'simulate', simulate)
    out = tmp_path / 'failed'
    assert main(['bench', 'table1', '--controllers', 'dlr,pid', '--inprocess',
                 '--duration', '1.5', '--out', str(out)]) == 1
    err = capsys.readouterr().err
    assert 'run torque_step_rigid_dlr failed: RuntimeError: drive 4 dropped out' in err
    assert 'run torque_step_elastic_dlr failed' in err
    table = json.loads((out / 'table1.json').read_text())
    assert set(table) == {'pid'} and set(table['pid']) == {'rigid', 'elastic'}
    assert '**Failed runs:** torque_step_rigid_dlr' in (out / 'report.md').read_text()


@pytest.mark.parametrize('stopped_cleanly, code', [(True, 0), (False, 1)])
def test_ctrl_c_of_a_composed_bench_is_exit_0_only_when_the_graph_stopped_cleanly(
        stopped_cleanly, code, tmp_path, monkeypatch, capsys):
    """The Ctrl-C reaches the supervisor, which stops the graph and says how it ended: 0 when
    every node ended 0, 1 when one died or did not end 0. The bench ends with that."""
    import os
    import signal

    class Supervisor:
        def __init__(self, *args, **kwargs) -> None:
            pass

        def start(self) -> None:
            pass

        def wait(self) -> int:
            try:
                os.kill(os.getpid(), signal.SIGINT)
            except KeyboardInterrupt:  # as the real one: stop the graph, report how it ended
                return 0 if stopped_cleanly else 1
            raise AssertionError('no Ctrl-C came')

    monkeypatch.setattr(planning, 'Supervisor', Supervisor)
    out = tmp_path / 'stopped'
    assert main(['bench', 'table1', '--controllers', 'pid', '--duration', '0.5',
                 '--out', str(out)]) == code
    last = capsys.readouterr().err.strip().splitlines()[-1]
    assert last == ('ecat-arm bench: stopped (Ctrl-C)' if stopped_cleanly else
                    'ecat-arm bench: stopped (Ctrl-C), but the graph did not stop cleanly '
                    '(see its log above)')
    assert not (out / 'report.md').exists()


def test_rerun_replaces_its_own_bags_but_not_foreign_directories(tmp_path, capsys):
    out = tmp_path / 'again'
    args = ['bench', 'harmonic', '--controllers', 'pid', '--inprocess', '--duration', '0.3',
            '--out', str(out)]
    assert main(args) == 0
    assert main(args) == 0  # the previous bench's bags are replaced
    foreign = out / 'bags' / 'torque_sine_1hz_pid' / 'notes.txt'
    foreign.write_text('mine')
    capsys.readouterr()
    assert main(args) == 2
    assert 'is not a bag directory' in capsys.readouterr().err
    assert foreign.read_text() == 'mine'


def test_a_composed_runs_bag_directory_with_its_node_log_is_replaced(tmp_path):
    cases = planning.plan_cases(['table1'], ['pid'], tmp_path)
    previous = cases[0].bag_dir
    previous.mkdir(parents=True)
    for name in ('metadata.yaml', f'{previous.name}_0.mcap', 'log.txt'):
        (previous / name).write_text('x')
    planning.prepare_output(tmp_path, cases)
    assert not previous.exists()
    previous.mkdir()
    (previous / 'notes.txt').write_text('mine')
    with pytest.raises(ValueError, match='is not a bag directory'):
        planning.prepare_output(tmp_path, cases)


@pytest.mark.parametrize('args, message', [
    (['table3'], "unknown bench 'table3'"),
    (['table1', '--controllers', 'pd_adrc,lqr'], "unknown controller 'lqr'"),
    (['table1', '--controllers', ''], 'expected names separated by commas'),
    (['table1', '--controllers', 'dlr,,pid'], 'expected names separated by commas'),
    (['table1', '--controllers', 'dlr,dlr'], 'named twice'),
    (['table1', '--duration', '0'], '--duration must be a positive'),
    (['table1', '--duration', 'nan'], '--duration must be a positive'),
])
def test_bad_input_exits_2_with_one_line_and_runs_nothing(args, message, tmp_path, capsys):
    out = tmp_path / 'out'
    assert main(['bench', *args, '--inprocess', '--out', str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count('\n') == 1 and message in err
    assert not (out / 'bags').exists()


def test_unwritable_or_file_output_exits_2(tmp_path, capsys):
    blocker = tmp_path / 'a_file'
    blocker.write_text('x')
    for out in (blocker, blocker / 'sub'):
        assert main(['bench', 'table1', '--inprocess', '--out', str(out)]) == 2
        err = capsys.readouterr().err
        assert err.count('\n') == 1 and f'--out {out}' in err


def test_lowest_keeps_ties_and_never_picks_infinity():
    assert paper.lowest({'tdc': 6.0, 'dlr': 22.0, 'pd_adrc': 6.0}) == ['tdc', 'pd_adrc']
    assert paper.lowest({'tdc': math.inf, 'dlr': None, 'adrc': 302.0}) == ['adrc']
    assert paper.lowest({'tdc': math.inf}) == []


def test_disagreement_is_a_factor_of_two_or_settling_against_never():
    assert not paper.disagrees(0.3, 0.17) and paper.disagrees(0.06, 0.17)
    assert paper.disagrees(379.0, math.inf) and not paper.disagrees(math.inf, math.inf)
    assert not paper.disagrees(None, 0.5)


@pytest.mark.parametrize('wn, zeta', [(32.0, 1.25), (40.0, 0.4), (25.0, 1.0)])
def test_natural_frequency_and_damping_of_a_pole_pair(wn, zeta):
    poles = np.roots([1.0, 2.0 * zeta * wn, wn * wn])
    got = explanations.natural_frequency_and_damping((complex(poles[0]), complex(poles[1])))
    assert got == pytest.approx((wn, zeta), rel=1e-9)


def test_pd_adrc_loop_of_the_report_is_the_tuning_polynomial():
    kp, kd, wc = 0.03125, 0.000333333, 60.0
    ks = explanations.series_stiffness(12000.0, 600.0)
    assert ks == pytest.approx(12000.0 * 600.0 / 12600.0, rel=1e-12)
    wn, zeta = explanations.natural_frequency_and_damping(
        tuning.pd_adrc_loop_poles(kp, kd, wc, ks))
    # s^2 + wc (1 + K_s kd) s + K_s wc kp
    assert wn ** 2 == pytest.approx(ks * wc * kp, rel=1e-12)
    assert 2 * zeta * wn == pytest.approx(wc * (1 + ks * kd), rel=1e-12)


def test_second_order_rise_time_of_a_critically_damped_loop():
    # 1 - (1 + x) e^-x reaches 0.1 at x = 0.53181 and 0.9 at x = 3.88972
    for wn in (10.0, 30.0):
        assert explanations.second_order_rise_time(wn, 1.0) == pytest.approx(
            (3.88972 - 0.53181) / wn, rel=0.01)


@pytest.mark.parametrize('zeta', [0.3, 1.0, 2.5])
def test_second_order_lag_is_the_phase_of_the_transfer_function(zeta):
    wn, f = 30.0, 1.0
    sys2 = control.tf([wn * wn], [1.0, 2 * zeta * wn, wn * wn])
    response = control.frequency_response(sys2, [2 * math.pi * f])
    phase = float(np.squeeze(response.phase))
    assert explanations.second_order_lag(wn, zeta, f) == pytest.approx(-phase / (2 * math.pi * f),
                                                                rel=1e-9)
