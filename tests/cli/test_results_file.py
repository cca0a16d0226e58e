"""A study's results file (ecat_arm.distributed.ResultsFile): a row counts once its line is
whole, a failed point runs again, floats come back exactly, another study's file is refused."""
from __future__ import annotations

import math

import pytest

from ecat_arm.distributed import Point, ResultsFile, RunSpec, metric

COLUMNS = ['key', 'point', 'seed', 'a.b', 'step.ess_nm', 'wall_s', 'error']


def _row(key: str, ess: float, error: str = '') -> dict[str, object]:
    return {'key': key, 'point': 0, 'seed': 1, 'a.b': '2', 'step.ess_nm': ess, 'wall_s': 0.5,
            'error': error}


def test_a_half_written_last_line_is_dropped_and_the_next_row_is_whole(tmp_path) -> None:
    path = tmp_path / 'results.csv'
    results = ResultsFile(path, COLUMNS)
    results.append(_row('k1', 0.1 + 0.2))
    results.append(_row('k2', 1 / 3))
    results.close()
    text = path.read_text()
    path.write_text(text[:-9])  # killed in the middle of the second row
    again = ResultsFile(path, COLUMNS)
    assert set(again.rows) == {'k1'}
    assert float(again.rows['k1']['step.ess_nm']) == 0.1 + 0.2  # exactly
    again.append(_row('k2', 1 / 3))
    again.close()
    final = ResultsFile(path, COLUMNS)
    assert set(final.rows) == {'k1', 'k2'} and float(final.rows['k2']['step.ess_nm']) == 1 / 3
    final.close()


def test_a_failed_point_is_not_done_and_its_new_row_wins(tmp_path) -> None:
    path = tmp_path / 'results.csv'
    results = ResultsFile(path, COLUMNS)
    results.append(_row('k1', math.nan, error='worker died'))
    assert not results.done('k1')
    results.append(_row('k1', 0.25))
    assert results.done('k1')
    results.close()
    reread = ResultsFile(path, COLUMNS)
    assert reread.done('k1') and float(reread.rows['k1']['step.ess_nm']) == 0.25
    reread.close()


def test_another_studys_file_is_refused(tmp_path) -> None:
    path = tmp_path / 'results.csv'
    ResultsFile(path, COLUMNS).close()
    with pytest.raises(ValueError, match='another study'):
        ResultsFile(path, [*COLUMNS[:3], 'c.d', *COLUMNS[4:]])


def test_keys_follow_the_run_definition() -> None:
    spec = RunSpec('torque_step_rigid', 'pd_adrc', 1.0, ('x.y=1', 'x.y=2'), 'ctx')
    point = Point(0, ('a.b=1',), 5)
    assert point.key(spec) == Point(3, ('a.b=1',), 5).key(spec)  # the index is no part of it
    different = [RunSpec('torque_step_rigid', 'pd_adrc', 1.0, ('x.y=2', 'x.y=1'), 'ctx'),
                 RunSpec('torque_step_rigid', 'pd_adrc', 1.0, ('x.y=1', 'x.y=2'), 'other'),
                 RunSpec('torque_step_rigid', 'adrc', 1.0, ('x.y=1', 'x.y=2'), 'ctx')]
    assert len({point.key(s) for s in [spec, *different]}) == 4
    assert Point(0, ('a.b=1',), 6).key(spec) != point.key(spec)


def test_metrics_that_are_not_finite_are_nan() -> None:
    metrics = {'step': {'ess_nm': math.inf, 'n_steps': 3, 'ok': True}}
    assert math.isnan(metric(metrics, 'step.ess_nm')) and metric(metrics, 'step.n_steps') == 3
    assert math.isnan(metric(metrics, 'step.ok')) and math.isnan(metric(metrics, 'x.y'))
