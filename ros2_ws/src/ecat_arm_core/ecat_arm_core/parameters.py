"""Parameter specifications shared by the ROS nodes, the config loader and the in-process runner.

Every node of the graph describes its parameters once, as a tuple of :class:`ParamSpec`. The ROS
wrapper turns a spec into a declared parameter with a descriptor and range; the config loader uses
the same specs to refuse unknown keys and bad values before anything starts; the in-process runner
resolves the same values without ROS. One description, three users, no drift.
"""
from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

# A parameter value: bool, int, float, str or a list of floats or strings. ParamSpec.check
# guarantees the kind at run time; statically it is Any so that call sites can say
# float(values['td.h0']) without a cast at every use.
Value = Any


@dataclass(frozen=True)
class ParamSpec:
    """One parameter: name (dotted for nesting), default, and what a valid value is.

    The type is the type of ``default``: ``float`` parameters also accept ints, lists are typed
    by ``item_type`` (``float`` or ``str``). ``low``/``high`` bound numbers (and the items of a
    float list), ``choices`` bounds strings (and items of a string list). ``read_only``
    parameters are fixed once the node runs (changing them needs a restart).
    """

    name: str
    default: Value
    description: str
    low: float | None = None
    high: float | None = None
    choices: tuple[str, ...] | None = None
    read_only: bool = False
    item_type: type | None = None

    @property
    def kind(self) -> type:
        return type(self.default)

    def check(self, value: object) -> str | None:
        """Return None when ``value`` is acceptable, else the reason it is refused."""
        kind = self.kind
        if kind is bool:
            return None if isinstance(value, bool) else f'{self.name} must be a bool, got {value!r}'
        if kind is int:
            if isinstance(value, bool) or not isinstance(value, int):
                return f'{self.name} must be an integer, got {value!r}'
            return self._check_range(float(value))
        if kind is float:
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                return f'{self.name} must be a number, got {value!r}'
            return self._check_range(float(value))
        if kind is str:
            if not isinstance(value, str):
                return f'{self.name} must be a string, got {value!r}'
            if self.choices is not None and value not in self.choices:
                return f'{self.name} must be one of {", ".join(self.choices)}, got {value!r}'
            return None
        if kind is list:
            if not isinstance(value, (list, tuple)):
                return f'{self.name} must be a list, got {value!r}'
            for item in value:
                reason = self._check_item(item)
                if reason:
                    return reason
            return None
        return f'{self.name}: unsupported parameter type {kind.__name__}'

    def _check_item(self, item: object) -> str | None:
        if self.item_type is str:
            if not isinstance(item, str):
                return f'{self.name} items must be strings, got {item!r}'
            if self.choices is not None and item not in self.choices:
                return f'{self.name} items must be among {", ".join(self.choices)}, got {item!r}'
            return None
        if isinstance(item, bool) or not isinstance(item, (int, float)):
            return f'{self.name} items must be numbers, got {item!r}'
        return self._check_range(float(item))

    def _check_range(self, x: float) -> str | None:
        if not math.isfinite(x):
            return f'{self.name} must be finite, got {x}'
        if self.low is not None and x < self.low:
            return f'{self.name}={x:g} is below its range [{self.low:g}, {self.high:g}]'
        if self.high is not None and x > self.high:
            return f'{self.name}={x:g} is above its range [{self.low:g}, {self.high:g}]'
        return None

    def coerce(self, value: Value) -> Value:
        """The value in the spec's own type (ints given for floats become floats)."""
        if self.kind is float:
            return float(value)
        if self.kind is list:
            if self.item_type is float:
                return [float(v) for v in value]
            return list(value)
        return value


def spec_table(specs: Iterable[ParamSpec]) -> dict[str, ParamSpec]:
    """Specs by name; refuses duplicates (a programming error)."""
    table: dict[str, ParamSpec] = {}
    for spec in specs:
        if spec.name in table:
            raise ValueError(f'duplicate parameter spec {spec.name}')
        table[spec.name] = spec
    return table


def defaults(specs: Iterable[ParamSpec]) -> dict[str, Value]:
    return {s.name: s.default for s in specs}


def flatten(tree: Mapping[str, object], prefix: str = '') -> dict[str, object]:
    """Nested YAML maps to dotted names, as rcl's parameter file parser does."""
    flat: dict[str, object] = {}
    for key, value in tree.items():
        name = f'{prefix}{key}'
        if isinstance(value, Mapping):
            flat.update(flatten(value, name + '.'))
        else:
            flat[name] = value
    return flat


def validate(specs: Mapping[str, ParamSpec], values: Mapping[str, object],
             where: str) -> dict[str, Value]:
    """Check every value against its spec; returns coerced values, raises ValueError on the first
    unknown name or bad value with a message that names ``where`` (node or file)."""
    out: dict[str, Value] = {}
    for name, value in values.items():
        spec = specs.get(name)
        if spec is None:
            raise ValueError(f'{where}: unknown parameter {name!r}')
        reason = spec.check(value)
        if reason:
            raise ValueError(f'{where}: {reason}')
        out[name] = spec.coerce(value)
    return out


def joint_names(n: int = 7) -> Sequence[str]:
    """The graph's joint names, joint1..jointN (mapped to URDF joints in the hardware config)."""
    return tuple(f'joint{i}' for i in range(1, n + 1))
