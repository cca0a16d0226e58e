"""The actuator's motor-side integration compiled with numba: the same arithmetic as
:meth:`ecat_arm_core.actuator.FlexibleJointActuator.advance_lists`, in the same order, so the
results are bit-identical (``tests/core/test_actuator_kernel.py`` checks it over sliding,
sticking, reversing and braked rotors).

Why: with the rotors moving, the pure-Python per-joint sub-step loop is the costliest code of
the plant (~27 µs per link step, two link steps per 1 ms bus cycle); compiled, with its
conversions, ~7 µs. The pure-Python loop stays the reference and the fallback: an actuator
runs it where numba is not installed or ``ECAT_ARM_COMPILED=0`` (:func:`default`).

``constants`` holds per joint, in :meth:`FlexibleJointActuator._joint_constants`' order:
Km, Dj, F_s, F_c, F_s - F_c, 1/v_s, F_v, Dm, Bm + F_v, Phi (p11, p12, p21, p22), Gamma (g1, g2).
``out`` receives per joint qm, vm, the averaged spring torque, the end spring torque and the
end friction torque (rows 0–4).
"""
from __future__ import annotations

import functools
import math
import os
from collections.abc import Callable
from typing import Any

import numpy as np

CONSTANTS = 15  # per joint, see the module docstring
ENV = 'ECAT_ARM_COMPILED'


def advance_joints(constants: np.ndarray, count: int, d: float, dt: float, tau_m: np.ndarray,
                   q: np.ndarray, dq: np.ndarray, qm_in: np.ndarray, vm_in: np.ndarray,
                   brakes: np.ndarray, out: np.ndarray) -> None:
    """One link step of every joint (module docstring); the source numba compiles."""
    for j in range(constants.shape[0]):
        k = constants[j, 0]
        dj = constants[j, 1]
        fs = constants[j, 2]
        tau = tau_m[j]
        q0 = q[j]
        dqj = dq[j]
        qm = qm_in[j]
        vm = vm_in[j]
        q_step = dqj * d
        damping = dj * dqj
        e0 = qm - q0
        e_end = qm - (q0 + dqj * dt)
        rest_drive = tau + damping
        rest_end = rest_drive - k * e_end
        if brakes[j] or (vm == 0.0 and -fs <= rest_drive - k * (e0 - q_step) <= fs
                         and -fs <= rest_end <= fs):
            out[0, j] = qm
            out[1, j] = 0.0
            out[2, j] = k * (e0 - 0.5 * dqj * dt) - damping
            out[3, j] = k * e_end - damping
            out[4, j] = 0.0 if brakes[j] else rest_end
            continue
        fc = constants[j, 3]
        dfs = constants[j, 4]
        inv_vs = constants[j, 5]
        fv = constants[j, 6]
        dm = constants[j, 7]
        bm_fv = constants[j, 8]
        p11 = constants[j, 9]
        p12 = constants[j, 10]
        p21 = constants[j, 11]
        p22 = constants[j, 12]
        g1 = constants[j, 13]
        g2 = constants[j, 14]
        e = e0
        w = w0 = vm - dqj
        base = tau - bm_fv * dqj
        sum_f = 0.0
        stuck_impulse = 0.0
        friction = 0.0
        for _ in range(count):
            if vm == 0.0:
                e_rest = e - q_step
                applied = rest_drive - k * e_rest
                if -fs <= applied <= fs:
                    stuck_impulse += d * (k * (e + e_rest) * 0.5 - dj * dqj) - bm_fv * q_step
                    e = e_rest
                    friction = applied
                    continue
                friction = fs if applied > 0.0 else -fs
                f = base - friction
                e_new = p11 * e + p12 * w + g1 * f
                w_new = p21 * e + p22 * w + g2 * f
                v_new = w_new + dqj
            else:
                x = vm * inv_vs
                level = fc + dfs * math.exp(-x * x)
                friction = level if vm > 0.0 else -level
                f = base - friction
                e_new = p11 * e + p12 * w + g1 * f
                w_new = p21 * e + p22 * w + g2 * f
                v_new = w_new + dqj
                if v_new * vm <= 0.0:
                    e_rest = e - q_step
                    applied = rest_drive - k * e_rest
                    if -fs <= applied <= fs:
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
        out[0, j] = e + q0 + dqj * dt
        out[1, j] = vm
        out[2, j] = impulse / dt
        out[3, j] = k * e + dj * (vm - dqj)
        out[4, j] = friction + fv * vm


@functools.cache
def compiled() -> Callable[..., Any] | None:
    """:func:`advance_joints` compiled (once per machine: numba caches it next to this file),
    or None without numba. Loading it costs a process ~0.7 s, so it is done when the first
    actuator is built, not on import."""
    try:
        import numba
    except ImportError:
        return None
    signature = 'void(f8[:, :], i8, f8, f8, f8[:], f8[:], f8[:], f8[:], f8[:], b1[:], f8[:, :])'
    return numba.njit(signature, cache=True, fastmath=False)(advance_joints)


def default() -> Callable[..., Any] | None:
    """What an actuator uses: :func:`compiled`, unless ``ECAT_ARM_COMPILED=0`` (then None:
    the pure-Python loop)."""
    return None if os.environ.get(ENV, '1') == '0' else compiled()
