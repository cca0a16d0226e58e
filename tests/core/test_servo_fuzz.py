"""Fuzz test of the joint torque servo: any inputs and parameter changes give a bounded, finite
motor torque command, and non-finite inputs hold the last output (TorqueServo's contract)."""
from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ecat_arm_core.control.registry import CONTROLLERS
from ecat_arm_core.control.servo import TorqueServo, servo_parameters
from ecat_arm_core.parameters import ParamSpec

_SPECIAL = [math.nan, math.inf, -math.inf, 1e308, -1e308, 5e-324, -5e-324, 0.0, 1e6, -1e6]
signals = st.one_of(st.sampled_from(_SPECIAL), st.floats(-500.0, 500.0),
                    st.floats(allow_nan=True, allow_infinity=True, allow_subnormal=True))
_TUNABLE = [s for s in servo_parameters() if not s.read_only]
_LAWS = tuple(CONTROLLERS)


def _in_range(spec: ParamSpec) -> st.SearchStrategy:
    if isinstance(spec.default, bool):
        return st.booleans()
    if isinstance(spec.default, str):
        return st.sampled_from(spec.choices)
    low, high = spec.low, spec.high
    return st.one_of(st.sampled_from([low, high, spec.default]),
                     st.floats(low, high))


def _out_of_range(spec: ParamSpec) -> st.SearchStrategy:
    if isinstance(spec.default, bool):
        return st.sampled_from([1.0, 'yes'])
    if isinstance(spec.default, str):
        return st.sampled_from(['', 'lqr', 3.0])
    below = st.floats(max_value=spec.low, exclude_max=True, allow_infinity=False,
                      allow_nan=False)
    above = st.floats(min_value=spec.high, exclude_min=True, allow_infinity=False,
                      allow_nan=False)
    return st.one_of(below, above, st.sampled_from([math.nan, math.inf, -math.inf]))


@st.composite
def parameter_change(draw) -> tuple[str, object, bool]:
    spec = draw(st.sampled_from(_TUNABLE))
    valid = draw(st.booleans())
    value = draw(_in_range(spec) if valid else _out_of_range(spec))
    return spec.name, value, valid


operations = st.lists(st.one_of(
    st.tuples(st.just('step'), signals, signals, signals, signals),
    st.tuples(st.just('step'), st.floats(-200, 200), st.floats(-5, 5), st.floats(-200, 200),
              st.floats(-5, 5)),
    st.tuples(st.just('set'), parameter_change()),
    st.tuples(st.just('reset'), signals, signals, signals),
), min_size=1, max_size=60)


@settings(max_examples=250, deadline=None)
@given(controller=st.sampled_from(_LAWS), cycle_time=st.sampled_from([1e-3, 2.5e-4]),
       ops=operations)
def test_servo_output_is_finite_and_within_the_torque_limit(controller, cycle_time, ops):
    servo = TorqueServo({'joint': 'joint4', 'controller': controller}, cycle_time)
    last = 0.0
    for op in ops:
        if op[0] == 'step':
            tau, v_m, tau_d, v_ff = op[1:]
            rejected = servo.rejected_samples
            u = servo.step(tau, v_m, tau_d, v_ff)
            limit = float(servo.params['tau_limit'])
            assert math.isfinite(u), f'non-finite output {u} for inputs {op[1:]}'
            assert abs(u) <= limit, f'|u|={abs(u)} beyond tau_limit={limit}'
            if not all(math.isfinite(x) for x in op[1:]):
                # Held (the documented answer to a bad sample), within a lowered limit.
                assert u == last or (abs(u) < abs(last) and u * last >= 0.0)
                assert servo.rejected_samples == rejected + 1
            last = u
        elif op[0] == 'set':
            name, value, valid = op[1]
            if valid:
                try:
                    servo.set_params({name: value})
                except ValueError:
                    pass  # a combination check may refuse an in-range value
            else:
                with pytest.raises(ValueError):
                    servo.set_params({name: value})
        else:
            tau, v_m, u0 = op[1:]
            if all(math.isfinite(x) for x in op[1:]):
                servo.reset(tau, v_m, u0)
                last = servo.u
                assert abs(last) <= float(servo.params['tau_limit'])
            else:
                with pytest.raises(ValueError, match='reset'):
                    servo.reset(tau, v_m, u0)


@pytest.mark.parametrize('controller', _LAWS)
def test_lowered_torque_limit_holds_when_the_law_overflows(controller):
    """Found by the fuzz test: a step that applies a lower ``tau_limit`` and whose law output
    overflows (huge finite inputs) must still return a command within the new limit."""
    servo = TorqueServo({'joint': 'joint4', 'controller': controller}, 1e-3)
    servo.step(0.0, 0.0, 0.0, 0.0)
    assert servo.step(0.0, 0.0, 1e6, 0.0) == 176.0  # saturated at the default limit
    servo.set_params({'tau_limit': 10.0})
    u = servo.step(1e308, 1e308, 0.0, 0.0)
    assert math.isfinite(u) and abs(u) <= 10.0
