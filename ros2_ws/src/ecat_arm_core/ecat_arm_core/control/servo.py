"""``TorqueServo``: one joint's torque servo, any registered law, parameters changed live.

Per bus cycle (:meth:`TorqueServo.step`): the tracking differentiator (paper eq. 14) filters the
sensed torque, the active law (one of :data:`ecat_arm_core.control.registry.CONTROLLERS`)
computes the motor torque, which is saturated to ``±tau_limit``. The law's observers take the
torque applied over the last period: the drive's torque actual ``tau_applied`` when the caller
has it (the graph: /motor_states effort), else the servo's own last output (right only without
I/O delay, for unit use).

Bumpless changes: a parameter change (:meth:`TorqueServo.set_params`) is applied at the next
step. Observer and TD states carry over; a controller switch starts the new law from the current
measurements. Only a change that alters the law's output transfers: a controller switch or a
change of the active law's gains (TD, limit and blend settings act through continuous states or
not at all). On that step the output is what the old law commands at this very sample (its
states advanced on a copy, plus the blend offset still running); the new law takes over from
there: at once where its states can absorb the difference (the PID integrator; TDC is
incremental by construction), through an offset that decays with time constant ``blend_time``
for the algebraic laws (PD-ADRC, ADRC, DLR).

Non-finite inputs: a step whose inputs are not all finite changes no state and returns the last
output (counted in ``rejected_samples``); the drive keeps its previous target, as on a lost frame.
"""
from __future__ import annotations

import copy
import math
from collections.abc import Mapping
from typing import Any

from ecat_arm_core.control.controllers import ServoInputs, TorqueController
from ecat_arm_core.control.registry import CONTROLLERS, RENAMED, default
from ecat_arm_core.control.tracking_differentiator import TrackingDifferentiator
from ecat_arm_core.parameters import ParamSpec, Value, joint_names, spec_table


def servo_parameters() -> tuple[ParamSpec, ...]:
    """Every parameter of a servo: its own, then every registered law's
    (:data:`~ecat_arm_core.control.registry.CONTROLLERS`). Defaults: joint 4's actuator at
    h = 1 ms (control.tuning)."""
    own = (
        ParamSpec('joint', 'joint1', 'joint this servo drives', choices=tuple(joint_names()),
                  read_only=True),
        ParamSpec('controller', 'pd_adrc', 'torque control law', choices=tuple(CONTROLLERS)),
        # plant knowledge
        ParamSpec('dm_hat', default('dm_hat'),
                  'estimated rotor inertia Dm, link-referred (kg m^2)', 1e-3, 100.0),
        ParamSpec('km_hat', default('km_hat'), 'estimated joint stiffness Km (Nm/rad)',
                  10.0, 1e6),
        ParamSpec('tau_limit', default('tau_limit'), 'motor torque command limit (Nm)',
                  0.1, 5000.0),
        # tracking differentiator on the sensed torque (all laws)
        ParamSpec('td.r0', default('td.r0'), 'TD speed factor: acceleration bound of the '
                  'filtered torque (Nm/s^2)', 1.0, 1e9),
        ParamSpec('td.h0', default('td.h0'), 'TD filter factor (s), at least the cycle time',
                  1e-4, 0.1),
        ParamSpec('use_dtau_d', False, 'differentiate the desired torque with a second TD '
                  '(dtau_d, ddtau_d); otherwise they are 0'),
        ParamSpec('blend_time', 0.02, 'bumpless transfer: time constant with which the output '
                  'offset after a gain change or controller switch decays (s)', 0.0, 10.0),
    )
    return own + tuple(spec for entry in CONTROLLERS.values() for spec in entry.parameters)


def _num(values: Mapping[str, Value], name: str) -> float:
    value = values[name]
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f'{name} must be a number, got {value!r}')
    return float(value)


def servo_params_problem(values: Mapping[str, Value], cycle_time: float) -> str | None:
    """What is wrong with a complete set of servo values as a whole (None: nothing):
    the checks one parameter at a time cannot make, e.g. ``td.h0 >= cycle_time``."""
    h0 = _num({'td.h0': default('td.h0'), **values}, 'td.h0')
    if h0 < cycle_time * (1.0 - 1e-9):
        return f'td.h0={h0} must be at least the cycle time {cycle_time}'
    return None


def _build(p: Mapping[str, Value], h: float) -> TorqueController[Any]:
    entry = CONTROLLERS[str(p['controller'])]
    return entry.law(entry.gains(p), h)


class TorqueServo:
    """One joint torque servo at cycle time ``cycle_time`` (s).

    ``params`` maps servo parameter names (:func:`servo_parameters`) to values; missing ones
    take their defaults, names that are not servo parameters (a node's own) are ignored. Bad
    values and old parameter names (:data:`~ecat_arm_core.control.registry.RENAMED`) raise
    ValueError with the reason.
    """

    def __init__(self, params: Mapping[str, Value], cycle_time: float) -> None:
        if not (math.isfinite(cycle_time) and cycle_time > 0.0):
            raise ValueError(f'cycle_time must be a positive time, got {cycle_time}')
        self.h = cycle_time
        self._specs = spec_table(servo_parameters())
        values = {name: spec.default for name, spec in self._specs.items()}
        values.update(self._checked(params))
        self._problem(values)
        self.params: dict[str, Value] = values
        r0, h0 = _num(values, 'td.r0'), _num(values, 'td.h0')
        self.td = TrackingDifferentiator(cycle_time, r0, h0)
        self.reference_td = TrackingDifferentiator(cycle_time, r0, h0)
        self.controller = _build(values, cycle_time)
        self.u = 0.0
        self.offset = 0.0
        self.rejected_samples = 0
        self._take_cycle_values(values)
        self._pending: dict[str, Value] = {}
        self._started = False
        self._transfer = False
        self._reference_started = False

    # -- parameters ----------------------------------------------------------------------------
    def _checked(self, params: Mapping[str, Value]) -> dict[str, Value]:
        out: dict[str, Value] = {}
        for name, value in params.items():
            spec = self._specs.get(name)
            if spec is None:
                if name in RENAMED:
                    raise ValueError(f'{name}: renamed, use {RENAMED[name]}')
                continue
            reason = spec.check(value)
            if reason:
                raise ValueError(reason)
            out[name] = spec.coerce(value)
        return out

    def _problem(self, values: Mapping[str, Value]) -> None:
        reason = servo_params_problem(values, self.h)
        if reason:
            raise ValueError(reason)
        CONTROLLERS[str(values['controller'])].gains(values).check()

    def _take_cycle_values(self, values: Mapping[str, Value]) -> None:
        """What step() reads every cycle, taken out of the parameter dict once per change:
        the blend decay exp(-h/blend_time), the torque limit and use_dtau_d."""
        blend = _num(values, 'blend_time')
        self._decay = math.exp(-self.h / blend) if blend > 0.0 else 0.0
        self._limit = _num(values, 'tau_limit')
        self._use_dtau_d = bool(values['use_dtau_d'])

    def set_params(self, changed: Mapping[str, Value]) -> None:
        """Validate ``changed`` now (ValueError with the reason, nothing applied) and apply it
        at the next :meth:`step`, bumplessly (see the module docstring)."""
        checked = self._checked(changed)
        if 'joint' in checked and checked['joint'] != self.params['joint']:
            raise ValueError('joint is fixed while the servo runs')
        proposed = dict(self.params)
        proposed.update(self._pending)
        proposed.update(checked)
        self._problem(proposed)
        self._pending.update(checked)

    def _apply_pending(self, inputs: ServoInputs) -> float | None:
        """Apply the pending changes; the old law's output at this sample when the change
        alters the law's output (a transfer is due), else None."""
        changed = {k: v for k, v in self._pending.items() if v != self.params[k]}
        self._pending = {}
        if not changed:
            return None
        old_params = dict(self.params)
        self.params.update(changed)
        p = self.params
        name = str(p['controller'])
        old_entry = CONTROLLERS[self.controller.name]
        gains = CONTROLLERS[name].gains(p)
        u_old = None
        if name != self.controller.name or gains != old_entry.gains(old_params):
            old_law = copy.deepcopy(self.controller)
            u_old = old_law.update(inputs) + self.offset * self._decay
        if 'td.r0' in changed or 'td.h0' in changed:
            self.td.set_gains(_num(p, 'td.r0'), _num(p, 'td.h0'))
            self.reference_td.set_gains(_num(p, 'td.r0'), _num(p, 'td.h0'))
        if 'use_dtau_d' in changed:
            self._reference_started = False
        self._take_cycle_values(p)
        if name != self.controller.name:
            self.controller = _build(p, self.h)
            self.controller.reset(inputs)
        elif u_old is not None:
            self.controller.set_gains(gains)
        return u_old if u_old is None or math.isfinite(u_old) else self.u

    # -- the cycle -----------------------------------------------------------------------------
    def reset(self, tau: float, v_m: float, u: float = 0.0) -> None:
        """Start at rest from sensed torque ``tau``, motor velocity ``v_m`` and output ``u``:
        the TD holds ``tau``, the observers the equilibrium that ``u`` balances, and the first
        step continues from ``u`` (then blends into the law). A servo stepped without a reset
        starts this way with ``u = tau`` on its first step."""
        for name, value in (('tau', tau), ('v_m', v_m), ('u', u)):
            if not math.isfinite(value):
                raise ValueError(f'reset: {name} must be finite, got {value}')
        self.u = u
        self._held()
        self.offset = 0.0
        self.td.reset(tau)
        self._reference_started = False
        self.controller.reset(ServoInputs(tau, tau, 0.0, 0.0, v_m, tau, 0.0, 0.0, 0.0, self.u,
                                          self.u))
        self._started = True
        self._transfer = True

    def _held(self) -> float:
        """The last output, within the torque limit in force and a lower one accepted but not
        applied yet (a lowered limit holds at once, a raised one from the next step)."""
        limit = min(_num(self.params, 'tau_limit'), _num({**self.params, **self._pending},
                                                         'tau_limit'))
        self.u = min(max(self.u, -limit), limit)
        return self.u

    def step(self, tau: float, v_m: float, tau_d: float, v_ff: float = 0.0,
             tau_applied: float | None = None) -> float:
        """One cycle: sensed joint torque ``tau`` (torque sensor), motor velocity ``v_m``
        (link-referred), desired torque ``tau_d``, velocity feed-forward ``v_ff`` and the motor
        torque applied over the last period ``tau_applied`` (the drive's torque actual; None:
        the servo's last output, i.e. no I/O delay) → motor torque command, saturated to
        ±tau_limit. Non-finite inputs: the last output, no state change."""
        applied = self.u if tau_applied is None else tau_applied
        if not (math.isfinite(tau) and math.isfinite(v_m) and math.isfinite(tau_d)
                and math.isfinite(v_ff) and math.isfinite(applied)):
            self.rejected_samples += 1
            return self._held()
        if not self._started:
            self.reset(tau, v_m, tau)
            applied = self.u if tau_applied is None else tau_applied
        td = self.td
        td.update(tau)
        dtau_d = ddtau_d = 0.0
        if self._use_dtau_d:
            ref = self.reference_td
            if not self._reference_started:
                ref.reset(tau_d)
                self._reference_started = True
            ref.update(tau_d)
            dtau_d, ddtau_d = ref.rate, ref.accel
        inputs = ServoInputs(tau, td.value, td.rate, td.accel, v_m, tau_d, dtau_d, ddtau_d,
                             v_ff, applied, self.u)
        u_from = self._apply_pending(inputs) if self._pending else None
        if self._transfer:
            u_from = self.u  # a (re)start continues from the output it was given
            self._transfer = False
        u_law = self.controller.update(inputs)
        if not math.isfinite(u_law):
            # Only reachable through overflow of extreme gains: hold and restart the law.
            self.rejected_samples += 1
            self.controller.reset(inputs)
            self._transfer = True
            return self._held()
        if u_from is not None:
            self.offset = self.controller.transfer(u_from - u_law)
            u = u_from
        else:
            self.offset *= self._decay
            u = u_law + self.offset
        limit = self._limit
        self.u = min(max(u, -limit), limit)
        return self.u
