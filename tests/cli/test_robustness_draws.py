"""A robustness study's draws (ecat_arm.analysis.robustness): seeded per sample, one draw for the
targets of one --vary, factors of the run's value, and the yield and worst case of its rows."""
from __future__ import annotations

import math

import pytest

from ecat_arm.analysis.robustness import (
    Target,
    parse_target,
    parse_variation,
    reproduce_command,
    sample,
    study_yield,
    worst,
)

VARY = [parse_variation('a.f,a.s=factor:uniform:0.7:1.3'),
        parse_variation('b.k=loguniform:1e3:1e6'), parse_variation('b.d=choice:1,2'),
        parse_variation('c.x=normal:5:0')]
BASE = {'a.f': 15.0, 'a.s': 22.0}


def test_a_sample_depends_on_the_seed_and_its_index_only() -> None:
    first = [sample(VARY, 7, i, BASE) for i in range(50)]
    assert first == [sample(VARY, 7, i, BASE) for i in range(50)]
    assert sample(VARY, 7, 20, BASE) == first[20]            # not on how many are drawn
    assert sample(VARY, 8, 20, BASE) != first[20]
    assert len({tuple(s) for s in first}) == 50


def test_draws_stay_in_their_distribution_and_shared_draws_are_shared() -> None:
    for i in range(200):
        values = dict(s.split('=', 1) for s in sample(VARY, 1, i, BASE))
        factor = float(values['a.f']) / 15.0
        assert 0.7 <= factor <= 1.3
        assert float(values['a.s']) == pytest.approx(22.0 * factor, rel=1e-14)
        assert 1e3 <= float(values['b.k']) <= 1e6
        assert values['b.d'] in ('1', '2')
        assert float(values['c.x']) == 5.0  # sigma 0
    draws = [float(dict(s.split('=', 1) for s in sample(VARY, 1, i, BASE))['b.k'])
             for i in range(2000)]
    # log-uniform: as many draws in each decade
    decades = [sum(10 ** d <= x < 10 ** (d + 1) for x in draws) for d in (3, 4, 5)]
    assert all(abs(n - 2000 / 3) < 120 for n in decades), decades


@pytest.mark.parametrize('text', ['x=uniform:1:2', 'a.b=uniform:2:1', 'a.b=uniform:1',
                                  'a.b=loguniform:-1:2', 'a.b=normal:0:-1', 'a.b=choice:',
                                  'a.b=beta:1:2', 'a.b=factor:choice:x,y', 'a.b=uniform:1:inf'])
def test_bad_variations(text) -> None:
    with pytest.raises(ValueError):
        parse_variation(text)


def test_yield_worst_and_the_command() -> None:
    targets = [parse_target('step.ess_nm<=0.1'), parse_target('step.friction_reduction_pct>=99')]
    assert targets[0] == Target('step.ess_nm', False, 0.1)
    rows = [{'step.ess_nm': '0.05', 'step.friction_reduction_pct': '99.5', 'seed': 1,
             'point': 0, 'b.k': '1e4'},
            {'step.ess_nm': '0.2', 'step.friction_reduction_pct': '99.5', 'seed': 2,
             'point': 1, 'b.k': '2e4'},
            {'step.ess_nm': '', 'step.friction_reduction_pct': '', 'seed': 3, 'point': 2,
             'b.k': '3e4'}]
    assert study_yield(rows, targets) == pytest.approx(1 / 3)
    assert worst(rows, 'step.ess_nm')['point'] == 2      # not computed: worst of all
    assert worst(rows[:2], 'step.ess_nm')['point'] == 1
    assert math.isnan(study_yield([], targets))
    assert reproduce_command('torque_step_rigid', 'pd_adrc', 2.0, rows[1], ['x.y=1'], ['b.k']) \
        == ('ecat-arm run torque_step_rigid --controller pd_adrc --duration 2 --seed 2 '
            '--set x.y=1 --set b.k=2e4')
    with pytest.raises(ValueError):
        parse_target('step.ess_nm<0.1')
