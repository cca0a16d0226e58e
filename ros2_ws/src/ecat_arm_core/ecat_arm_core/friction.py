"""Motor friction ``tau_f`` of the actuator model (paper eq. 2), vectorised over the joints.

Sliding (v != 0), the Stribeck curve plus viscous friction::

    tau_f(v) = sign(v) * (F_c + (F_s - F_c) * exp(-(v / v_s)**2)) + F_v * v

Sticking (v == 0), true stiction (Karnopp): the friction reacts to the net applied torque
``tau_a`` (everything else acting on the rotor) up to the static level::

    tau_f = clip(tau_a, -F_s, F_s)

so a rotor at rest stays exactly at rest while ``|tau_a| <= F_s`` and breaks away (with the
friction jumping to ``sign(tau_a) * F_s``, continuous with the sliding curve at v -> 0) once
``|tau_a| > F_s``. Integrators detect a velocity sign change within a step and, when the net
torque is inside the stick band, set the velocity to exactly zero: that is the stick/slip logic
:class:`~ecat_arm_core.actuator.FlexibleJointActuator` runs per sub-step with the same law.
"""
from __future__ import annotations

import numpy as np


def _as_joint_array(name: str, value: object, n: int | None) -> np.ndarray:
    array = np.array(value, dtype=float, ndmin=1)
    if array.ndim != 1:
        raise ValueError(f'{name} must be a 1-D array of per-joint values, got shape {array.shape}')
    if n is not None and array.shape[0] != n:
        raise ValueError(f'{name} has {array.shape[0]} values, expected {n}')
    if not np.all(np.isfinite(array)):
        raise ValueError(f'{name} must be finite, got {array.tolist()}')
    return array


class StribeckFriction:
    """Coulomb ``F_c`` + Stribeck ``(F_s - F_c) exp(-(v/v_s)^2)`` + viscous ``F_v v`` with stiction.

    All parameters are arrays of shape (n,) (scalars broadcast to n = 1): Nm, Nm, rad/s, Nm*s/rad.
    Requires ``0 <= F_c <= F_s``, ``v_s > 0``, ``F_v >= 0``.
    """

    def __init__(self, coulomb: object, static: object, stribeck_velocity: object,
                 viscous: object) -> None:
        self.coulomb = _as_joint_array('coulomb_friction', coulomb, None)
        n = self.coulomb.shape[0]
        self.static = _as_joint_array('static_friction', static, n)
        self.stribeck_velocity = _as_joint_array('stribeck_velocity', stribeck_velocity, n)
        self.viscous = _as_joint_array('viscous_friction', viscous, n)
        if np.any(self.coulomb < 0.0):
            raise ValueError(f'coulomb_friction must be >= 0, got {self.coulomb.tolist()}')
        if np.any(self.static < self.coulomb):
            raise ValueError('static_friction must be >= coulomb_friction, got '
                             f'F_s={self.static.tolist()} F_c={self.coulomb.tolist()}')
        if np.any(self.stribeck_velocity <= 0.0):
            raise ValueError(
                f'stribeck_velocity must be > 0, got {self.stribeck_velocity.tolist()}')
        if np.any(self.viscous < 0.0):
            raise ValueError(f'viscous_friction must be >= 0, got {self.viscous.tolist()}')

    @property
    def n(self) -> int:
        return int(self.coulomb.shape[0])

    def sliding(self, velocity: np.ndarray) -> np.ndarray:
        """Friction torque while sliding at ``velocity`` (the Stribeck curve); 0 where v == 0."""
        v = np.asarray(velocity, dtype=float)
        ratio = v / self.stribeck_velocity
        level = self.coulomb + (self.static - self.coulomb) * np.exp(-ratio * ratio)
        return np.sign(v) * level + self.viscous * v

    def sticks(self, velocity: np.ndarray, applied: np.ndarray) -> np.ndarray:
        """Boolean mask: joints at rest whose net applied torque is inside the stick band."""
        v = np.asarray(velocity, dtype=float)
        return (v == 0.0) & (np.abs(np.asarray(applied, dtype=float)) <= self.static)

    def torque(self, velocity: np.ndarray, applied: np.ndarray) -> np.ndarray:
        """Friction torque (opposing motion) given the velocity and the net applied torque.

        At v == 0 it is the reaction ``clip(applied, -F_s, F_s)`` (stiction, or ``F_s`` in the
        direction of ``applied`` at break-away); otherwise the sliding curve.
        """
        v = np.asarray(velocity, dtype=float)
        at_rest = np.clip(np.asarray(applied, dtype=float), -self.static, self.static)
        return np.where(v == 0.0, at_rest, self.sliding(v))
