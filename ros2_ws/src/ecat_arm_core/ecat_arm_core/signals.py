"""Reference signals of the experiments, as pure functions of time (scalars or numpy arrays).

Joint torque references (paper §5.1): a square wave between ``low`` and ``high`` (5 <-> 25 Nm,
period 2 s, Fig. 9-10), a sine ``offset + amplitude*sin(2*pi*f*(t - t0))`` (25 +/- 20 Nm at
0.1 and 1 Hz, Fig. 11), a step, a linear chirp and a constant. Before ``start_time`` t0 every
signal holds its initial value (``low`` for square/step, ``offset`` otherwise), so a run starts
at rest.

The polishing motion (paper §5.2): 100 mm forth and back along x in about 24 s. Each leg is a
smoothed trapezoid: the velocity rises along a raised cosine over ``ramp_time`` T_r, cruises at
v_max = d / (T_l - T_r) and falls symmetrically (leg duration T_l = duration / 2), so position,
velocity and acceleration are continuous and the acceleration starts and ends at zero.

``REFERENCE_PARAMETERS`` are the parameters of the ``reference`` node, and
:func:`torque_reference` turns a validated set of them into a function of t,
:func:`torque_reference_rate` into its exact derivative (0 across the jumps of square and step:
a jump has no finite rate to feed forward).
"""
from __future__ import annotations

import math
from collections.abc import Callable, Mapping

import numpy as np

from ecat_arm_core.parameters import ParamSpec, Value, joint_names

WAVEFORMS = ('square', 'sine', 'step', 'chirp', 'constant')

ArrayLike = float | np.ndarray


def _out(x: np.ndarray) -> ArrayLike:
    return float(x) if x.ndim == 0 else x


def square_wave(t: ArrayLike, low: float, high: float, period: float,
                start_time: float = 0.0) -> ArrayLike:
    """``high`` for the first half of each period from ``start_time`` on, ``low`` otherwise."""
    if period <= 0.0:
        raise ValueError(f'square wave period must be positive, got {period}')
    tau = np.asarray(t, dtype=float) - start_time
    phase = np.mod(tau, period)
    return _out(np.where((tau >= 0.0) & (phase < 0.5 * period), high, low).astype(float))


def sine_wave(t: ArrayLike, offset: float, amplitude: float, frequency: float,
              start_time: float = 0.0) -> ArrayLike:
    """``offset + amplitude*sin(2*pi*frequency*(t - start_time))`` from ``start_time`` on."""
    tau = np.asarray(t, dtype=float) - start_time
    value = offset + amplitude * np.sin(2.0 * np.pi * frequency * np.maximum(tau, 0.0))
    return _out(np.where(tau >= 0.0, value, offset))


def step(t: ArrayLike, low: float, high: float, start_time: float = 0.0) -> ArrayLike:
    """``low`` before ``start_time``, ``high`` from then on."""
    tau = np.asarray(t, dtype=float) - start_time
    return _out(np.where(tau >= 0.0, high, low).astype(float))


def chirp(t: ArrayLike, offset: float, amplitude: float, f_start: float, f_end: float,
          duration: float, start_time: float = 0.0) -> ArrayLike:
    """Linear chirp: instantaneous frequency f_start -> f_end over ``duration``, phase
    ``2*pi*(f_start*tau + (f_end - f_start)*tau^2/(2*duration))``; after ``duration`` it keeps
    going at f_end (phase continuous)."""
    if duration <= 0.0:
        raise ValueError(f'chirp duration must be positive, got {duration}')
    tau = np.maximum(np.asarray(t, dtype=float) - start_time, 0.0)
    sweep = np.minimum(tau, duration)
    phase = f_start * sweep + 0.5 * (f_end - f_start) * sweep ** 2 / duration \
        + f_end * (tau - sweep)
    value = offset + amplitude * np.sin(2.0 * np.pi * phase)
    return _out(np.where(np.asarray(t, dtype=float) >= start_time, value, offset))


def smooth_trapezoid(t: ArrayLike, distance: float, duration: float,
                     ramp_time: float) -> tuple[ArrayLike, ArrayLike, ArrayLike]:
    """Position, velocity and acceleration of a rest-to-rest move of ``distance`` in
    ``duration`` with raised-cosine ramps of ``ramp_time`` (0 before, ``distance`` after).

    Ramp up: v = v_max*(1 - cos(pi*tau/T_r))/2, a = v_max*pi/(2*T_r)*sin(pi*tau/T_r);
    v_max = distance / (duration - T_r); needs 0 < 2*T_r <= duration.
    """
    if duration <= 0.0 or ramp_time <= 0.0 or 2.0 * ramp_time > duration:
        raise ValueError(f'need 0 < 2*ramp_time <= duration, got ramp_time={ramp_time}, '
                         f'duration={duration}')
    if np.ndim(t) == 0:
        return _smooth_trapezoid_scalar(float(t), distance, duration, ramp_time)
    tt = np.clip(np.asarray(t, dtype=float), 0.0, duration)
    v_max = distance / (duration - ramp_time)
    w = np.pi / ramp_time
    # Position of the ramp-up part after tau seconds, and its total.
    def ramp_s(tau: np.ndarray) -> np.ndarray:
        return v_max * (0.5 * tau - np.sin(w * tau) / (2.0 * w))

    up = tt < ramp_time
    down = tt > duration - ramp_time
    tau_down = duration - tt
    s = np.where(up, ramp_s(tt),
                 np.where(down, distance - ramp_s(tau_down),
                          0.5 * v_max * ramp_time + v_max * (tt - ramp_time)))
    v = np.where(up, 0.5 * v_max * (1.0 - np.cos(w * tt)),
                 np.where(down, 0.5 * v_max * (1.0 - np.cos(w * tau_down)), v_max))
    a = np.where(up, 0.5 * v_max * w * np.sin(w * tt),
                 np.where(down, -0.5 * v_max * w * np.sin(w * tau_down), 0.0))
    inside = (np.asarray(t, dtype=float) > 0.0) & (np.asarray(t, dtype=float) < duration)
    return _out(s), _out(np.where(inside, v, 0.0)), _out(np.where(inside, a, 0.0))


def _smooth_trapezoid_scalar(t: float, distance: float, duration: float,
                             ramp_time: float) -> tuple[float, float, float]:
    """:func:`smooth_trapezoid` for one time (the per-cycle path: ~50x cheaper than numpy)."""
    if t <= 0.0:
        return 0.0, 0.0, 0.0
    if t >= duration:
        return distance, 0.0, 0.0
    v_max = distance / (duration - ramp_time)
    w = math.pi / ramp_time
    if t < ramp_time:
        return (v_max * (0.5 * t - math.sin(w * t) / (2.0 * w)),
                0.5 * v_max * (1.0 - math.cos(w * t)), 0.5 * v_max * w * math.sin(w * t))
    if t > duration - ramp_time:
        tau = duration - t
        return (distance - v_max * (0.5 * tau - math.sin(w * tau) / (2.0 * w)),
                0.5 * v_max * (1.0 - math.cos(w * tau)), -0.5 * v_max * w * math.sin(w * tau))
    return 0.5 * v_max * ramp_time + v_max * (t - ramp_time), v_max, 0.0


def polishing_trajectory(t: ArrayLike, amplitude: float = 0.1, duration: float = 24.0,
                         ramp_time: float = 2.0,
                         start_time: float = 0.0) -> tuple[ArrayLike, ArrayLike, ArrayLike]:
    """Offset s, velocity v, acceleration a of the polishing stroke along x: forth by
    ``amplitude`` in ``duration``/2, back in ``duration``/2 (each leg a smooth trapezoid),
    zero before ``start_time`` and after the stroke."""
    if ramp_time <= 0.0 or 4.0 * ramp_time > duration:
        raise ValueError(f'need 0 < ramp_time <= duration/4, got ramp_time={ramp_time}, '
                         f'duration={duration}')
    leg = 0.5 * duration
    if type(t) is float or np.ndim(t) == 0:  # a float first: np.ndim costs ~2 us per cycle
        tau = float(t) - start_time
        s1, v1, a1 = _smooth_trapezoid_scalar(tau, amplitude, leg, ramp_time)
        s2, v2, a2 = _smooth_trapezoid_scalar(tau - leg, amplitude, leg, ramp_time)
        return s1 - s2, v1 - v2, a1 - a2
    times = np.asarray(t, dtype=float) - start_time
    forth = smooth_trapezoid(times, amplitude, leg, ramp_time)
    back = smooth_trapezoid(times - leg, amplitude, leg, ramp_time)
    return tuple(_out(np.asarray(f) - np.asarray(b))  # type: ignore[return-value]
                 for f, b in zip(forth, back))


REFERENCE_PARAMETERS: tuple[ParamSpec, ...] = (
    ParamSpec('joint', 'joint4', 'joint whose torque is commanded', choices=tuple(joint_names())),
    ParamSpec('waveform', 'square', 'signal shape', choices=WAVEFORMS),
    ParamSpec('low', 5.0, 'square/step: lower level (Nm)', low=-500.0, high=500.0),
    ParamSpec('high', 25.0, 'square/step: upper level (Nm)', low=-500.0, high=500.0),
    ParamSpec('period', 2.0, 'square: period (s)', low=1e-3, high=3600.0),
    ParamSpec('offset', 25.0, 'sine/chirp: mean value; constant: the value (Nm)',
              low=-500.0, high=500.0),
    ParamSpec('amplitude', 20.0, 'sine/chirp: amplitude (Nm)', low=0.0, high=500.0),
    ParamSpec('frequency', 0.1, 'sine: frequency; chirp: start frequency (Hz)',
              low=0.0, high=500.0),
    ParamSpec('frequency_end', 1.0, 'chirp: end frequency (Hz)', low=0.0, high=500.0),
    ParamSpec('sweep_time', 10.0, 'chirp: duration of the frequency sweep (s)',
              low=1e-3, high=3600.0),
    ParamSpec('start_time', 0.0, 'time at which the signal starts (s of /clock)',
              low=0.0, high=1e6),
    ParamSpec('series_stiffness', 0.0, 'K_s_hat (Nm/rad): estimated stiffness of joint spring '
              'and environment in series; v_ff = dtau_d/K_s_hat on the velocity field (0: none)',
              low=0.0, high=1e7),
)


def torque_reference(values: Mapping[str, Value]) -> Callable[[ArrayLike], ArrayLike]:
    """The signal described by reference-node parameter ``values`` (REFERENCE_PARAMETERS
    names; missing ones take their defaults), as a function of t."""
    p: dict[str, Value] = {s.name: s.default for s in REFERENCE_PARAMETERS}
    p.update(values)
    low, high, t0 = float(p['low']), float(p['high']), float(p['start_time'])
    offset, amp = float(p['offset']), float(p['amplitude'])
    freq, period = float(p['frequency']), float(p['period'])
    waveform = p['waveform']
    if waveform == 'square':
        if period <= 0.0:
            raise ValueError(f'period must be positive, got {period}')
        return lambda t: square_wave(t, low, high, period, t0)
    if waveform == 'sine':
        return lambda t: sine_wave(t, offset, amp, freq, t0)
    if waveform == 'step':
        return lambda t: step(t, low, high, t0)
    if waveform == 'chirp':
        f_end, sweep = float(p['frequency_end']), float(p['sweep_time'])
        if sweep <= 0.0:
            raise ValueError(f'sweep_time must be positive, got {sweep}')
        return lambda t: chirp(t, offset, amp, freq, f_end, sweep, t0)
    if waveform == 'constant':
        return lambda t: _out(np.full(np.shape(t), offset))
    raise ValueError(f'waveform must be one of {", ".join(WAVEFORMS)}, got {waveform!r}')


def torque_reference_rate(values: Mapping[str, Value]) -> Callable[[float], float]:
    """The exact time derivative of :func:`torque_reference` for the same ``values``, as a
    function of a scalar t: sine ``2*pi*f*A*cos(2*pi*f*(t - t0))``, the chirp's
    ``2*pi*f_i(t)*A*cos(phase)``; 0 for square, step and constant (piecewise constant)."""
    p: dict[str, Value] = {s.name: s.default for s in REFERENCE_PARAMETERS}
    p.update(values)
    t0, amp = float(p['start_time']), float(p['amplitude'])
    freq = float(p['frequency'])
    if p['waveform'] == 'sine':
        w = 2.0 * math.pi * freq
        return lambda t: w * amp * math.cos(w * (t - t0)) if t >= t0 else 0.0
    if p['waveform'] == 'chirp':
        f_end, sweep = float(p['frequency_end']), float(p['sweep_time'])

        def chirp_rate(t: float) -> float:
            if t < t0:
                return 0.0
            tau = t - t0
            swept = min(tau, sweep)
            phase = freq * swept + 0.5 * (f_end - freq) * swept ** 2 / sweep \
                + f_end * (tau - swept)
            f_now = freq + (f_end - freq) * swept / sweep
            return 2.0 * math.pi * f_now * amp * math.cos(2.0 * math.pi * phase)
        return chirp_rate
    return lambda t: 0.0
