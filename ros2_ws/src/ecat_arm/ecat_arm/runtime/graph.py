"""The node kinds of the graph: which module implements a node name and which parameters it has.

Node names follow docs/design.md §2: ``hardware``, ``joint1_torque_servo`` …
``joint7_torque_servo``, ``impedance``, ``reference``, ``recorder``, ``foxglove``. Modules are
imported only when needed, so listing the graph does not start anything.
"""
from __future__ import annotations

import importlib
import re
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from ecat_arm_core.parameters import ParamSpec


@dataclass(frozen=True)
class NodeKind:
    module: str        # ecat_arm.<module>: has main(args), the node class and PARAMETERS
    class_name: str
    executable: str    # console script / lib/ecat_arm/<executable> on a ROS install


KINDS = {
    'hardware': NodeKind('ecat_arm.nodes.hardware', 'HardwareNode', 'hardware'),
    'servo': NodeKind('ecat_arm.nodes.torque_servo', 'TorqueServoNode', 'torque_servo'),
    'impedance': NodeKind('ecat_arm.nodes.impedance', 'ImpedanceNode', 'impedance'),
    'reference': NodeKind('ecat_arm.nodes.reference', 'ReferenceNode', 'reference'),
    'recorder': NodeKind('ecat_arm.nodes.recorder', 'RecorderNode', 'recorder'),
    'foxglove': NodeKind('ecat_arm.nodes.foxglove', 'FoxgloveNode', 'foxglove'),
}
_SERVO = re.compile(r'^joint([1-7])_torque_servo$')


def kind_of(node_name: str) -> str | None:
    if _SERVO.match(node_name):
        return 'servo'
    return node_name if node_name in KINDS and node_name != 'servo' else None


def servo_joint(node_name: str) -> str | None:
    m = _SERVO.match(node_name)
    return f'joint{m.group(1)}' if m else None


def module_of(node_name: str) -> Any:
    kind = kind_of(node_name)
    if kind is None:
        raise KeyError(node_name)
    return importlib.import_module(KINDS[kind].module)


def specs_for(node_name: str) -> Sequence[ParamSpec] | None:
    """The parameter specs of a node name (None for a name that is not a node of the graph)."""
    if kind_of(node_name) is None:
        return None
    specs = module_of(node_name).PARAMETERS
    joint = servo_joint(node_name)
    if joint is None:
        return specs
    # A servo's joint follows from its name: that is its default.
    return tuple(ParamSpec(s.name, joint, s.description, choices=s.choices, read_only=True)
                 if s.name == 'joint' else s for s in specs)


def create_node(node_name: str, **kwargs: Any) -> Any:
    """Instantiate a node of the graph in this process (composition)."""
    kind = kind_of(node_name)
    if kind is None:
        raise KeyError(node_name)
    cls = getattr(module_of(node_name), KINDS[kind].class_name)
    if kind == 'servo':
        return cls(node_name, **kwargs)
    return cls(**kwargs)
