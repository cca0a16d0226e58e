"""The noise-robust step metrics: the ensemble mean of like steps, and the worst step."""
from __future__ import annotations

import math

import numpy as np
import pytest

from ecat_arm_core.metrics import ensemble_step_metrics, step_metrics, worst_step

H = 0.001
TAU = 0.02      # first-order response time constant (s)
STEP = 0.4      # s between reference changes


def _square(levels: list[float], noise: list[float]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A reference through ``levels`` (STEP s each) and a first-order response to it, plus a
    constant offset ``noise[i]`` on the whole of step i (a noise pattern that like steps
    cancel in their mean)."""
    n = int(round(STEP / H))
    t = np.arange(len(levels) * n) * H
    r = np.repeat(levels, n).astype(float)
    y = np.empty_like(r)
    y[0] = r[0]
    a = math.exp(-H / TAU)
    for k in range(1, r.size):
        y[k] = a * y[k - 1] + (1 - a) * r[k]
    for i, offset in enumerate(noise):
        y[i * n + 1:(i + 1) * n + 1] += offset
    return t, y[:t.size], r


def test_like_steps_with_opposite_errors_average_to_the_clean_response() -> None:
    levels = [5.0, 25.0, 5.0, 25.0, 5.0]
    t, y, r = _square(levels, [0.0, 0.3, 0.0, -0.3, 0.0])
    clean = step_metrics(*_square(levels, [0.0] * 5))
    per_step = step_metrics(t, y, r)
    ensemble = ensemble_step_metrics(t, y, r)
    # Two kinds of step (5 -> 25, 25 -> 5): one mean response each.
    assert len(ensemble.steps) == 2
    assert sorted(s.setpoint for s in ensemble.steps) == [5.0, 25.0]
    assert per_step.ess == pytest.approx(0.3 / 2, abs=1e-3)  # two of four steps 0.3 off
    assert ensemble.ess == pytest.approx(clean.ess, abs=1e-9)
    assert ensemble.rise_time == pytest.approx(clean.rise_time, abs=1e-12)


def test_identical_steps_give_the_per_step_metrics() -> None:
    t, y, r = _square([5.0, 25.0, 5.0, 25.0, 5.0], [0.0] * 5)
    per_step, ensemble = step_metrics(t, y, r), ensemble_step_metrics(t, y, r)
    for name in ('rise_time', 'overshoot_pct', 'settling_time', 'ess'):
        assert getattr(ensemble, name) == pytest.approx(getattr(per_step, name), abs=1e-9)


def test_the_worst_step_takes_each_metric_from_its_own_worst_step() -> None:
    t, y, r = _square([5.0, 25.0, 5.0, 25.0, 5.0], [0.0, 0.1, 0.0, 0.5, 0.0])
    m = step_metrics(t, y, r)
    worst = worst_step(m)
    assert worst.ess == max(s.ess for s in m.steps)
    assert worst.ess == pytest.approx(m.steps[2].ess)   # the step with the 0.5 Nm offset
    assert worst.settling_time == max(s.settling_time for s in m.steps)
    assert worst.rise_time == max(s.rise_time for s in m.steps)
