"""Flexible-joint actuator (Spong model, link-referred), paper eq. (2)::

    Dm * qm'' + Bm * qm' + tau_f(qm') = tau_m - tau
    tau = Km * (qm - q) + Dj * (qm' - q')

per joint, vectorised over the n joints of the arm. ``qm`` is the motor position referred to the
link side (gear ratio folded in), ``tau`` the transmitted joint torque (what the joint torque
sensor measures and what acts on the link), ``tau_f`` the motor friction of
:mod:`ecat_arm_core.friction` (Stribeck level ``tau_c`` + viscous ``F_v qm'``, true stiction).
``Dj`` is a small structural damping of the flexspline; it gives the link-side resonance a few
per cent of damping, as on a real harmonic drive, and is a parameter (0 allowed).

Integration over an interval ``dt`` (one physics step of the link) runs ``ceil(dt / substep)``
sub-steps of length ``d`` with the link moving as ``q + dq * t``. In the deflection
``e = qm - q`` and the relative velocity ``w = qm' - dq`` the motor side is linear::

    e' = w,    Dm w' = f - (Bm + F_v + Dj) w - Km e,    f = tau_m - tau_c - (Bm + F_v) dq

and each sub-step advances it exactly (zero-order hold of ``f``, ``[e, w]+ = Phi [e, w] +
Gamma f`` with ``Phi = expm(A d)`` precomputed), so the discretisation is exact for any Km/Dm;
only the Coulomb/Stribeck level ``tau_c`` is held over a sub-step (evaluated at its start).
Stiction: a rotor at rest stays at rest (``qm' = 0`` exactly, friction reacting) while the net
torque on it, ``tau_m - Km e + Dj dq``, is within ``F_s``; otherwise it breaks away with
``tau_c = sign * F_s``. A velocity sign change within a sub-step while the net torque is inside
the stick band sticks the rotor.

The torque handed to the link is the spring torque averaged over the interval, computed exactly
from the momentum balance of the rotor, ``int tau dt = d f - Dm dw - (Bm + F_v) de`` per
sub-step, which sums over the sliding sub-steps to ``d sum(f) - Dm (w_end - w_0) - (Bm + F_v)
(e_end - e_0)`` (a sticking sub-step contributes the integral of its linear deflection instead):
applied constant over one link step it transfers the impulse the spring transmitted, which is
what keeps the stiff coupling accurate at a coarse link step.

The sub-step loop runs on plain floats: for 7 joints and a handful of sub-steps that is several
times faster than numpy on 7-element arrays (measured: ~30 us versus ~250 us for a 1 ms advance
with 10 sub-steps).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from ecat_arm_core import actuator_kernel
from ecat_arm_core.friction import StribeckFriction, _as_joint_array


def matrix_exponential(a: np.ndarray) -> np.ndarray:
    """``exp(a)`` of a small square matrix: scaling and squaring of its Taylor series,
    ``exp(a) = (sum_k (a / 2^s)^k / k!)^(2^s)`` with ``||a / 2^s|| <= 1/4`` and 18 terms
    (truncation below 1e-25). numpy only: scipy.linalg costs a few tenths of a second of import
    in every process that builds an actuator."""
    a = np.asarray(a, dtype=float)
    if a.ndim != 2 or a.shape[0] != a.shape[1] or not np.all(np.isfinite(a)):
        raise ValueError(f'matrix_exponential needs a finite square matrix, got shape {a.shape}')
    norm = float(np.abs(a).sum(axis=1).max())
    squarings = max(0, math.ceil(math.log2(norm / 0.25))) if norm > 0.0 else 0
    x = a / 2.0**squarings
    term = np.eye(a.shape[0])
    result = term.copy()
    for k in range(1, 19):
        term = term @ x / k
        result += term
    for _ in range(squarings):
        result = result @ result
    return result


class FlexibleJointActuator:
    """n flexible-joint actuators; every parameter is an array of shape (n,), link-referred SI.

    ``rotor_inertia`` Dm (kg m^2), ``motor_damping`` Bm (Nm s/rad), ``stiffness`` Km (Nm/rad),
    friction ``coulomb_friction`` F_c, ``static_friction`` F_s (Nm), ``stribeck_velocity`` v_s
    (rad/s), ``viscous_friction`` F_v (Nm s/rad), ``joint_damping`` Dj (Nm s/rad); ``substep``
    the longest sub-step (s), 1e-4 = 10 kHz.
    """

    def __init__(self, rotor_inertia: object, motor_damping: object, stiffness: object,
                 coulomb_friction: object, static_friction: object, stribeck_velocity: object,
                 viscous_friction: object, joint_damping: object, substep: float = 1e-4) -> None:
        self.rotor_inertia = _as_joint_array('rotor_inertia', rotor_inertia, None)
        n = self.rotor_inertia.shape[0]
        self.motor_damping = _as_joint_array('motor_damping', motor_damping, n)
        self.stiffness = _as_joint_array('stiffness', stiffness, n)
        self.joint_damping = _as_joint_array('joint_damping', joint_damping, n)
        self.friction = StribeckFriction(coulomb_friction, static_friction, stribeck_velocity,
                                         viscous_friction)
        if self.friction.n != n:
            raise ValueError(f'friction parameters have {self.friction.n} joints, expected {n}')
        if np.any(self.rotor_inertia <= 0.0):
            raise ValueError(f'rotor_inertia must be > 0, got {self.rotor_inertia.tolist()}')
        if np.any(self.stiffness <= 0.0):
            raise ValueError(f'stiffness must be > 0, got {self.stiffness.tolist()}')
        if np.any(self.motor_damping < 0.0) or np.any(self.joint_damping < 0.0):
            raise ValueError('motor_damping and joint_damping must be >= 0')
        if not (math.isfinite(substep) and substep > 0.0):
            raise ValueError(f'substep must be a positive time, got {substep}')
        self.n = n
        self.substep = float(substep)
        # The state lives in plain lists: the per-step loop reads and replaces them whole.
        self._qm = [0.0] * n
        self._vm = [0.0] * n
        self._tau_spring = [0.0] * n
        self._tau_friction = [0.0] * n
        self._no_brakes = [False] * n
        self._stiffness: list[float] = self.stiffness.tolist()
        self._joint_damping: list[float] = self.joint_damping.tolist()
        # The last dt and its (sub-step count, sub-step, per-joint constants).
        self._steps_dt = math.nan
        self._steps: tuple[int, float, list[tuple]] = (0, 0.0, [])
        #: The compiled motor-side loop (ecat_arm_core.actuator_kernel), or None: the pure-
        #: Python loop of advance_lists, bit-identical.
        self.kernel = actuator_kernel.default()
        self._table = np.zeros((n, actuator_kernel.CONSTANTS))
        self._out = np.zeros((5, n))

    @property
    def qm(self) -> np.ndarray:
        """Motor position, link-referred (rad), (n,) (a copy)."""
        return np.array(self._qm)

    @property
    def vm(self) -> np.ndarray:
        """Motor velocity, link-referred (rad/s), (n,) (a copy)."""
        return np.array(self._vm)

    @property
    def tau_spring(self) -> np.ndarray:
        """Transmitted joint torque ``Km e + Dj (qm' - q')`` at the end of the last advance
        (Nm), (n,) (a copy), against the link as the advance assumed it moved
        (``q + dq dt``); :meth:`transmitted_torque_lists` takes the link's actual state."""
        return np.array(self._tau_spring)

    def transmitted_torque_lists(self, q: list[float], dq: list[float]) -> list[float]:
        """The joint torque ``tau = Km (qm - q) + Dj (qm' - q')`` of eq. (2) between the motor
        as it is now and the link at ``q``, ``dq`` (n values each; e.g. the links' state after
        the physics step): what a torque sensor on the flexspline reads."""
        return [k * (qm - x) + d * (vm - v) for k, d, qm, vm, x, v in zip(
            self._stiffness, self._joint_damping, self._qm, self._vm, q, dq, strict=True)]

    @property
    def tau_friction(self) -> np.ndarray:
        """Motor friction torque at the end of the last advance (Nm), (n,) (a copy)."""
        return np.array(self._tau_friction)

    def state_lists(self) -> tuple[list[float], list[float], list[float], list[float]]:
        """``qm``, ``vm``, ``tau_spring``, ``tau_friction`` as the plain lists the actuator
        holds (no copies: do not modify them)."""
        return self._qm, self._vm, self._tau_spring, self._tau_friction

    def reset(self, qm: ArrayLike, vm: ArrayLike | None = None,
              q: ArrayLike | None = None) -> None:
        """Set the motor state (link-referred position, velocity). With the link position
        ``q`` (link at rest) the spring torque is that of the state, Km (qm - q) + Dj vm, as the
        torque sensor reads it before the first advance; without it, zero."""
        self._qm = _as_joint_array('qm', qm, self.n).tolist()
        self._vm = [0.0] * self.n if vm is None else _as_joint_array('vm', vm, self.n).tolist()
        if q is None:
            self._tau_spring = [0.0] * self.n
        else:
            link = _as_joint_array('q', q, self.n).tolist()
            self._tau_spring = [float(k * (a - b) + d * v) for k, d, a, b, v in zip(
                np.asarray(self.stiffness).tolist(), np.asarray(self.joint_damping).tolist(),
                self._qm, link, self._vm)]
        self._tau_friction = [0.0] * self.n

    def _joint_constants(self, dt: float) -> tuple[int, float, list[tuple]]:
        """Sub-step count, sub-step d and per-joint constants for ``dt`` (cached for the last
        ``dt``): Km, Dj, F_s and (F_c, F_s - F_c, 1/v_s, F_v, Dm, Bm + F_v and the exact sub-step
        ``Phi`` (p11, p12, p21, p22), ``Gamma`` (g1, g2))."""
        if dt == self._steps_dt:
            return self._steps
        count = max(1, math.ceil(dt / self.substep - 1e-9))
        d = dt / count
        friction = self.friction
        constants: list[tuple] = []
        for j in range(self.n):
            dm = float(self.rotor_inertia[j])
            km = float(self.stiffness[j])
            dj = float(self.joint_damping[j])
            fv = float(friction.viscous[j])
            bm_fv = float(self.motor_damping[j]) + fv
            augmented = np.array([[0.0, 1.0, 0.0],
                                  [-km / dm, -(bm_fv + dj) / dm, 1.0 / dm],
                                  [0.0, 0.0, 0.0]])
            # Plain floats: numpy scalars would make the loop several times slower.
            zoh = matrix_exponential(augmented * d).tolist()
            fc = float(friction.coulomb[j])
            fs = float(friction.static[j])
            # What every joint needs, then what only a moving rotor's sub-steps need.
            constants.append((km, dj, fs, (fc, fs - fc, 1.0 / float(friction.stribeck_velocity[j]),
                                           fv, dm, bm_fv, zoh[0][0], zoh[0][1], zoh[1][0],
                                           zoh[1][1], zoh[0][2], zoh[1][2])))
        self._steps_dt = dt
        self._steps = (count, d, constants)
        self._table = np.array([[km, dj, fs, *moving] for km, dj, fs, moving in constants])
        return self._steps

    def advance(self, tau_m: ArrayLike, q: ArrayLike, dq: ArrayLike, dt: float,
                locked: ArrayLike | None = None) -> np.ndarray:
        """Integrate the motor side over ``dt`` with the link moving as ``q + dq * t``.

        Returns the spring torque averaged over the interval (to apply to the link over it).
        Joints with ``locked[i]`` (motor brake engaged) keep ``qm`` fixed, ``vm = 0``; their
        friction is 0 and their spring torque is the brake's reaction seen by the sensor.
        Updates ``qm``, ``vm``, ``tau_spring`` (end of interval) and ``tau_friction``.
        """
        torques = np.asarray(tau_m, dtype=float).tolist()
        positions = np.asarray(q, dtype=float).tolist()
        velocities = np.asarray(dq, dtype=float).tolist()
        brakes = None if locked is None else np.asarray(locked, dtype=bool).tolist()
        return np.array(self.advance_lists(torques, positions, velocities, dt, brakes))

    def advance_lists(self, tau_m: list[float], q: list[float], dq: list[float], dt: float,
                      locked: list[bool] | None = None) -> list[float]:
        """:meth:`advance` on plain lists of n floats (the per-link-step path of the arm)."""
        if not (dt > 0.0 and math.isfinite(dt)):
            raise ValueError(f'advance: dt must be a positive time, got {dt}')
        torques, positions, velocities = tau_m, q, dq
        n = self.n
        if len(torques) != n or len(positions) != n or len(velocities) != n:
            raise ValueError(f'advance: tau_m, q, dq must have {n} values each')
        if not math.isfinite(sum(torques) + sum(positions) + sum(velocities)):
            raise ValueError('advance: tau_m, q and dq must be finite')
        brakes = self._no_brakes if locked is None else locked
        count, d, constants = self._steps if dt == self._steps_dt else self._joint_constants(dt)
        if self.kernel is not None:
            return self._advance_compiled(count, d, dt, torques, positions, velocities, brakes)
        qm_out: list[float] = []
        vm_out: list[float] = []
        average: list[float] = []
        end_spring: list[float] = []
        end_friction: list[float] = []
        exp = math.exp
        for (k, dj, fs, moving), tau, q0, dqj, qm, vm, brake in zip(
                constants, torques, positions, velocities, self._qm, self._vm, brakes):
            q_step = dqj * d
            damping = dj * dqj
            e0 = qm - q0
            e_end = qm - (q0 + dqj * dt)
            rest_drive = tau + damping  # net torque on a resting rotor: rest_drive - k * e
            rest_end = rest_drive - k * e_end
            if brake or (vm == 0.0 and -fs <= rest_drive - k * (e0 - q_step) <= fs
                         and -fs <= rest_end <= fs):
                # Held by the brake, or at rest with the net torque (linear in t) inside the
                # stick band at the first and the last sub-step, hence throughout: e falls
                # linearly, its mean over the interval is e0 - dq dt / 2.
                qm_out.append(qm)
                vm_out.append(0.0)
                average.append(k * (e0 - 0.5 * dqj * dt) - damping)
                end_spring.append(k * e_end - damping)
                end_friction.append(0.0 if brake else rest_end)
                continue
            fc, dfs, inv_vs, fv, dm, bm_fv, p11, p12, p21, p22, g1, g2 = moving
            e = e0
            w = w0 = vm - dqj
            base = tau - bm_fv * dqj
            # The impulse of the spring over sliding sub-steps telescopes to
            # d * sum(f) - Dm * (w_end - w0) - (Bm + F_v) * (e_end - e0); a stick sub-step
            # adds its own impulse and takes back what its jump of e and w adds to that sum.
            sum_f = 0.0
            stuck_impulse = 0.0
            friction = 0.0
            for _ in range(count):
                if vm == 0.0:
                    e_rest = e - q_step  # deflection at the sub-step end if the rotor rests
                    applied = rest_drive - k * e_rest
                    if -fs <= applied <= fs:  # stiction reacts, the rotor stays put exactly
                        stuck_impulse += d * (k * (e + e_rest) * 0.5 - dj * dqj) \
                            - bm_fv * q_step
                        e = e_rest
                        friction = applied
                        continue
                    friction = fs if applied > 0.0 else -fs  # break-away
                    f = base - friction
                    e_new = p11 * e + p12 * w + g1 * f
                    w_new = p21 * e + p22 * w + g2 * f
                    v_new = w_new + dqj
                else:
                    x = vm * inv_vs
                    level = fc + dfs * exp(-x * x)
                    friction = level if vm > 0.0 else -level
                    f = base - friction
                    e_new = p11 * e + p12 * w + g1 * f
                    w_new = p21 * e + p22 * w + g2 * f
                    v_new = w_new + dqj
                    if v_new * vm <= 0.0:
                        e_rest = e - q_step
                        applied = rest_drive - k * e_rest
                        if -fs <= applied <= fs:  # reversal inside the stick band: it sticks
                            stuck_impulse += d * (k * (e + e_rest) * 0.5 - dj * dqj) \
                                + dm * (-dqj - w) - bm_fv * q_step
                            e = e_rest
                            w = -dqj
                            vm = 0.0
                            friction = applied
                            continue
                sum_f += f
                e = e_new
                w = w_new
                vm = v_new
            impulse = d * sum_f - dm * (w - w0) - bm_fv * (e - e0) + stuck_impulse
            qm_out.append(e + q0 + dqj * dt)
            vm_out.append(vm)
            average.append(impulse / dt)
            end_spring.append(k * e + dj * (vm - dqj))
            end_friction.append(friction + fv * vm)
        self._qm = qm_out
        self._vm = vm_out
        self._tau_spring = end_spring
        self._tau_friction = end_friction
        return average

    def _advance_compiled(self, count: int, d: float, dt: float, torques: list[float],
                          positions: list[float], velocities: list[float],
                          brakes: list[bool]) -> list[float]:
        """advance_lists' loop through :attr:`kernel` (actuator_kernel: the same results)."""
        out = self._out
        assert self.kernel is not None
        self.kernel(self._table, count, d, dt, np.array(torques), np.array(positions),
                    np.array(velocities), np.array(self._qm), np.array(self._vm),
                    np.array(brakes, dtype=np.bool_), out)
        self._qm, self._vm, average, self._tau_spring, self._tau_friction = out.tolist()
        return average


def spring_mode(stiffness: float, rotor_inertia: float, link_inertia: float = math.inf) -> float:
    """Natural frequency (rad/s) of the joint's spring between rotor and link, damping and
    friction aside: ``sqrt(Km (1/Dm + 1/J_l))``. With the link held (``J_l`` infinite) it is
    ``sqrt(Km/Dm)``, the mode of a torque model ``tau'' = (Km/Dm) u + f``; a free link of
    inertia ``J_l`` moves it up by ``sqrt(1 + Dm/J_l)``."""
    if not (stiffness > 0.0 and rotor_inertia > 0.0 and link_inertia > 0.0):
        raise ValueError('spring_mode needs a positive stiffness, rotor and link inertia, got '
                         f'{stiffness}, {rotor_inertia}, {link_inertia}')
    return math.sqrt(stiffness * (1.0 / rotor_inertia + 1.0 / link_inertia))


@dataclass(frozen=True)
class ActuatorData:
    """One actuator type of the design table (link-referred SI units)."""

    tau_max: float
    rotor_inertia: float
    stiffness: float
    motor_damping: float
    coulomb_friction: float
    static_friction: float
    stribeck_velocity: float
    sensor_noise: float
    joint_damping: float  # Dj: a few per cent of damping on the link-side resonance


_LARGE = ActuatorData(320.0, 3.3, 2.0e4, 20.0, 18.0, 25.0, 0.01, 0.10, 10.0)
_MEDIUM = ActuatorData(176.0, 1.8, 1.2e4, 15.0, 15.0, 22.0, 0.01, 0.07, 5.0)
_SMALL = ActuatorData(110.0, 1.34, 8.0e3, 12.0, 10.0, 14.0, 0.01, 0.05, 2.0)
_WRIST = ActuatorData(40.0, 0.17, 3.0e3, 4.5, 4.0, 6.0, 0.01, 0.02, 0.5)

#: The default actuators per joint (docs/design.md §3; joint 4's 22 Nm stiction is the paper's
#: figure): the hardware's parameter defaults and the servos' plant knowledge both come from here.
ACTUATORS: dict[str, ActuatorData] = {
    'joint1': _LARGE, 'joint2': _LARGE, 'joint3': _MEDIUM, 'joint4': _MEDIUM,
    'joint5': _SMALL, 'joint6': _WRIST, 'joint7': _WRIST,
}
