"""Default gains of the five torque controllers from the plant knowledge ``Dm``, ``Km``, ``h``.

Every rule is a bandwidth rule in units of the sample rate ``1/h``; the fractions were chosen on
:class:`~ecat_arm_core.single_joint.SingleJointRig` (joint 4, 22 Nm stiction, sensor noise
0.07 Nm) by the same criterion for every law: the smallest sum of 2 % settling times plus
1000 x steady-state error over four 5 <-> 25 Nm steps in BOTH the braked and the elastic rig,
subject to overshoot < 10 % and a motor-torque ripple (std at rest) below 5 Nm where the law
can meet it. The same gains serve both environments. docs/controllers.md has the derivations
and the resulting step metrics.

PD-ADRC (eqs. 9-17). With the inner loop closed (``v_m' = wc*(v_d - v_m)``) and the
quasi-static series stiffness ``K_s = alpha*Km`` (rigid: ``alpha = 1``; link on foam:
``alpha = K_e/(Km + K_e)``) the torque loop is::

    s**2 + wc*(1 + alpha*Km*kd)*s + alpha*Km*wc*kp

``w_r = wc*(1 + Km*kd)`` (rigid) is the crossover of the torque-rate loop ``kd*tau'``, the
fastest loop, set by the delays: ``w_r = 0.3/h``. The rigid loop is made critically damped,
``s**2 + w_r*s + w_tau*w_r`` with ``w_tau = w_r/4`` (double pole at ``-w_r/2``). ``wc`` is the
remaining freedom: it sets the damping of the elastic loop at the design softness
``alpha_e`` (joint 4 on the foam: 800/(1.2e4 + 800) ~ 1/16) to ``zeta_e = 1``::

    wc = (2*zeta_e*sqrt(alpha_e*w_tau*w_r) - alpha_e*w_r) / (1 - alpha_e)
    kd = (w_r/wc - 1)/Km,    kp = w_tau*w_r/(wc*Km),    w0 = 1/h
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from ecat_arm_core.parameters import Value

#: Torque-rate loop crossover of PD-ADRC, x 1/h (ZOH + TD + ESO delays ~ 2.5 h).
PD_ADRC_RATE_LOOP = 0.3
#: Rigid PD-ADRC loop: w_r/w_tau (4: critically damped double pole at -w_r/2).
PD_ADRC_RATE_TO_TORQUE = 4.0
#: Design softness K_s/Km of the elastic environment and its damping ratio.
ALPHA_ELASTIC = 1.0 / 16.0
ZETA_ELASTIC = 1.0
#: Velocity ESO bandwidth x 1/h (the motor velocity is clean; the ZOH ESO is stable anyway).
VELOCITY_ESO = 1.0
#: Tracking differentiator filter factor h0, in samples (small-signal double pole at -1/h0).
TD_FILTER_SAMPLES = 1.5
#: Torque ADRC: controller bandwidth x 1/h and ESO bandwidth / controller bandwidth.
ADRC_BANDWIDTH = 0.13
ADRC_OBSERVER_RATIO = 3.0
#: DLR and PID: rigid natural frequency x 1/h and damping ratio; PID integral corner / wn.
DLR_BANDWIDTH = 0.4
DLR_DAMPING = 0.7
PID_BANDWIDTH = 0.3
PID_DAMPING = 0.7
PID_INTEGRAL_RATIO = 0.05
#: TDC error dynamics natural frequency x 1/h (critically damped) and M in units of Dm/Km
#: (1/8 of the stability bound 2*Dm/Km: the second difference of the sensed torque that M
#: multiplies puts ~16 Nm of ripple on the motor at M = Dm/Km with 0.07 Nm sensor noise).
TDC_BANDWIDTH = 0.03
TDC_INERTIA_FRACTION = 0.25


@dataclass(frozen=True)
class PlantKnowledge:
    """What a servo knows of its actuator: ``dm`` (kg m^2), ``km`` (Nm/rad), ``tau_max`` (Nm)
    and the bus cycle ``h`` (s)."""

    dm: float
    km: float
    tau_max: float
    h: float

    def __post_init__(self) -> None:
        for name in ('dm', 'km', 'tau_max', 'h'):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f'plant knowledge {name} must be positive, got {value}')


def td_gains(plant: PlantKnowledge) -> dict[str, Value]:
    """``h0 = 1.5*h``; ``r0 = 2*tau_max*Km/Dm``, the largest torque acceleration the motor can
    produce (a full command swing on the rotor), so the TD never clips a physical signal."""
    return {'h0': TD_FILTER_SAMPLES * plant.h, 'r0': 2.0 * plant.tau_max * plant.km / plant.dm}


def pd_adrc_gains(plant: PlantKnowledge, alpha_e: float = ALPHA_ELASTIC,
                  zeta_e: float = ZETA_ELASTIC) -> dict[str, Value]:
    """PD-ADRC gains by the rule of the module docstring."""
    if not 0.0 < alpha_e < 1.0:
        raise ValueError(f'alpha_e must be in (0, 1), got {alpha_e}')
    w_r = PD_ADRC_RATE_LOOP / plant.h
    w_tau = w_r / PD_ADRC_RATE_TO_TORQUE
    wc = (2.0 * zeta_e * math.sqrt(alpha_e * w_tau * w_r) - alpha_e * w_r) / (1.0 - alpha_e)
    if wc <= 0.0:
        raise ValueError(f'zeta_e={zeta_e} is below what the rate loop alone gives')
    return {'w0': VELOCITY_ESO / plant.h, 'wc': wc, 'kd': (w_r / wc - 1.0) / plant.km,
            'kp': w_tau * w_r / (wc * plant.km), 'use_vff': True}


def pd_adrc_rigid_poles(kp: float, kd: float, wc: float, km: float) -> tuple[complex, complex]:
    """Roots of the rigid quasi-static PD-ADRC loop ``s**2 + wc*(1 + km*kd)*s + km*wc*kp``."""
    b = wc * (1.0 + km * kd)
    c = km * wc * kp
    root = complex(b * b - 4.0 * c) ** 0.5
    return ((-b + root) / 2.0, (-b - root) / 2.0)


def adrc_gains(plant: PlantKnowledge) -> dict[str, Value]:
    """Double closed-loop pole at ``-wc``, ESO poles at ``-3*wc``."""
    wc = ADRC_BANDWIDTH / plant.h
    return {'adrc_wc': wc, 'adrc_w0': ADRC_OBSERVER_RATIO * wc}


def dlr_gains(plant: PlantKnowledge) -> dict[str, Value]:
    """Rigid loop ``(Dm/Km) s**2 + D_S s + (1 + K_T)`` at ``wn``, ``zeta`` (Bm neglected)."""
    wn = DLR_BANDWIDTH / plant.h
    return {'K_T': max(0.0, wn * wn * plant.dm / plant.km - 1.0),
            'D_S': 2.0 * DLR_DAMPING * wn * plant.dm / plant.km}


def tdc_gains(plant: PlantKnowledge) -> dict[str, Value]:
    """``M = 0.25*Dm/Km``, error dynamics critically damped at ``wn``."""
    wn = TDC_BANDWIDTH / plant.h
    return {'M': TDC_INERTIA_FRACTION * plant.dm / plant.km, 'K_P': wn * wn, 'K_D': 2.0 * wn}


def pid_gains(plant: PlantKnowledge) -> dict[str, Value]:
    """P and D as DLR's rule at ``wn``, ``zeta``; integral corner at ``0.05*wn``."""
    wn = PID_BANDWIDTH / plant.h
    kp = max(0.0, wn * wn * plant.dm / plant.km - 1.0)
    return {'pid_kp': kp, 'pid_kd': 2.0 * PID_DAMPING * wn * plant.dm / plant.km,
            'pid_ki': PID_INTEGRAL_RATIO * wn * (1.0 + kp)}


def default_gains(plant: PlantKnowledge) -> dict[str, Value]:
    """Every controller's gains plus the plant knowledge, as servo parameter values."""
    gains: dict[str, Value] = {'dm_hat': plant.dm, 'km_hat': plant.km,
                               'tau_limit': plant.tau_max}
    for rule in (td_gains, pd_adrc_gains, adrc_gains, dlr_gains, tdc_gains, pid_gains):
        gains.update(rule(plant))
    return gains
