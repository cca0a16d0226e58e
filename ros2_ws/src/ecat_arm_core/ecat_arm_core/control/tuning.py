"""Default gains of the five torque controllers from the plant knowledge ``Dm``, ``Km``, ``h``.

Every gain follows from what a user knows before any contact, ``Dm_hat``, ``Km_hat``,
``tau_max``, the bus cycle ``h`` (the hardware's default I/O delay of one cycle and the torque
sensor's 0.07 Nm noise are in the loop the knobs were chosen on), through a formula with two
dimensionless knobs per law (a bandwidth in units of ``1/h``, a damping or a ratio). No law
knows the environment. The one stiffness assumption is a stated design range of the series
stiffness of actuator spring and environment, ``K_s = alpha*Km`` with ``alpha`` in
[ALPHA_ELASTIC, ALPHA_RIGID] = [0.05, 1] (from a soft foam to the joint's own spring alone),
and every law's knobs are chosen to be robust over it in the same way: on a tuning set that
is disjoint from what the bench reports (``scripts/tune_gains.py``: seed 7, environments of
2e6 N/m (rigid type) and 2e4 N/m (elastic type), where the reported runs use seed 1 and
1e6 / 5e3 N/m), by ONE rule for every law, with the same gains in both environments:

    minimise  J = sum over both environments of
                  t_s + 1000 ms/Nm * e_ss + 200 ms/% * max(0, M_p,max - 2 %)
    subject to  motor-torque ripple at rest (std, detrended) <= 5 % of tau_max,
                every step bounded (|tau| < 3*25 Nm),
                contact kept in a polishing tuning case: seed 7, a 2e4 N/m surface (the
                bench's: 5e3) with the impedance's k_e estimate 10 % off, joints 2, 4, 6 with
                their own gains by the same formulas, 12 s; mean |F_z - f_zd| <= 10 N over
                the stroke and every task joint's torque below its tau_max,

with ``t_s`` the mean 2 % settling time (a step that never settles counts its whole 1000 ms
segment), ``e_ss`` the mean steady-state error and ``M_p,max`` the largest overshoot of any
step. The contact constraint is checked per law in order of J (the lowest-J point that keeps
the contact is chosen). The knobs below are still the step-only choices: with the constraint
no TDC point keeps the contact and ADRC only at its slowest corner (docs/controllers.md, "What
the check found"); unresolved.
1 % overshoot of a 20 Nm step is 0.2 Nm, priced like 0.2 Nm of steady-state error; the
2 % allowance is the noise floor (the sensed torque's 0.07 Nm noise alone reads about 1.1 %).
docs/controllers.md has the grids (``docs/tuning_grid.csv``, written by the script), the
derivations and the choices.

PD-ADRC (eqs. 9-17). With the inner loop closed (``v_m' = wc*(v_d - v_m)``) and the
quasi-static series stiffness ``K_s = alpha*Km``, the torque loop is::

    s**2 + wc*(1 + alpha*Km*kd)*s + alpha*Km*wc*kp

The rule puts the same damping ``zeta`` at both ends of the design range ``alpha_r`` (stiffest),
``alpha_e`` (softest) and the natural frequency at ``alpha_r`` at ``w_r = bandwidth/h``. With
``A = wc``, ``B = wc*Km*kd``, ``C = wc*Km*kp``::

    C = w_r**2/alpha_r
    B = 2*zeta*w_r*(1 - sqrt(alpha_e/alpha_r))/(alpha_r - alpha_e)
    A = 2*zeta*w_r - alpha_r*B          (> 0 for any 0 < alpha_e < alpha_r)
    wc = A,   kd = B/(A*Km),   kp = C/(A*Km),   w0 = VELOCITY_ESO/h

The softest natural frequency is ``w_r*sqrt(alpha_e/alpha_r)``; in between the damping dips
below ``zeta``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from ecat_arm_core.parameters import Value

#: PD-ADRC: torque-loop natural frequency at the stiff end x 1/h, and its damping at both ends
#: of the design range (knobs chosen by scripts/tune_gains.py).
PD_ADRC_BANDWIDTH = 0.07
PD_ADRC_DAMPING = 1.0
#: The design range of the series stiffness K_s/Km, the same for every law: the joint's own
#: spring alone (the stiffest any environment can make it) down to a soft foam. Not measured.
ALPHA_RIGID = 1.0
ALPHA_ELASTIC = 0.05
#: Velocity ESO bandwidth x 1/h (the motor velocity is clean; the ZOH ESO is stable anyway).
VELOCITY_ESO = 1.0
#: Tracking differentiator filter factor h0, in samples (small-signal double pole at -1/h0).
TD_FILTER_SAMPLES = 1.5
#: Torque ADRC: controller bandwidth x 1/h and ESO bandwidth / controller bandwidth.
ADRC_BANDWIDTH = 0.02
ADRC_OBSERVER_RATIO = 64.0
#: DLR and PID: rigid natural frequency x 1/h and damping ratio; PID integral corner / wn.
DLR_BANDWIDTH = 0.3
DLR_DAMPING = 0.8
PID_BANDWIDTH = 0.1
PID_DAMPING = 1.4
PID_INTEGRAL_RATIO = 0.03
#: TDC error dynamics natural frequency x 1/h (critically damped) and m in units of Dm/Km
#: (g = m*Km/(2*Dm) must stay below sqrt(2) - 1 under one cycle of I/O delay, see Tdc; and the
#: second difference of the sensed torque that m multiplies turns sensor noise into ripple).
TDC_BANDWIDTH = 0.02
TDC_INERTIA_FRACTION = 0.4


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
    return {'td.h0': TD_FILTER_SAMPLES * plant.h,
            'td.r0': 2.0 * plant.tau_max * plant.km / plant.dm}


def pd_adrc_gains(plant: PlantKnowledge, alpha_r: float = ALPHA_RIGID,
                  alpha_e: float = ALPHA_ELASTIC, zeta: float = PD_ADRC_DAMPING,
                  bandwidth: float = PD_ADRC_BANDWIDTH) -> dict[str, Value]:
    """PD-ADRC gains by the rule of the module docstring: damping ``zeta`` at the series
    stiffnesses ``alpha_r*Km`` and ``alpha_e*Km``, natural frequency ``bandwidth/h`` at
    ``alpha_r``."""
    if not 0.0 < alpha_e < alpha_r <= 1.0:
        raise ValueError(f'need 0 < alpha_e < alpha_r <= 1, got alpha_e={alpha_e}, '
                         f'alpha_r={alpha_r}')
    if not (math.isfinite(zeta) and zeta > 0.0):
        raise ValueError(f'zeta must be positive, got {zeta}')
    w_r = bandwidth / plant.h
    rate = 2.0 * zeta * w_r * (1.0 - math.sqrt(alpha_e / alpha_r)) / (alpha_r - alpha_e)
    wc = 2.0 * zeta * w_r - alpha_r * rate
    return {'pd_adrc.w0': VELOCITY_ESO / plant.h, 'pd_adrc.wc': wc,
            'pd_adrc.kd': rate / (wc * plant.km),
            'pd_adrc.kp': w_r * w_r / (alpha_r * wc * plant.km), 'pd_adrc.use_vff': True}


def pd_adrc_loop_poles(kp: float, kd: float, wc: float,
                       series_stiffness: float) -> tuple[complex, complex]:
    """Roots of the quasi-static PD-ADRC torque loop
    ``s**2 + wc*(1 + K_s*kd)*s + K_s*wc*kp`` at series stiffness ``K_s`` (Nm/rad)."""
    b = wc * (1.0 + series_stiffness * kd)
    c = series_stiffness * wc * kp
    root = complex(b * b - 4.0 * c) ** 0.5
    return ((-b + root) / 2.0, (-b - root) / 2.0)


def adrc_gains(plant: PlantKnowledge, bandwidth: float = ADRC_BANDWIDTH,
               observer_ratio: float = ADRC_OBSERVER_RATIO) -> dict[str, Value]:
    """Double closed-loop pole at ``-wc = -bandwidth/h``, ESO poles at
    ``-observer_ratio*wc``."""
    wc = bandwidth / plant.h
    return {'adrc.wc': wc, 'adrc.w0': observer_ratio * wc}


def dlr_gains(plant: PlantKnowledge, bandwidth: float = DLR_BANDWIDTH,
              damping: float = DLR_DAMPING) -> dict[str, Value]:
    """Rigid loop ``(Dm/Km) s**2 + d_s s + (1 + k_t)`` at ``wn = bandwidth/h``, ``damping``
    (Bm neglected)."""
    wn = bandwidth / plant.h
    return {'dlr.k_t': max(0.0, wn * wn * plant.dm / plant.km - 1.0),
            'dlr.d_s': 2.0 * damping * wn * plant.dm / plant.km}


def tdc_gains(plant: PlantKnowledge, bandwidth: float = TDC_BANDWIDTH,
              inertia_fraction: float = TDC_INERTIA_FRACTION) -> dict[str, Value]:
    """``m = inertia_fraction*Dm/Km``, error dynamics critically damped at
    ``wn = bandwidth/h``."""
    wn = bandwidth / plant.h
    return {'tdc.m': inertia_fraction * plant.dm / plant.km, 'tdc.k_p': wn * wn,
            'tdc.k_d': 2.0 * wn}


def pid_gains(plant: PlantKnowledge, bandwidth: float = PID_BANDWIDTH,
              damping: float = PID_DAMPING,
              integral_ratio: float = PID_INTEGRAL_RATIO) -> dict[str, Value]:
    """P and D as DLR's rule at ``wn = bandwidth/h``, ``damping``; integral corner at
    ``integral_ratio*wn``."""
    wn = bandwidth / plant.h
    kp = max(0.0, wn * wn * plant.dm / plant.km - 1.0)
    return {'pid.kp': kp, 'pid.kd': 2.0 * damping * wn * plant.dm / plant.km,
            'pid.ki': integral_ratio * wn * (1.0 + kp)}


def default_gains(plant: PlantKnowledge) -> dict[str, Value]:
    """Every controller's gains plus the plant knowledge, as servo parameter values (by their
    names: ``dm_hat``, ``td.h0``, ``pd_adrc.kp``, ...)."""
    gains: dict[str, Value] = {'dm_hat': plant.dm, 'km_hat': plant.km,
                               'tau_limit': plant.tau_max}
    for rule in (td_gains, pd_adrc_gains, adrc_gains, dlr_gains, tdc_gains, pid_gains):
        gains.update(rule(plant))
    return gains
