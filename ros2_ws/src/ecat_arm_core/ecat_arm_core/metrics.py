"""Performance metrics of the paper's experiments (§5.1 Table 1, Fig. 11; §5.2 Table 2).

Step response (square-wave torque reference, Table 1), per step, with python-control's
``step_info`` definitions applied to the step with its initial value subtracted
(``y - y0``, final value ``yfinal = r - y0``, time from the step instant):

- rise time ``t_r``: first time ``y`` reaches 90 % of ``yfinal`` minus first time it reaches 10 %
- overshoot ``M_p = 100 (max(sgn*y) - |yfinal|) / |yfinal|`` (0 if never above)
- settling time ``t_s``: time of the first sample after the last one outside the band
  ``|y/yfinal - 1| >= 0.02``
- steady-state error ``e_ss``: mean ``|r - y|`` over the last ``tail_fraction`` of the step
- friction reduction ``1 - e_ss/F_s`` (``F_s`` the joint's static friction, as in the paper's
  "reduces the effective friction by more than 99 %").

``y0`` is the mean response over ``initial_window`` before the step (one noisy sample would
shift every level). A step whose response never reaches a level has NaN for that metric, a
step that never settles inside its segment has ``inf`` settling time.

Noise-robust forms (the targets stay on the per-step mean): the **ensemble mean** of like steps
(the same initial and final reference levels, e.g. every 5 -> 25 Nm step) aligned at their step
instants, truncated to the shortest and averaged sample by sample, has the noise of one step
divided by sqrt(number of steps); its metrics are averaged over the kinds of step. The **worst
step** is the largest value of each metric over the steps.

Tracking (harmonic reference, Fig. 11): RMS of ``r - y`` and the lag of ``y`` behind ``r`` at the
peak of their cross-correlation (sub-sample by a parabola through the peak).

Polishing (impedance control, Table 2): maximum and mean absolute error of ``F_z`` against
``f_zd``, of ``x`` against ``x_r`` and of ``v_x`` against ``dx_r/dt``, the velocities by central
differences over ``velocity_window``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

#: Defaults of the analysis: the settling band ``|y/yfinal - 1| < SETTLING_THRESHOLD``, the
#: part of each step averaged for e_ss, the width of the velocity differentiator [s].
SETTLING_THRESHOLD = 0.02
TAIL_FRACTION = 0.5
VELOCITY_WINDOW = 0.02


@dataclass(frozen=True)
class StepResponse:
    """Metrics of one step (times in s)."""

    t_step: float
    initial: float
    setpoint: float
    rise_time: float
    overshoot_pct: float
    settling_time: float
    ess: float


@dataclass(frozen=True)
class StepMetrics:
    """Means over the steps (NaN/inf propagate as in :class:`StepResponse`), and the steps."""

    rise_time: float
    overshoot_pct: float
    settling_time: float
    ess: float
    friction_reduction_pct: float | None
    steps: tuple[StepResponse, ...]


@dataclass(frozen=True)
class TrackingMetrics:
    rms: float
    lag: float


@dataclass(frozen=True)
class PolishingMetrics:
    fz_max: float
    fz_mean: float
    x_max: float
    x_mean: float
    vx_max: float
    vx_mean: float


def _check_series(t: np.ndarray, *signals: np.ndarray) -> None:
    if t.ndim != 1 or t.size < 3:
        raise ValueError(f'need a 1-D time series of at least 3 samples, got shape {t.shape}')
    for s in signals:
        if s.shape != t.shape:
            raise ValueError(f'signal of shape {s.shape} does not match time of shape {t.shape}')
        if not np.all(np.isfinite(s)):
            raise ValueError('signal contains NaN or inf')
    if not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0):
        raise ValueError('time must be finite and strictly increasing')


def step_info(t: np.ndarray, y: np.ndarray, yfinal: float,
              settling_threshold: float = SETTLING_THRESHOLD,
              rise_limits: tuple[float, float] = (0.1, 0.9)) -> tuple[float, float, float]:
    """(rise time, overshoot %, settling time) of response ``y`` at times ``t`` (t[0] = step
    instant) toward ``yfinal``, exactly as ``control.step_info(y, t, yfinal=...)`` computes them
    (rise time NaN instead of an IndexError when a level is never reached)."""
    if yfinal == 0 or not math.isfinite(yfinal):
        raise ValueError(f'final value must be finite and non-zero, got {yfinal}')
    sgn = math.copysign(1.0, yfinal)
    lower = np.flatnonzero(sgn * (y - rise_limits[0] * yfinal) >= 0)
    upper = np.flatnonzero(sgn * (y - rise_limits[1] * yfinal) >= 0)
    rise = float(t[upper[0]] - t[lower[0]]) if lower.size and upper.size else math.nan
    outside = np.flatnonzero(np.abs(y / yfinal - 1) >= settling_threshold)
    settled = 0 if outside.size == 0 else int(outside[-1]) + 1
    settling = float(t[settled]) if settled < t.size else math.inf
    peak_excess = abs(float(np.max(sgn * y))) - abs(yfinal)
    overshoot = abs(100.0 * peak_excess / yfinal) if peak_excess > 0 else 0.0
    return rise, overshoot, settling


def step_changes(r: np.ndarray, tolerance: float | None = None) -> np.ndarray:
    """Indices k where the piecewise-constant reference changes (r[k] != r[k-1])."""
    if tolerance is None:
        tolerance = 1e-9 * max(1.0, float(np.max(np.abs(r))))
    return np.flatnonzero(np.abs(np.diff(r)) > tolerance) + 1


def step_metrics(t: np.ndarray, y: np.ndarray, r: np.ndarray, *,
                 static_friction: float | None = None, tail_fraction: float = TAIL_FRACTION,
                 settling_threshold: float = SETTLING_THRESHOLD, initial_window: float = 0.01,
                 min_step_fraction: float = 0.9) -> StepMetrics:
    """Metrics of every step of reference ``r`` (sampled with ``y`` at ``t``), averaged.

    A step runs from a change of ``r`` to the next change; the last one, cut by the end of
    the data, counts only if it lasts ``min_step_fraction`` of the median step (or is the only
    one). Raises ValueError when ``r`` never changes."""
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    r = np.asarray(r, dtype=float)
    _check_series(t, y, r)
    if not 0.0 < tail_fraction <= 1.0:
        raise ValueError(f'tail_fraction must be in (0, 1], got {tail_fraction}')
    if static_friction is not None and not static_friction > 0:
        raise ValueError(f'static friction must be positive, got {static_friction}')
    changes = step_changes(r)
    if changes.size == 0:
        raise ValueError('the reference never changes: no step to measure')
    bounds = list(zip(changes, list(changes[1:]) + [t.size]))
    durations = [t[b - 1] - t[a] for a, b in bounds]
    closed = durations[:-1]
    if closed and durations[-1] < min_step_fraction * float(np.median(closed)):
        bounds = bounds[:-1]
    steps = []
    for a, b in bounds:
        window = np.flatnonzero(t[:a] >= t[a] - initial_window)
        y0 = float(np.mean(y[window])) if window.size else float(y[a - 1])
        step = _one_step(t[a:b] - t[a], y[a:b], float(r[a]), y0, float(t[a]), tail_fraction,
                         settling_threshold)
        if step is not None:
            steps.append(step)
    if not steps:
        raise ValueError('no complete step in the data')
    return _mean_of(steps, static_friction)


def _one_step(ts: np.ndarray, ys: np.ndarray, setpoint: float, y0: float, t_step: float,
              tail_fraction: float, settling_threshold: float) -> StepResponse | None:
    """The metrics of the response ``ys`` (times ``ts`` from the step) from ``y0`` toward
    ``setpoint``; None when there is no step in the response's frame."""
    if setpoint == y0:
        return None
    rise, overshoot, settling = step_info(ts, ys - y0, setpoint - y0, settling_threshold)
    tail = ts >= ts[-1] * (1.0 - tail_fraction)
    ess = float(np.mean(np.abs(setpoint - ys[tail])))
    return StepResponse(t_step, y0, setpoint, rise, overshoot, settling, ess)


def _mean_of(steps: list[StepResponse], static_friction: float | None) -> StepMetrics:
    ess = float(np.mean([s.ess for s in steps]))
    return StepMetrics(
        rise_time=float(np.mean([s.rise_time for s in steps])),
        overshoot_pct=float(np.mean([s.overshoot_pct for s in steps])),
        settling_time=float(np.mean([s.settling_time for s in steps])),
        ess=ess,
        friction_reduction_pct=(None if static_friction is None
                                else 100.0 * (1.0 - ess / static_friction)),
        steps=tuple(steps))



def ensemble_step_metrics(t: np.ndarray, y: np.ndarray, r: np.ndarray, *,
                          static_friction: float | None = None,
                          tail_fraction: float = TAIL_FRACTION,
                          settling_threshold: float = SETTLING_THRESHOLD,
                          initial_window: float = 0.01,
                          min_step_fraction: float = 0.9) -> StepMetrics:
    """Metrics of the ensemble mean of like steps (module docstring), averaged over the kinds of
    step; ``steps`` holds one mean response per kind. The steps are those
    :func:`step_metrics` measures (same arguments)."""
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    r = np.asarray(r, dtype=float)
    per_step = step_metrics(t, y, r, static_friction=static_friction,
                            tail_fraction=tail_fraction, settling_threshold=settling_threshold,
                            initial_window=initial_window, min_step_fraction=min_step_fraction)
    starts = {s.t_step: s for s in per_step.steps}
    changes = step_changes(r)
    ends = dict(zip(changes.tolist(), list(changes[1:].tolist()) + [t.size]))
    kinds: dict[tuple[float, float], list[tuple[int, int, float]]] = {}
    for a in changes.tolist():
        step = starts.get(float(t[a]))
        if step is not None:
            previous = float(r[a - 1])
            kinds.setdefault((previous, step.setpoint), []).append((a, ends[a], step.initial))
    means = []
    for (_previous, setpoint), members in kinds.items():
        length = min(b - a for a, b, _ in members)
        ts = t[members[0][0]:members[0][0] + length] - t[members[0][0]]
        ys = np.mean([y[a:a + length] for a, _b, _y0 in members], axis=0)
        y0 = float(np.mean([y0 for _a, _b, y0 in members]))
        step = _one_step(ts, ys, setpoint, y0, float(t[members[0][0]]), tail_fraction,
                         settling_threshold)
        if step is not None:
            means.append(step)
    return _mean_of(means, static_friction)


def worst_step(metrics: StepMetrics) -> StepResponse:
    """The largest rise time, overshoot, settling time and e_ss over the steps (each its own
    worst; a NaN rise time, a level never reached, counts as the worst)."""
    steps = metrics.steps

    def worst(values: list[float]) -> float:
        return math.nan if any(math.isnan(v) for v in values) else max(values)

    return StepResponse(
        math.nan, math.nan, math.nan, worst([s.rise_time for s in steps]),
        worst([s.overshoot_pct for s in steps]), worst([s.settling_time for s in steps]),
        worst([s.ess for s in steps]))

def tracking_metrics(t: np.ndarray, y: np.ndarray, r: np.ndarray,
                     max_lag: float = 1.0) -> TrackingMetrics:
    """RMS error ``sqrt(mean((r - y)^2))`` and the lag of ``y`` behind ``r`` (s, positive when
    ``y`` is late) maximising the correlation of ``y(t + lag)`` with ``r(t)`` on a uniform grid,
    searched within ``±max_lag`` (at most half the record)."""
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    r = np.asarray(r, dtype=float)
    _check_series(t, y, r)
    if not max_lag > 0:
        raise ValueError(f'max_lag must be positive, got {max_lag}')
    rms = float(np.sqrt(np.mean((r - y) ** 2)))
    dt = float(np.median(np.diff(t)))
    grid = np.arange(t[0], t[-1] + 0.5 * dt, dt)
    yu = np.interp(grid, t, y)
    ru = np.interp(grid, t, r)
    n = grid.size
    max_shift = min(int(round(max_lag / dt)), n // 2)
    size = 1 << int(math.ceil(math.log2(2 * n)))
    cross = np.fft.irfft(np.fft.rfft(yu, size) * np.conj(np.fft.rfft(ru, size)), size)
    shifts = np.arange(-max_shift, max_shift + 1)
    corr = _overlap_correlation(yu, ru, shifts, cross[shifts % size])
    k = int(np.argmax(corr))
    offset = 0.0
    if 0 < k < corr.size - 1:
        c0, c1, c2 = corr[k - 1], corr[k], corr[k + 1]
        denominator = c0 - 2 * c1 + c2
        if denominator < 0:
            offset = 0.5 * (c0 - c2) / denominator
    return TrackingMetrics(rms=rms, lag=float((shifts[k] + offset) * dt))


def _overlap_correlation(y: np.ndarray, r: np.ndarray, shifts: np.ndarray,
                         cross: np.ndarray) -> np.ndarray:
    """Pearson correlation of ``y[k + s]`` with ``r[k]`` over their overlap, for each shift
    ``s``; ``cross`` holds ``sum_k y[k + s] r[k]``. Exactly 1 at the true delay of a delayed
    copy, whatever the record length (a plain correlation sum is biased toward zero lag)."""
    n = y.size
    cy = np.concatenate(([0.0], np.cumsum(y)))
    cyy = np.concatenate(([0.0], np.cumsum(y * y)))
    cr = np.concatenate(([0.0], np.cumsum(r)))
    crr = np.concatenate(([0.0], np.cumsum(r * r)))
    y_lo = np.maximum(shifts, 0)
    y_hi = np.minimum(n, n + shifts)
    r_lo = np.maximum(-shifts, 0)
    r_hi = np.minimum(n, n - shifts)
    m = (y_hi - y_lo).astype(float)
    sy, syy = cy[y_hi] - cy[y_lo], cyy[y_hi] - cyy[y_lo]
    sr, srr = cr[r_hi] - cr[r_lo], crr[r_hi] - crr[r_lo]
    covariance = cross - sy * sr / m
    variance = np.maximum((syy - sy * sy / m) * (srr - sr * sr / m), 1e-300)
    return covariance / np.sqrt(variance)


def central_velocity(t: np.ndarray, x: np.ndarray, window: float) -> np.ndarray:
    """``(x[k+w] - x[k-w]) / (t[k+w] - t[k-w])`` with ``2w`` samples ≈ ``window`` (one-sided at
    the ends); smooths encoder quantisation as a differentiating filter of that width."""
    t = np.asarray(t, dtype=float)
    x = np.asarray(x, dtype=float)
    dt = float(np.median(np.diff(t)))
    w = max(1, int(round(window / (2 * dt))))
    idx = np.arange(t.size)
    hi = np.minimum(idx + w, t.size - 1)
    lo = np.maximum(idx - w, 0)
    return (x[hi] - x[lo]) / (t[hi] - t[lo])


def polishing_metrics(t_force: np.ndarray, fz: np.ndarray, fz_desired: float,
                      t_pose: np.ndarray, x: np.ndarray, x_ref: np.ndarray,
                      velocity_window: float = VELOCITY_WINDOW) -> PolishingMetrics:
    """Max and mean absolute errors of F_z vs ``fz_desired``, x vs x_r and v_x vs dx_r/dt,
    in the units given (the report converts m to mm)."""
    t_force = np.asarray(t_force, dtype=float)
    fz = np.asarray(fz, dtype=float)
    t_pose = np.asarray(t_pose, dtype=float)
    x = np.asarray(x, dtype=float)
    x_ref = np.asarray(x_ref, dtype=float)
    _check_series(t_force, fz)
    _check_series(t_pose, x, x_ref)
    if not math.isfinite(fz_desired):
        raise ValueError(f'desired force must be finite, got {fz_desired}')
    f_err = np.abs(fz - fz_desired)
    x_err = np.abs(x - x_ref)
    v_err = np.abs(central_velocity(t_pose, x, velocity_window)
                   - central_velocity(t_pose, x_ref, velocity_window))
    return PolishingMetrics(
        fz_max=float(f_err.max()), fz_mean=float(f_err.mean()),
        x_max=float(x_err.max()), x_mean=float(x_err.mean()),
        vx_max=float(v_err.max()), vx_mean=float(v_err.mean()))


def hold_at(t_ref: np.ndarray, r: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Reference ``r`` (stamped ``t_ref``) held from each stamp to the next, sampled at ``t``;
    before the first stamp the first value."""
    t_ref = np.asarray(t_ref, dtype=float)
    idx = np.searchsorted(t_ref, np.asarray(t, dtype=float), side='right') - 1
    return np.asarray(r, dtype=float)[np.clip(idx, 0, len(t_ref) - 1)]
