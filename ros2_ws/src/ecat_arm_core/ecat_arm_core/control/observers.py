"""Linear extended state observers (ESO), discretised so that they are stable for any ``w0``.

Plant of order n with total disturbance ``f`` as an extra state (paper eqs. 7-8)::

    order 1:  v' = f + b0*u                    states x = (v, f)
    order 2:  tau'' = f + b0*u                 states x = (tau, tau', f)

The continuous LESO of paper eqs. 9-10 (``e = z1 - y``, ``z1' = z2 - b1*e + b0*u``,
``z2' = -b2*e``, ``b1 = 2*w0``, ``b2 = w0**2``; for order 2 the gains ``3*w0, 3*w0**2, w0**3``)
puts every observer pole at ``-w0``. Integrated with forward Euler it goes unstable once
``w0*h`` exceeds about 1. Here instead the observer is the *current estimator* of the exact (ZOH)
discretisation of the augmented plant::

    predict:  zp = Phi @ z + Gam * u[k-1]        (u[k-1]: the saturated torque actually applied)
    correct:  z  = zp + L * (y[k] - zp[0])

so the estimation error evolves as ``e[k+1] = (I - L C) Phi e[k]``. ``L`` places every eigenvalue
of that matrix at ``beta = exp(-w0*h)``, the exact image of the continuous pole ``-w0``::

    order 1:  L = (1 - beta**2, (1 - beta)**2 / h)
    order 2:  L = (1 - beta**3, 1.5*(1 - beta)**2*(1 + beta) / h, (1 - beta)**3 / h**2)

For ``w0*h -> 0`` the gains tend to ``h*(2*w0, w0**2)`` and ``(3*w0*h, 3*w0**2*h, w0**3*h)``,
i.e. the paper's observer; for ``w0*h >> 1`` the observer becomes dead-beat and stays stable.
"""
from __future__ import annotations

import math

import numpy as np


def _check_observer_gains(w0: float, b0: float, h: float) -> None:
    if not (math.isfinite(h) and h > 0.0):
        raise ValueError(f'observer sample time h must be positive and finite, got {h}')
    if not (math.isfinite(w0) and w0 > 0.0):
        raise ValueError(f'observer bandwidth w0 must be positive and finite, got {w0}')
    if not (math.isfinite(b0) and b0 != 0.0):
        raise ValueError(f'input gain b0 must be finite and non-zero, got {b0}')


class ExtendedStateObserver:
    """ZOH current-estimator LESO of plant order 1 (2 states) or 2 (3 states).

    ``z`` holds the estimates: order 1 ``(v, f)``; order 2 ``(tau, dtau, f)``. ``f`` is the total
    disturbance in the units of the highest derivative, so the control law cancels it as
    ``-f/b0``.
    """

    def __init__(self, order: int, w0: float, b0: float, h: float) -> None:
        if order not in (1, 2):
            raise ValueError(f'ESO plant order must be 1 or 2, got {order}')
        self.order = order
        self.h = h
        self.z = [0.0] * (order + 1)
        self.b0 = b0
        self.set_gains(w0, b0)

    def set_gains(self, w0: float, b0: float, u_applied: float = 0.0) -> None:
        """New bandwidth and input gain, estimates kept.

        When ``b0`` changes the disturbance estimate is shifted by ``(b0_old - b0)*u_applied``,
        so the observer's model of the highest derivative, ``f + b0*u``, does not jump.
        """
        _check_observer_gains(w0, b0, self.h)
        self.z[-1] += (self.b0 - b0) * u_applied
        self.w0 = w0
        self.b0 = b0
        h = self.h
        beta = math.exp(-w0 * h)
        self.gains: tuple[float, ...]
        if self.order == 1:
            self.gains = (1.0 - beta ** 2, (1.0 - beta) ** 2 / h)
        else:
            self.gains = (1.0 - beta ** 3, 1.5 * (1.0 - beta) ** 2 * (1.0 + beta) / h,
                          (1.0 - beta) ** 3 / (h * h))

    def reset(self, *z: float) -> None:
        """Set the estimates, e.g. ``reset(v_m, f)``; missing trailing states become 0."""
        if len(z) > self.order + 1:
            raise ValueError(f'ESO of order {self.order} has {self.order + 1} states, '
                             f'got {len(z)}')
        self.z = [float(v) for v in z] + [0.0] * (self.order + 1 - len(z))

    def update(self, y: float, u_applied: float) -> list[float]:
        """One sample: predict with the torque applied over the last period, correct with ``y``."""
        h = self.h
        bu = self.b0 * u_applied
        z = self.z
        if self.order == 1:
            p0 = z[0] + h * (z[1] + bu)
            e = y - p0
            l0, l1 = self.gains[0], self.gains[1]
            self.z = [p0 + l0 * e, z[1] + l1 * e]
        else:
            acc = z[2] + bu
            p0 = z[0] + h * z[1] + 0.5 * h * h * acc
            p1 = z[1] + h * acc
            e = y - p0
            l0, l1, l2 = self.gains[0], self.gains[1], self.gains[2]
            self.z = [p0 + l0 * e, p1 + l1 * e, z[2] + l2 * e]
        return self.z

    def transition(self) -> np.ndarray:
        """``Phi``: exact discretisation of the augmented integrator chain over one sample."""
        h = self.h
        if self.order == 1:
            return np.array([[1.0, h], [0.0, 1.0]])
        return np.array([[1.0, h, h * h / 2.0], [0.0, 1.0, h], [0.0, 0.0, 1.0]])

    def error_transition(self) -> np.ndarray:
        """``(I - L C) Phi``: how the estimation error evolves from one sample to the next."""
        n = self.order + 1
        c = np.zeros((1, n))
        c[0, 0] = 1.0
        gain = np.array(self.gains).reshape(n, 1)
        return (np.eye(n) - gain @ c) @ self.transition()
