"""Han's time-optimal synthesis function ``fhan`` and the tracking differentiator built on it.

The tracking differentiator (TD, paper eq. 14) follows a noisy signal ``v`` with a discrete
double integrator whose acceleration is bounded by the speed factor ``r0``::

    fh      = fhan(tau_bar - v, dtau_bar, r0, h0)
    tau_bar = tau_bar + h * dtau_bar
    dtau_bar = dtau_bar + h * fh

``tau_bar`` is the filtered signal, ``dtau_bar`` its derivative and ``fh`` its second derivative,
``h`` the sample time and ``h0 >= h`` the filter factor. For small errors (``|y| <= r0*h0**2``) the
TD is linear with a double pole at ``-1/h0`` (for ``h0 = h`` it reaches a constant in two samples);
for large ones it brakes at the acceleration bound ``r0``, so a step of size D is reached in about
the time-optimal ``2*sqrt(D/r0)``.
"""
from __future__ import annotations

import math


def _sign(x: float) -> float:
    return (x > 0.0) - (x < 0.0)


def fhan(x1: float, x2: float, r0: float, h0: float) -> float:
    """Han's discrete time-optimal control of the double integrator (paper eq. 15, Han 2009).

    Drives ``(x1, x2)`` (position error, velocity) to the origin with acceleration bounded by
    ``r0`` in the fewest steps of length ``h0``. Branch-free 2009 form::

        d  = r0*h0**2,  a0 = h0*x2,  y = x1 + a0,  a1 = sqrt(d*(d + 8|y|))
        a2 = a0 + sign(y)*(a1 - d)/2,  sy = (sign(y+d) - sign(y-d))/2
        a  = (a0 + y - a2)*sy + a2,    sa = (sign(a+d) - sign(a-d))/2
        fhan = -r0*(a/d - sign(a))*sa - r0*sign(a)

    which equals the piecewise form of eq. 15 (``d = r0*h0``, ``d0 = h0*d``, ``y = x1 + h0*x2``,
    ``a0 = sqrt(d**2 + 8*r0*|y|)``, ...) with every ``a`` scaled by ``h0``.
    """
    d = r0 * h0 * h0
    a0 = h0 * x2
    y = x1 + a0
    a1 = math.sqrt(d * (d + 8.0 * abs(y)))
    a2 = a0 + _sign(y) * (a1 - d) / 2.0
    sy = (_sign(y + d) - _sign(y - d)) / 2.0
    a = (a0 + y - a2) * sy + a2
    sa = (_sign(a + d) - _sign(a - d)) / 2.0
    return -r0 * (a / d - _sign(a)) * sa - r0 * _sign(a)


def check_td_gains(r0: float, h0: float, h: float) -> None:
    """Raise ValueError unless ``r0 > 0``, ``h > 0`` and the filter factor ``h0 >= h``."""
    if not (math.isfinite(r0) and r0 > 0.0):
        raise ValueError(f'TD speed factor r0 must be positive and finite, got {r0}')
    if not (math.isfinite(h) and h > 0.0):
        raise ValueError(f'sample time h must be positive and finite, got {h}')
    if not (math.isfinite(h0) and h0 >= h * (1.0 - 1e-9)):
        raise ValueError(f'TD filter factor h0={h0} must be at least the sample time h={h}')


class TrackingDifferentiator:
    """Han's tracking differentiator (paper eq. 14) at sample time ``h``.

    ``value`` is the filtered signal (``tau_bar``), ``rate`` its derivative and ``accel`` the
    last ``fh`` (the acceleration applied to go from the previous to the current ``rate``).
    """

    def __init__(self, h: float, r0: float, h0: float, value: float = 0.0,
                 rate: float = 0.0) -> None:
        check_td_gains(r0, h0, h)
        self.h = h
        self.r0 = r0
        self.h0 = h0
        self.value = value
        self.rate = rate
        self.accel = 0.0

    def set_gains(self, r0: float, h0: float) -> None:
        """New speed and filter factors; the filter state is kept."""
        check_td_gains(r0, h0, self.h)
        self.r0 = r0
        self.h0 = h0

    def reset(self, value: float, rate: float = 0.0) -> None:
        self.value = value
        self.rate = rate
        self.accel = 0.0

    def update(self, signal: float) -> float:
        """Advance one sample towards ``signal``; returns the new filtered value."""
        fh = fhan(self.value - signal, self.rate, self.r0, self.h0)
        self.value += self.h * self.rate
        self.rate += self.h * fh
        self.accel = fh
        return self.value
