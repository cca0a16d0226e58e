"""report.md has no number that is not derived: rendered from two synthetic benches whose
metrics, recorded parameters, fitted stiffnesses and code constants (tuning rule, analysis,
the paper's values) all differ, every number of its prose differs too; and the numbers of one
rendering are the ones the physics gives."""
from __future__ import annotations

import copy
import dataclasses
import math
import re
from pathlib import Path

import pytest

from ecat_arm.analysis.bench import BenchCase, BenchResult, BenchRun, narrative, paper, targets
from ecat_arm.analysis.bench.results import DELAYED_LOOP, DELAYED_LOOP_CYCLES
from ecat_arm.analysis.report import RunReport
from ecat_arm_core import arm_world, calibration, metrics
from ecat_arm_core.control import tuning

CONTROLLERS = ('tdc', 'dlr', 'adrc', 'pd_adrc', 'pid')
#: per controller: (rise, overshoot, settling or None, e_ss, friction reduction) rigid, elastic
STEP = {
    'tdc': ((178.0, 16.9, None, 2.189, 90.05), (159.0, 3.34, 630.8, 0.166, 99.25)),
    'dlr': ((17.2, 7.34, 178.0, 0.0823, 99.63), (25.6, 7.93, 368.2, 0.0872, 99.6)),
    'adrc': ((261.0, 0.132, None, 2.036, 90.75), (None, 0.0, None, 3.381, 84.63)),
    'pd_adrc': ((46.0, 1.319, 91.4, 0.0596, 99.73), (153.2, 1.149, 276.2, 0.0561, 99.75)),
    'pid': ((21.4, 16.2, 506.0, 0.119, 99.46), (38.2, 14.6, 462.0, 0.136, 99.38)),
}
#: per controller: (rms, lag) at 0.1 Hz, at 1 Hz
TRACKING = {
    'tdc': ((3.834, 185.7), (16.111, 175.2)), 'dlr': ((1.140, 72.1), (2.154, 15.5)),
    'adrc': ((5.471, 329.6), (20.733, 314.1)), 'pd_adrc': ((1.913, 106.7), (7.235, 77.0)),
    'pid': ((1.033, 27.8), (2.578, 15.9)),
}
#: per controller: fz max, fz mean, x max, x mean, vx max, vx mean
POLISHING = {
    'tdc': (449.8, 240.3, 261.5, 24.03, 2791.9, 115.45),
    'dlr': (1.61, 1.14, 3.48, 2.61, 9.53, 2.36),
    'adrc': (432.3, 110.87, 209.18, 30.05, 2270.5, 147.95),
    'pd_adrc': (0.38, 0.044, 0.51, 0.457, 2.37, 0.291),
    'pid': (1.95, 0.216, 2.39, 0.53, 11.03, 3.22),
}
#: B's metric of each controller is A's times this (different per controller, so that ratios
#: between controllers change too)
SCALE = {'tdc': 1.31, 'dlr': 1.17, 'adrc': 1.43, 'pd_adrc': 1.23, 'pid': 1.37}
#: the recorded parameters and fitted stiffnesses of A and B
SETUP = {
    'A': dict(noise=0.07, f_s=22.0, f_c=15.0, km=12000.0, dm=1.8, h=0.001, low=5.0, high=25.0,
              period=2.0, offset=25.0, amplitude=20.0, frequencies=(0.1, 1.0), k_t=23.0,
              m=1.5e-5, k_p=900.0, k_d=60.0, kp=0.0299644, kd=0.000573826, wc=60.883,
              fzd=-20.0, k_e=5000.0, f_s6=6.0, n_steps=5, link=(8236.0, 706.0, 596.0),
              wall=183.0, run_wall=2.0, duration=6.0, joint2=(3.3, 20000.0),
              joint6=(0.17, 3000.0), start=(0.0, -0.6, 0.0, 1.2, 0.0, -1.3416, 0.0)),
    'B': dict(noise=0.09, f_s=26.0, f_c=17.5, km=13500.0, dm=2.1, h=0.0005, low=4.0, high=28.0,
              period=3.0, offset=27.0, amplitude=18.0, frequencies=(0.15, 1.3), k_t=31.0,
              m=2.1e-5, k_p=1600.0, k_d=70.0, kp=0.035, kd=0.0007, wc=55.0,
              fzd=-17.0, k_e=6100.0, f_s6=7.5, n_steps=7, link=(9100.0, 950.0, 700.0),
              wall=211.0, run_wall=2.7, duration=9.0, joint2=(3.6, 23000.0),
              joint6=(0.21, 3400.0), start=(0.1, -0.5, 0.1, 1.4, 0.1, -1.1, 0.2)),
}


def _run(bench, experiment, key, controller, s, metric_section, values, link=None):
    joint = None if bench == 'table2' else 'joint4'
    hardware = {'cycle_time': s['h'], 'environment.type': 'rigid' if key == 'rigid' else 'elastic',
                'environment.stiffness': s['k_e'], 'joint6.static_friction': s['f_s6'],
                'initial_positions': list(s['start'])}
    for j, (dm, km) in {'joint2': s['joint2'], 'joint4': (s['dm'], s['km']),
                        'joint6': s['joint6']}.items():
        hardware |= {f'{j}.rotor_inertia': dm, f'{j}.stiffness': km}
    hardware |= {'joint4.sensor_noise': s['noise'], 'joint4.static_friction': s['f_s'],
                 'joint4.coulomb_friction': s['f_c']}
    params = {'hardware': hardware}
    if joint:
        params['joint4_torque_servo'] = {
            'dm_hat': s['dm'], 'km_hat': s['km'], 'dlr.k_t': s['k_t'], 'tdc.m': s['m'],
            'tdc.k_p': s['k_p'], 'tdc.k_d': s['k_d'], 'pd_adrc.kp': s['kp'],
            'pd_adrc.kd': s['kd'], 'pd_adrc.wc': s['wc']}
        frequency = s['frequencies'][0 if key == '0.1hz' else 1]
        params['reference'] = {'low': s['low'], 'high': s['high'], 'period': s['period'],
                               'offset': s['offset'], 'amplitude': s['amplitude'],
                               'frequency': frequency}
    else:
        params['impedance'] = {'force.fz_desired': s['fzd'],
                               'active_joints': ['joint2', 'joint4', 'joint6']}
    report = RunReport(bag='', run='', experiment={'name': experiment, 'kind': bench},
                       complete=True, metrics={metric_section: values})
    return BenchRun(BenchCase(bench, experiment, key, controller, Path('bags') / experiment),
                    'in-process', 6.5, s['run_wall'] + len(controller), params, joint, report,
                    link_stiffness=link)


def synthetic(name: str) -> BenchResult:
    s = SETUP[name]
    scale = SCALE if name == 'B' else dict.fromkeys(CONTROLLERS, 1.0)
    result = BenchResult(('table1', 'harmonic', 'table2'), CONTROLLERS, True, s['duration'],
                         wall_s=s['wall'])

    def scaled(c, value):
        return None if value is None else value * scale[c]
    for key, i, experiment in (('rigid', 0, 'torque_step_rigid'),
                               ('elastic', 1, 'torque_step_elastic')):
        for c in CONTROLLERS:
            tr, mp, ts, ess, fr = (scaled(c, v) for v in STEP[c][i])
            step = {'rise_time_ms': tr, 'overshoot_pct': mp, 'settling_time_ms': ts,
                    'ess_nm': ess, 'friction_reduction_pct': fr, 'n_steps': s['n_steps']}
            result.runs.append(_run('table1', experiment, key, c, s, 'step', step, s['link'][i]))
    for key, i, experiment in (('0.1hz', 0, 'torque_sine_0.1hz'), ('1hz', 1, 'torque_sine_1hz')):
        for c in CONTROLLERS:
            rms, lag = (scaled(c, v) for v in TRACKING[c][i])
            result.runs.append(_run('harmonic', experiment, key, c, s, 'tracking',
                                    {'rms_nm': rms, 'lag_ms': lag}, s['link'][2]))
    for c in CONTROLLERS:
        values = dict(zip(('fz_max_n', 'fz_mean_n', 'x_max_mm', 'x_mean_mm', 'vx_max_mms',
                           'vx_mean_mms'), (scaled(c, v) for v in POLISHING[c])))
        result.runs.append(_run('table2', 'polishing', 'polishing', c, s, 'polishing', values))
    return result


def _other_constants(monkeypatch):
    """Every code constant the narrative prints, changed."""
    for module, name, value in (
            (tuning, 'PD_ADRC_DAMPING', 1.35), (tuning, 'ALPHA_RIGID', 0.41),
            (tuning, 'ALPHA_ELASTIC', 0.063), (metrics, 'SETTLING_THRESHOLD', 0.03),
            (metrics, 'TAIL_FRACTION', 0.4), (metrics, 'VELOCITY_WINDOW', 0.03),
            (paper, 'FACTOR', 2.3), (paper, 'STATIC_FRICTION_NM', 24.0),
            (paper, 'DLR_FORCE_DEVIATIONS_S', (0.5, 15.0)), (paper, 'DLR_STUCK_S', 3.5),
            (paper, 'FIG11_FREQUENCIES_HZ', {'0.1hz': 0.2, '1hz': 1.6})):
        monkeypatch.setattr(module, name, value)
    table1 = copy.deepcopy(paper.TABLE1)
    for by_env in table1.values():
        for row in by_env.values():
            row.update({k: v * 1.21 for k, v in row.items()})
    monkeypatch.setattr(paper, 'TABLE1', table1)
    monkeypatch.setattr(paper, 'TABLE2', {c: {k: v * 1.13 for k, v in row.items()}
                                          for c, row in paper.TABLE2.items()})


#: Numbers that are names or parts of a formula, not values: joints, the paper's figures,
#: tables and equations, constants of the formulas printed, a count of runs.
NOT_VALUES = (r'joint \d', r'\b(Fig\.|Table|eqs\.) \d+(–\d+)?', r'√\(2/π\)', r'\(1 \+ K',
              r'1 − e_ss', r'k−1', r'− 1\b', r'(?<![\d.])1/(h|Dm|J_l)\b', r'\d+ runs', r'§\d+')
NUMBER = re.compile(r'(?<![\w.])[−-]?\d+(?:\.\d+)?(?!\w)')


def _prose_numbers(text: str) -> list[tuple[str, list[str]]]:
    """(line, its numbers) of every line of prose: not a table row or figure; without the
    paper's quotes (``*...*``) and :data:`NOT_VALUES`."""
    out = []
    for line in text.splitlines():
        if not line or line.startswith(('|', '![')):
            continue
        bare = re.sub(r'\*[^*]+\*', ' ', line)
        for pattern in NOT_VALUES:
            bare = re.sub(pattern, ' ', bare)
        out.append((line, NUMBER.findall(bare)))
    return out


def test_every_number_of_the_prose_changes_with_the_runs_and_the_constants(monkeypatch):
    a = _prose_numbers(narrative.markdown(synthetic('A'), []))
    _other_constants(monkeypatch)
    b = _prose_numbers(narrative.markdown(synthetic('B'), []))
    assert len(a) == len(b)
    assert sum(len(numbers) for _, numbers in a) > 100  # every paragraph rendered
    for (line, numbers_a), (_, numbers_b) in zip(a, b):
        assert len(numbers_a) == len(numbers_b), line
        same = [x for x, y in zip(numbers_a, numbers_b) if x == y]
        assert not same, f'{same} did not change in: {line}'


def test_the_numbers_are_the_ones_of_the_physics():
    text = narrative.markdown(synthetic('A'), [])
    s = SETUP['A']
    floor = s['noise'] * math.sqrt(2 / math.pi)
    assert f'σ·√(2/π) = {floor:.3f} Nm' in text
    assert f'{STEP["pd_adrc"][0][3] / floor:.2f}× that floor (rigid)' in text
    # DLR: stiction band F_s/(1 + K_T), K_T = wn²·Dm/Km − 1 read back in units of 1/h
    assert f'F_s/(1 + K_T) = {s["f_s"] / (1 + s["k_t"]):.2f} Nm' in text
    assert '(natural frequency 0.4/h)' in text  # √(24·12000/1.8) rad/s · 1 ms
    assert 'F_s/2.82 − 1 = 6.8' in text
    assert 'M = 0.10·Dm/Km' in text
    assert 'The 2 % band of a 20 Nm step is ±0.4 Nm, 5.7 σ' in text
    assert 'never settled here: TDC rigid, ADRC rigid, ADRC elastic' in text
    assert '8236 Nm/rad rigid (0.69·Km)' in text
    assert 'keep an overshoot beyond the 2 % band (TDC 16.9 %, DLR 7.9 %, PID 16.2 %)' in text
    assert 'at the cost of their steady-state error (ADRC 3.38 Nm)' in text
    # PD-ADRC's torque loop on the foam: s² + wc(1 + K_s·kd)s + K_s·wc·kp
    ks = s['km'] * 596.0 / (s['km'] + 596.0)
    wn = math.sqrt(ks * s['wc'] * s['kp'])
    zeta = s['wc'] * (1 + ks * s['kd']) / (2 * wn)
    assert f'ω_n = {wn:.1f} rad/s, ζ = {zeta:.2f}' in text
    lag = math.atan2(2 * zeta * wn * 2 * math.pi, wn * wn - (2 * math.pi) ** 2) / (2 * math.pi)
    assert f'lags a 1 Hz sine by {1e3 * lag:.0f} ms (measured: 77 ms)' in text
    assert 'DLR and PID feed the desired torque straight through' in text
    # TDC: ω_n = √K_P, a quarter period exactly at ω_n = 2πf
    assert 'ω_n = √K_P = 30 rad/s (0.03/h) and ζ = K_D/(2ω_n) = 1.00' in text
    assert 'a quarter period (250 ms) takes ω_n = 2π·1 Hz = 6.3 rad/s, 0.21 of this one' in text
    assert 'k_e = 5000 N/m' in text and '(joint 6 here: F_s = 6 Nm)' in text
    assert "(here: TDC, ADRC)" in text
    # their held-link model against each task joint's spring mode with the link free
    inertia = calibration.link_inertias(s['start'])
    modes = []
    for joint, (dm, km) in (('joint2', s['joint2']), ('joint4', (s['dm'], s['km'])),
                            ('joint6', s['joint6'])):
        jl = inertia[int(joint[-1]) - 1]
        modes.append(f'joint {joint[-1]} {math.sqrt(km * (1 / dm + 1 / jl)):.0f} rad/s against '
                     f'{math.sqrt(km / dm):.0f}')
    assert 'moves the spring mode to √(Km(1/Dm + 1/J_l)): ' + ', '.join(modes) + ' (' in text
    assert 'joint 6 450 rad/s against 133' in text  # the shipped wrist and tool
    assert '## Table 2: impedance control, polishing stroke on the foam (f_zd = −20 N)' in text


def test_a_nominal_environment_is_reported_with_its_stiffness():
    result = synthetic('A')
    for run in result.runs:
        run.params['hardware']['environment.stiffness'] = 0.0
    text = narrative.markdown(result, [])
    k_e = arm_world.ENVIRONMENTS['elastic'][0]
    assert f'(k_e = {k_e:g} N/m, the nominal of its type)' in text


@pytest.mark.parametrize('controller', ['dlr', 'tdc'])
def test_a_law_that_did_not_run_leaves_out_its_explanation(controller):
    result = synthetic('A')
    result.runs = [r for r in result.runs if r.case.controller != controller]
    result.controllers = tuple(c for c in CONTROLLERS if c != controller)
    text = narrative.markdown(result, [])
    assert {'dlr': 'DLR has no integral action', 'tdc': 'TDC compensates'}[controller] \
        not in text
    assert {'dlr': 'DLR tracks well here', 'tdc': "TDC's error dynamics"}[controller] \
        not in text
    assert 'Why PD-ADRC is not the best tracker here' in text


def _with_delayed_loop(result: BenchResult) -> BenchResult:
    """``result`` plus PD-ADRC's runs under the longer I/O delay: rigid never settles, elastic
    settles in 300 ms."""
    s = SETUP['A']
    for key, experiment, settling in (('rigid', 'torque_step_rigid', None),
                                      ('elastic', 'torque_step_elastic', 300.0)):
        step = {'rise_time_ms': 50.0, 'overshoot_pct': 2.0, 'settling_time_ms': settling,
                'ess_nm': 0.07, 'friction_reduction_pct': 99.7, 'n_steps': s['n_steps']}
        run = _run('table1', experiment, key, 'pd_adrc', s, 'step', step)
        case = dataclasses.replace(run.case, key=f'{key}_io_delay_{DELAYED_LOOP_CYCLES}',
                                   sets=(DELAYED_LOOP,), variant=True)
        result.runs.append(dataclasses.replace(run, case=case))
    return result


def test_the_targets_of_every_law_come_from_the_runs():
    rows = {label: (here, status)
            for label, here, status in targets.law_target_status(synthetic('A'))}
    contact = 'keeps the contact: mean \\|F_z error\\| ≤ '
    assert rows[f'TDC {contact}25.2 N'] == ('240.30 N', 'missed')  # 3 × 8.41
    assert rows[f'DLR {contact}3.9 N'] == ('1.14 N', 'met')
    assert rows[f'ADRC {contact}5.28 N'] == ('110.87 N', 'missed')
    assert rows[f'PID {contact}10 N'] == ('0.22 N', 'met')
    assert f'PD-ADRC {contact}1.26 N' not in rows  # its own target is the paper's 0.42 N
    assert rows["Fig. 11, 1 Hz: PD-ADRC's RMS ≤ DLR's"] == ('7.24 vs 2.15 Nm', 'missed')
    assert rows["Fig. 11, 1 Hz: ADRC's RMS ≤ 1.5× PD-ADRC's"] == ('20.73 vs 7.24 Nm', 'missed')
    assert rows['PD-ADRC has the lowest e_ss, rigid'] == ('lowest: PD-ADRC', 'met')
    # within 3× either way: 7× better than the paper is as far off as 7× worse
    assert rows["DLR e_ss within 3× of the paper's, rigid"] == ('0.082 vs 0.58 Nm', 'missed')
    assert rows["TDC e_ss within 3× of the paper's, rigid"] == ('2.189 vs 0.42 Nm', 'missed')
    assert rows["DLR e_ss within 3× of the paper's, elastic"] == ('0.087 vs 2.82 Nm', 'missed')
    assert rows["ADRC e_ss within 3× of the paper's, rigid"] == ('2.036 vs 0.22 Nm', 'missed')
    assert rows['PD-ADRC settles with io_delay_cycles = 2, rigid'] == ('t_s – ms', 'not run')
    delayed = {label: (here, status) for label, here, status in
               targets.law_target_status(_with_delayed_loop(synthetic('A')))}
    assert delayed['PD-ADRC settles with io_delay_cycles = 2, rigid'] == ('t_s ∞ ms', 'missed')
    assert delayed['PD-ADRC settles with io_delay_cycles = 2, elastic'] == ('t_s 300 ms', 'met')


def test_the_loop_section_reports_the_longer_delay():
    text = narrative.markdown(_with_delayed_loop(synthetic('A')), [])
    assert '| PD-ADRC | rigid | io_delay_cycles = 2 | 50.0 | 2.0 | ∞ | 0.070 |' in text
    assert ('With io_delay_cycles = 2: PD-ADRC rigid never settles; PD-ADRC elastic settles '
            'in 300 ms.') in text
    assert '| PD-ADRC keeps the contact' not in text
    assert '| TDC keeps the contact: mean \\|F_z error\\| ≤ 25.2 N | 240.30 N | missed |' in text
