"""ROS parameters declared from :class:`ecat_arm_core.parameters.ParamSpec` tables.

The pattern of demo_nodes_py ``parameters/set_parameters_callback.py``: parameters are declared in
``__init__``, a set request is validated in the on-set callback (which returns the reason for a
refusal, leaving the old value in place), and an accepted change is applied in the post-set
callback, so the node's own state only ever sees validated values.

List parameters are declared dynamically typed: rclpy types an empty list as a byte array
whatever the descriptor says (rclpy issue 912), and rcl reads ``[]`` from a parameter file or
``-p name:=[]`` as a value of no type, which a statically typed declaration leaves unreadable
(and rclpy's get_parameters service then answers nothing for the whole request). Their spec,
checked in the on-set callback, is their type; a pre-set callback gives every value set later
the spec's array type.
"""
from __future__ import annotations

from collections.abc import Callable, Iterable

from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    SetParametersResult,
)
from rclpy.node import Node
from rclpy.parameter import Parameter

from ecat_arm_core.parameters import ParamSpec, Value, spec_table

_LIST_TYPES = {float: Parameter.Type.DOUBLE_ARRAY, str: Parameter.Type.STRING_ARRAY}


def descriptor(spec: ParamSpec) -> ParameterDescriptor:
    """The ROS descriptor of a spec: description, read-only flag and numeric range."""
    d = ParameterDescriptor(description=spec.description, read_only=spec.read_only)
    if spec.choices and spec.kind is str:
        d.additional_constraints = 'one of: ' + ', '.join(spec.choices)
    if spec.low is not None and spec.high is not None:
        if spec.kind is float:
            d.floating_point_range = [FloatingPointRange(
                from_value=float(spec.low), to_value=float(spec.high), step=0.0)]
        elif spec.kind is int:
            d.integer_range = [IntegerRange(
                from_value=int(spec.low), to_value=int(spec.high), step=1)]
    return d


class ParameterBinding:
    """Declares ``specs`` on ``node`` and keeps ``values`` equal to the accepted parameters.

    ``on_change(changed)`` runs in the post-set callback with the names and new values of an
    accepted change (also once from the constructor with every value). ``validate_extra``
    may refuse a change that is valid parameter by parameter but not as a whole (return reason).
    """

    def __init__(self, node: Node, specs: Iterable[ParamSpec],
                 on_change: Callable[[dict[str, Value]], None] | None = None,
                 validate_extra: Callable[[dict[str, Value]], str | None] | None = None) -> None:
        self._node = node
        self.specs = spec_table(specs)
        self._on_change = on_change
        self._validate_extra = validate_extra
        self.values: dict[str, Value] = {}
        for spec in self.specs.values():
            if spec.kind is list:
                value = self._declare_list(spec)
            else:
                value = node.declare_parameter(spec.name, spec.default, descriptor(spec)).value
            reason = spec.check(_plain(value))
            if reason:
                raise ValueError(f'{node.get_name()}: {reason}')
            self.values[spec.name] = spec.coerce(_plain(value))
        if validate_extra is not None:
            reason = validate_extra(dict(self.values))
            if reason:
                raise ValueError(f'{node.get_name()}: {reason}')
        node.add_pre_set_parameters_callback(self._type_lists)
        node.add_on_set_parameters_callback(self._check)
        node.add_post_set_parameters_callback(self._apply)
        if on_change is not None:
            on_change(dict(self.values))

    def _declare_list(self, spec: ParamSpec) -> object:
        """Declare a list parameter; returns its value (an untyped empty override is [])."""
        d = descriptor(spec)
        d.dynamic_typing = True
        # rclpy has no public view of the overrides: an untyped one (rcl's empty list) would
        # declare the parameter without a value, so it is declared as the empty list instead.
        override = self._node._parameter_overrides.get(spec.name)
        if override is not None and override.type_ is Parameter.Type.NOT_SET:
            return self._node.declare_parameter(spec.name, [], d, ignore_override=True).value
        return self._node.declare_parameter(spec.name, spec.default, d).value

    def _type_lists(self, params: list[Parameter]) -> list[Parameter]:
        """Pre-set: a valid list value gets its spec's array type ([] and [1, 2] included)."""
        typed = []
        for p in params:
            spec = self.specs.get(p.name)
            if spec is not None and spec.kind is list and spec.check(_plain(p.value)) is None:
                p = Parameter(p.name, _LIST_TYPES[spec.item_type or str],
                              spec.coerce(_plain(p.value)))
            typed.append(p)
        return typed

    def _check(self, params: list[Parameter]) -> SetParametersResult:
        proposed = dict(self.values)
        for p in params:
            spec = self.specs.get(p.name)
            if spec is None:
                continue  # not ours (use_sim_time and friends)
            if spec.read_only:
                return SetParametersResult(
                    successful=False, reason=f'{p.name} is fixed while the node runs')
            reason = spec.check(_plain(p.value))
            if reason:
                return SetParametersResult(successful=False, reason=reason)
            proposed[p.name] = spec.coerce(_plain(p.value))
        if self._validate_extra is not None:
            reason = self._validate_extra(proposed)
            if reason:
                return SetParametersResult(successful=False, reason=reason)
        return SetParametersResult(successful=True)

    def _apply(self, params: list[Parameter]) -> None:
        changed: dict[str, Value] = {}
        for p in params:
            spec = self.specs.get(p.name)
            if spec is not None:
                self.values[p.name] = changed[p.name] = spec.coerce(_plain(p.value))
        if changed:
            self._node.get_logger().info(
                'parameters changed: ' + ', '.join(f'{k}={v}' for k, v in changed.items()))
            if self._on_change is not None:
                self._on_change(changed)


def _plain(value: object) -> object:
    """array.array and tuples from rclpy as plain lists."""
    if value is not None and not isinstance(value, (bool, int, float, str, list)):
        return list(value)  # type: ignore[call-overload]
    return value
