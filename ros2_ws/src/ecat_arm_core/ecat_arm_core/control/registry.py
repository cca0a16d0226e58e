"""The controller registry: every torque law a servo can run, registered once.

A :class:`ControllerEntry` holds a law's class (built as ``law(gains, h)``), the builder of its
gains from the servo's parameter values, and the :class:`ParamSpec` of each of its own
parameters, named ``<law name>.<gain>`` in lower_snake_case (``pd_adrc.kp``, ``dlr.k_t``).
:func:`register` adds one; the servo's parameter table (its ``controller`` choices and every
law's gains, :func:`ecat_arm_core.control.servo.servo_parameters`) is derived from
:data:`CONTROLLERS`. README "Adding your own controller" shows a law added this way
(tests/core/test_registry.py runs it).

:data:`RENAMED` maps the flat names of the servo parameters before they were named per law to
their names now; the config loader and the servo refuse an old name with the new one.
"""
from __future__ import annotations

import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, Generic, TypeVar

from ecat_arm_core.actuator import ACTUATORS
from ecat_arm_core.control.controllers import (
    Adrc,
    AdrcGains,
    Dlr,
    DlrGains,
    Gains,
    PdAdrc,
    PdAdrcGains,
    Pid,
    PidGains,
    Tdc,
    TdcGains,
    TorqueController,
)
from ecat_arm_core.control.tuning import PlantKnowledge, default_gains
from ecat_arm_core.parameters import ParamSpec, Value

G = TypeVar('G', bound=Gains)

_J4 = ACTUATORS['joint4']
#: The defaults of the servo parameters: the tuning rule for joint 4's actuator at h = 1 ms.
_DEFAULTS: dict[str, Value] = default_gains(
    PlantKnowledge(_J4.rotor_inertia, _J4.stiffness, _J4.tau_max, 1e-3))

_NAME = re.compile(r'[a-z][a-z0-9_]*')


@dataclass(frozen=True)
class ControllerEntry(Generic[G]):
    """One law: its class, ``gains(values) -> G`` (values: the servo's complete, checked
    parameter values by name) and the specs of its own parameters."""

    law: type[TorqueController[G]]
    gains: Callable[[Mapping[str, Value]], G]
    parameters: tuple[ParamSpec, ...]

    @property
    def name(self) -> str:
        return self.law.name


#: Every registered law by name, in registration order (the order of the ``controller``
#: choices).
CONTROLLERS: dict[str, ControllerEntry[Any]] = {}


def register(entry: ControllerEntry[Any]) -> None:
    """Add a law under its ``name``. Refuses (ValueError) a name taken or not lower_snake_case,
    and a parameter not named ``<name>.<gain>``."""
    name = entry.name
    if not _NAME.fullmatch(name):
        raise ValueError(f'controller name {name!r} is not lower_snake_case')
    if name in CONTROLLERS:
        raise ValueError(f'controller {name!r} is registered already')
    for spec in entry.parameters:
        owner, dot, gain = spec.name.partition('.')
        if owner != name or not dot or not _NAME.fullmatch(gain):
            raise ValueError(f'controller {name}: parameter {spec.name!r} must be named '
                             f'{name}.<gain> (lower_snake_case)')
    CONTROLLERS[name] = entry


def default(name: str) -> float:
    """The default of a numeric servo parameter: the tuning rule for joint 4 at h = 1 ms."""
    return float(_DEFAULTS[name])


# ------------------------------------------------------------------------------ the five laws
def _pd_adrc_gains(p: Mapping[str, Value]) -> PdAdrcGains:
    return PdAdrcGains(float(p['pd_adrc.kp']), float(p['pd_adrc.kd']), float(p['pd_adrc.w0']),
                       float(p['pd_adrc.wc']), float(p['dm_hat']), bool(p['pd_adrc.use_vff']))


register(ControllerEntry(PdAdrc, _pd_adrc_gains, (
    ParamSpec('pd_adrc.kp', default('pd_adrc.kp'),
              'PD-ADRC outer torque loop P gain ((rad/s)/Nm)', 0.0, 10.0),
    ParamSpec('pd_adrc.kd', default('pd_adrc.kd'),
              'PD-ADRC outer torque loop D gain ((rad/s)/(Nm/s))', 0.0, 1.0),
    ParamSpec('pd_adrc.w0', default('pd_adrc.w0'), 'PD-ADRC velocity ESO bandwidth (rad/s)',
              1.0, 1e5),
    ParamSpec('pd_adrc.wc', default('pd_adrc.wc'),
              'PD-ADRC velocity loop bandwidth (rad/s); kAP = wc*dm_hat', 0.0, 1e4),
    ParamSpec('pd_adrc.use_vff', True, 'PD-ADRC: add the velocity feed-forward v_ff (eq. 17)'),
)))


def _adrc_gains(p: Mapping[str, Value]) -> AdrcGains:
    return AdrcGains(float(p['adrc.w0']), float(p['adrc.wc']), float(p['dm_hat']),
                     float(p['km_hat']))


register(ControllerEntry(Adrc, _adrc_gains, (
    ParamSpec('adrc.w0', default('adrc.w0'), 'ADRC torque ESO bandwidth (rad/s)', 1.0, 1e5),
    ParamSpec('adrc.wc', default('adrc.wc'), 'ADRC torque loop bandwidth (rad/s)', 0.0, 1e4),
)))


def _dlr_gains(p: Mapping[str, Value]) -> DlrGains:
    return DlrGains(float(p['dlr.k_t']), float(p['dlr.d_s']))


register(ControllerEntry(Dlr, _dlr_gains, (
    ParamSpec('dlr.k_t', default('dlr.k_t'),
              'DLR torque feedback gain (-): Dm/Dm_theta = 1 + k_t', 0.0, 100.0),
    ParamSpec('dlr.d_s', default('dlr.d_s'), 'DLR torque derivative gain (s)', 0.0, 1.0),
)))


def _tdc_gains(p: Mapping[str, Value]) -> TdcGains:
    return TdcGains(float(p['tdc.m']), float(p['tdc.k_p']), float(p['tdc.k_d']))


register(ControllerEntry(Tdc, _tdc_gains, (
    ParamSpec('tdc.m', default('tdc.m'),
              'TDC inertia estimate Dm/Km (s^2); stable for m < 2*Dm/Km', 1e-7, 1.0),
    ParamSpec('tdc.k_p', default('tdc.k_p'), 'TDC error stiffness (1/s^2)', 0.0, 1e7),
    ParamSpec('tdc.k_d', default('tdc.k_d'), 'TDC error damping (1/s)', 0.0, 1e4),
)))


def _pid_gains(p: Mapping[str, Value]) -> PidGains:
    return PidGains(float(p['pid.kp']), float(p['pid.ki']), float(p['pid.kd']),
                    float(p['tau_limit']))


register(ControllerEntry(Pid, _pid_gains, (
    ParamSpec('pid.kp', default('pid.kp'), 'PID proportional gain (-)', 0.0, 100.0),
    ParamSpec('pid.ki', default('pid.ki'), 'PID integral gain (1/s)', 0.0, 1e5),
    ParamSpec('pid.kd', default('pid.kd'), 'PID derivative gain on the measured torque (s)',
              0.0, 10.0),
)))

#: Old flat servo parameter name -> its name now.
RENAMED: dict[str, str] = {
    'r0': 'td.r0', 'h0': 'td.h0',
    'kp': 'pd_adrc.kp', 'kd': 'pd_adrc.kd', 'w0': 'pd_adrc.w0', 'wc': 'pd_adrc.wc',
    'use_vff': 'pd_adrc.use_vff',
    'adrc_w0': 'adrc.w0', 'adrc_wc': 'adrc.wc',
    'K_T': 'dlr.k_t', 'D_S': 'dlr.d_s',
    'M': 'tdc.m', 'K_P': 'tdc.k_p', 'K_D': 'tdc.k_d',
    'pid_kp': 'pid.kp', 'pid_ki': 'pid.ki', 'pid_kd': 'pid.kd',
}
