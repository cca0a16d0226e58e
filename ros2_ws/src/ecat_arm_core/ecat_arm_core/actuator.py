"""Flexible-joint actuator (Spong model, link-referred), paper eq. (2)::

    Dm * qm'' + Bm * qm' + tau_f(qm') = tau_m - tau
    tau = Km * (qm - q) + Dj * (qm' - q')

per joint, vectorised over the n joints of the arm. ``qm`` is the motor position referred to the
link side (gear ratio folded in), ``tau`` the transmitted joint torque (what the joint torque
sensor measures and what acts on the link), ``tau_f`` the motor friction of
:mod:`ecat_arm_core.friction` (Stribeck + viscous, true stiction). ``Dj`` is a small structural
damping of the flexspline; it gives the link-side resonance a few per cent of damping, as on a
real harmonic drive, and is a parameter (0 allowed).

Integration over an interval ``dt`` (one physics step of the link) runs ``ceil(dt / substep)``
sub-steps of length ``d``, with the link moving as ``q + dq * t`` over the interval. Each
sub-step is semi-implicit: spring, joint damping, motor damping and viscous friction are implicit
(unconditionally stable for any Km/Dm), the Coulomb/Stribeck part explicit::

    vm+ = (Dm*vm + d*(tau_m + Dj*dq - Km*(qm - q_i) - tau_c)) / (Dm + d*(Bm + Dj + F_v) + d^2*Km)
    qm+ = qm + d * vm+

with ``tau_c`` the Coulomb/Stribeck level at ``vm`` (or, at rest, the stiction reaction
``clip(tau_a, -F_s, F_s)``, which makes ``vm+`` exactly 0 inside the stick band). A sign change
of the velocity within a sub-step while the net torque is inside the stick band sticks the rotor
(``vm = 0`` exactly). The torque handed to the link is the spring torque averaged over the
sub-steps: applied constant over one link step it transfers the same impulse as the sub-stepped
spring, which is what keeps the stiff coupling accurate at a coarse link step.

The sub-step loop runs on plain floats: for 7 joints and a handful of sub-steps that is several
times faster than numpy on 7-element arrays (measured: ~30 us versus ~250 us for a 1 ms advance
with 10 sub-steps).
"""
from __future__ import annotations

import math

import numpy as np

from ecat_arm_core.friction import StribeckFriction, _as_joint_array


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
        self.qm = np.zeros(n)
        self.vm = np.zeros(n)
        self.tau_spring = np.zeros(n)
        self.tau_friction = np.zeros(n)
        self._no_brakes = [False] * n
        self._step_key: tuple[float, int] | None = None
        self._constants: list[tuple[float, ...]] = []

    def reset(self, qm: np.ndarray, vm: np.ndarray | None = None) -> None:
        """Set the motor state (link-referred position, velocity); clears the torque outputs."""
        self.qm[:] = _as_joint_array('qm', qm, self.n)
        self.vm[:] = 0.0 if vm is None else _as_joint_array('vm', vm, self.n)
        self.tau_spring[:] = 0.0
        self.tau_friction[:] = 0.0

    def _joint_constants(self, dt: float) -> tuple[int, float, list[tuple[float, ...]]]:
        """Sub-step count, sub-step d and per-joint constants (Km, Dj, F_c, F_s, F_s - F_c,
        1/v_s, F_v, c0, c1) for ``dt``, with ``c0 = Dm/den``, ``c1 = d/den`` of the implicit
        update; cached for the last ``dt``."""
        count = max(1, math.ceil(dt / self.substep - 1e-9))
        d = dt / count
        if self._step_key != (dt, count):
            friction = self.friction
            den = (self.rotor_inertia + d * (self.motor_damping + self.joint_damping
                                             + friction.viscous) + d * d * self.stiffness)
            self._constants = list(zip(
                self.stiffness.tolist(), self.joint_damping.tolist(), friction.coulomb.tolist(),
                friction.static.tolist(), (friction.static - friction.coulomb).tolist(),
                (1.0 / friction.stribeck_velocity).tolist(), friction.viscous.tolist(),
                (self.rotor_inertia / den).tolist(), (d / den).tolist()))
            self._step_key = (dt, count)
        return count, d, self._constants

    def advance(self, tau_m: np.ndarray, q: np.ndarray, dq: np.ndarray, dt: float,
                locked: np.ndarray | None = None) -> np.ndarray:
        """Integrate the motor side over ``dt`` with the link moving as ``q + dq * t``.

        Returns the spring torque averaged over the sub-steps (to apply to the link over the
        interval). Joints with ``locked[i]`` (motor brake engaged) keep ``qm`` fixed, ``vm = 0``;
        their friction is 0 and their spring torque is the brake's reaction seen by the sensor.
        Updates ``qm``, ``vm``, ``tau_spring`` (end of interval) and ``tau_friction``.
        """
        if not (dt > 0.0 and math.isfinite(dt)):
            raise ValueError(f'advance: dt must be a positive time, got {dt}')
        torques = np.asarray(tau_m, dtype=float).tolist()
        positions = q if type(q) is list else np.asarray(q, dtype=float).tolist()
        velocities = dq if type(dq) is list else np.asarray(dq, dtype=float).tolist()
        n = self.n
        if len(torques) != n or len(positions) != n or len(velocities) != n:
            raise ValueError(f'advance: tau_m, q, dq must have {n} values each')
        if not math.isfinite(sum(torques) + sum(positions) + sum(velocities)):
            raise ValueError('advance: tau_m, q and dq must be finite')
        brakes = self._no_brakes if locked is None else np.asarray(locked, dtype=bool).tolist()
        count, d, constants = self._joint_constants(dt)
        # Sum of the link positions at the sub-step ends: count*q + tri*dq*d.
        tri = count * (count + 1) * 0.5
        qm_out: list[float] = []
        vm_out: list[float] = []
        average: list[float] = []
        end_spring: list[float] = []
        end_friction: list[float] = []
        exp = math.exp
        for (k, dj, fc, fs, dfs, inv_vs, fv, c0, c1), tau, qi, dqj, qm, vm, brake in zip(
                constants, torques, positions, velocities, self.qm.tolist(), self.vm.tolist(),
                brakes):
            q_step = dqj * d
            q_end = qi + dqj * dt
            if brake:
                qm_out.append(qm)
                vm_out.append(0.0)
                average.append(k * (qm - qi - q_step * tri / count) - dj * dqj)
                end_spring.append(k * (qm - q_end) - dj * dqj)
                end_friction.append(0.0)
                continue
            drive = tau + dj * dqj
            if vm == 0.0:
                # At rest: the net torque on the rotor is linear in t, so if it is inside the
                # stick band at the first and the last sub-step it is inside throughout.
                first = drive - k * (qm - qi - q_step)
                last = drive - k * (qm - q_end)
                if -fs <= first <= fs and -fs <= last <= fs:
                    qm_out.append(qm)
                    vm_out.append(0.0)
                    average.append(k * (qm - qi - q_step * tri / count) - dj * dqj)
                    end_spring.append(k * (qm - q_end) - dj * dqj)
                    end_friction.append(last)
                    continue
            sum_deflection = 0.0
            sum_vm = 0.0
            friction = 0.0
            for _ in range(count):
                qi += q_step
                applied = drive - k * (qm - qi)  # net torque on a rotor at rest
                if vm == 0.0:
                    if -fs <= applied <= fs:
                        friction = applied  # stiction reacts, the rotor stays put exactly
                        sum_deflection += qm - qi
                        continue
                    friction = fs if applied > 0.0 else -fs
                    vm = c1 * (applied - friction)
                else:
                    x = vm * inv_vs
                    level = fc + dfs * exp(-x * x)
                    friction = level if vm > 0.0 else -level
                    v_new = c0 * vm + c1 * (applied - friction)
                    if v_new * vm <= 0.0 and -fs <= applied <= fs:
                        v_new = 0.0  # reversal inside the stick band: the rotor sticks
                        friction = applied
                    vm = v_new
                qm += d * vm
                sum_deflection += qm - qi
                sum_vm += vm
            qm_out.append(qm)
            vm_out.append(vm)
            average.append(k * sum_deflection / count + dj * (sum_vm / count - dqj))
            end_spring.append(k * (qm - qi) + dj * (vm - dqj))
            end_friction.append(friction + fv * vm)
        self.qm[:] = qm_out
        self.vm[:] = vm_out
        self.tau_spring[:] = end_spring
        self.tau_friction[:] = end_friction
        return np.array(average)
