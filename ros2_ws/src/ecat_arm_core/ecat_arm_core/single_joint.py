"""One joint actuator against an environment: the bench of the paper's torque experiments (§5.1).

A :class:`~ecat_arm_core.actuator.FlexibleJointActuator` (paper eq. 2) drives a link that
presses on an environment (paper eq. 3)::

    Dm*qm'' + Bm*qm' + tau_f(qm') = tau_m - tau,      tau = Km*(qm - q) (+ Dj*(qm' - q'))
    D_l*q'' + B_e*q' + K_e*q = tau

``braked=True`` fixes the link (``q = 0``: the rigid case, eq. 5). The bus cycle ``h`` is split
into ``link_steps`` link steps (2 kHz at h = 1 ms, like the arm's PyBullet rate) and each link
step into actuator sub-steps (``substep``, 10 kHz), the link taking the averaged spring torque; the
link is integrated semi-implicitly (implicit in ``B_e``, ``K_e``). The torque sensor reads the
joint torque ``Km (qm - q) + Dj (qm' - q')`` of the motor and the link as integrated at the end
of the cycle, plus white noise (``sensor_noise``, Nm), rounded to ``sensor_resolution``; the
motor velocity is the difference of the encoder position (rounded to
``encoder_resolution``, link-referred rad) over one cycle. Deterministic for a given ``seed``.
"""
from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from ecat_arm_core.actuator import ActuatorData, FlexibleJointActuator

# 2^17 counts per motor revolution behind a 100:1 harmonic drive, referred to the link.
DEFAULT_ENCODER_RESOLUTION = 2.0 * math.pi / (2 ** 17 * 100)


#: The elastic bench of the paper's Fig. 8b at joint 4: link inertia (kg m^2), foam stiffness
#: (5e3 N/m at about 0.4 m: Nm/rad) and damping (Nm s/rad, about 0.3 of critical).
ELASTIC_LINK_INERTIA = 0.5
ELASTIC_STIFFNESS = 800.0
ELASTIC_DAMPING = 12.0


class SingleJointRig:
    """One actuator and its link/environment, stepped one bus cycle at a time."""

    def __init__(self, actuator: ActuatorData, *, braked: bool, cycle_time: float = 1e-3,
                 link_inertia: float = ELASTIC_LINK_INERTIA,
                 env_stiffness: float = ELASTIC_STIFFNESS, env_damping: float = ELASTIC_DAMPING,
                 viscous_friction: float = 0.0, joint_damping: float = 0.0,
                 friction: bool = True, sensor_noise: float | None = None,
                 sensor_resolution: float = 0.0,
                 encoder_resolution: float = DEFAULT_ENCODER_RESOLUTION,
                 link_steps: int = 2, substep: float = 1e-4, seed: int = 0) -> None:
        for name, value in (('cycle_time', cycle_time), ('link_inertia', link_inertia),
                            ('substep', substep)):
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f'{name} must be positive, got {value}')
        for name, value in (('env_stiffness', env_stiffness), ('env_damping', env_damping),
                            ('sensor_resolution', sensor_resolution),
                            ('encoder_resolution', encoder_resolution)):
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f'{name} must be >= 0, got {value}')
        if link_steps < 1:
            raise ValueError(f'link_steps must be >= 1, got {link_steps}')
        if not braked and env_stiffness == 0.0:
            raise ValueError('an unbraked link needs env_stiffness > 0 to press against')
        self.actuator_data = actuator
        self.braked = braked
        self.h = cycle_time
        self.link_inertia = link_inertia
        self.env_stiffness = env_stiffness
        self.env_damping = env_damping
        self.link_steps = link_steps
        self.sensor_noise = actuator.sensor_noise if sensor_noise is None else sensor_noise
        if not (math.isfinite(self.sensor_noise) and self.sensor_noise >= 0.0):
            raise ValueError(f'sensor_noise must be >= 0, got {self.sensor_noise}')
        self.sensor_resolution = sensor_resolution
        self.encoder_resolution = encoder_resolution
        scale = 1.0 if friction else 0.0
        self.actuator = FlexibleJointActuator(
            [actuator.rotor_inertia], [actuator.motor_damping], [actuator.stiffness],
            [scale * actuator.coulomb_friction], [scale * actuator.static_friction],
            [actuator.stribeck_velocity], [viscous_friction], [joint_damping], substep=substep)
        self._rng = np.random.default_rng(seed)
        self.reset(0.0)

    def reset(self, tau: float) -> None:
        """Static equilibrium holding joint torque ``tau`` (rotor and link at rest)."""
        self.q = 0.0 if self.braked else tau / self.env_stiffness
        self.dq = 0.0
        qm = self.q + tau / self.actuator_data.stiffness
        self.actuator.reset(np.array([qm]))
        self._tau = tau
        self.t = 0.0
        self._encoder = self.encoder()
        self.v_m = 0.0

    @property
    def tau(self) -> float:
        """True joint (spring) torque at the end of the last cycle."""
        return self._tau

    def encoder(self) -> float:
        """The motor encoder: motor position rounded to ``encoder_resolution``."""
        qm = float(self.actuator.qm[0])
        res = self.encoder_resolution
        return round(qm / res) * res if res > 0.0 else qm

    def sensed_torque(self) -> float:
        """What the joint torque sensor reads now (noise drawn per call)."""
        value = self.tau
        if self.sensor_noise > 0.0:
            value += self.sensor_noise * float(self._rng.standard_normal())
        res = self.sensor_resolution
        return round(value / res) * res if res > 0.0 else value

    def step(self, tau_m: float) -> None:
        """Apply motor torque ``tau_m`` over one bus cycle."""
        dt = self.h / self.link_steps
        d_l, b_e, k_e = self.link_inertia, self.env_damping, self.env_stiffness
        command = np.array([tau_m])
        for _ in range(self.link_steps):
            q, dq = np.array([self.q]), np.array([self.dq])
            tau = float(self.actuator.advance(command, q, dq, dt)[0])
            if not self.braked:
                self.dq = (d_l * self.dq + dt * (tau - k_e * self.q)) / (
                    d_l + dt * b_e + dt * dt * k_e)
                self.q += dt * self.dq
        self._tau = self.actuator.transmitted_torque_lists([self.q], [self.dq])[0]
        self.t += self.h
        encoder = self.encoder()
        self.v_m = (encoder - self._encoder) / self.h
        self._encoder = encoder

    def run(self, controller: Callable[[float, float, float], float],
            reference: Callable[[float], float], duration: float) -> dict[str, np.ndarray]:
        """Closed loop for ``duration`` s: each cycle ``u = controller(tau_sensed, v_m, tau_d)``
        with ``tau_d = reference(t)``. Returns arrays ``t``, ``tau_d``, ``tau`` (true, end of
        the cycle), ``tau_sensed`` and ``u`` (one entry per cycle, before the cycle's step)."""
        n = int(round(duration / self.h))
        out = {key: np.empty(n) for key in ('t', 'tau_d', 'tau', 'tau_sensed', 'u')}
        for k in range(n):
            tau_d = reference(self.t)
            sensed = self.sensed_torque()
            u = controller(sensed, self.v_m, tau_d)
            out['t'][k] = self.t
            out['tau_d'][k] = tau_d
            out['tau'][k] = self.tau
            out['tau_sensed'][k] = sensed
            out['u'][k] = u
            self.step(u)
        return out
