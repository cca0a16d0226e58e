"""ParameterBinding: every parameter is readable whatever its value, empty lists included, from
a default, from a composed node's overrides and from a parameter file (where rcl gives `[]` no
type); list values set later get their spec's array type; the spec still refuses bad items."""
from __future__ import annotations

import pytest

from ecat_arm_core.parameters import ParamSpec

pytestmark = pytest.mark.ros

SPECS = (
    ParamSpec('nodes', [], 'read-only, empty by default', item_type=str, read_only=True),
    ParamSpec('axes', ['x', 'z'], 'not empty by default', item_type=str, choices=('x', 'y', 'z')),
    ParamSpec('gains', [], 'settable, empty by default', low=0.0, high=10.0, item_type=float),
    ParamSpec('scale', 1.0, 'a scalar stays statically typed', 0.0, 2.0),
)


def _node(context, overrides=()):
    import rclpy
    return rclpy.create_node('bound', context=context, parameter_overrides=list(overrides))


def _readable(node, names):
    """What rclpy's get_parameters service answers: every value, or nothing at all."""
    return {p.name: (p.type_.name, list(p.value) if isinstance(p.value, (list, tuple)) or
                     hasattr(p.value, 'tolist') else p.value) for p in node.get_parameters(names)}


def test_empty_lists_are_declared_readable_and_set_typed(rclpy_context) -> None:
    from rclpy.parameter import Parameter

    from ecat_arm.runtime.parameter_binding import ParameterBinding
    node = _node(rclpy_context, [Parameter('axes', value=[])])  # a composed node's override
    try:
        binding = ParameterBinding(node, SPECS)
        assert binding.values == {'nodes': [], 'axes': [], 'gains': [], 'scale': 1.0}
        got = _readable(node, ['nodes', 'axes', 'gains', 'scale'])
        assert {k: v[1] for k, v in got.items()} == binding.values
        results = node.set_parameters([Parameter('gains', value=[1, 2]),
                                       Parameter('axes', value=['y'])])
        assert all(r.successful for r in results), results
        assert _readable(node, ['gains', 'axes']) == {'gains': ('DOUBLE_ARRAY', [1.0, 2.0]),
                                                      'axes': ('STRING_ARRAY', ['y'])}
        assert node.set_parameters([Parameter('gains', value=[])])[0].successful
        assert _readable(node, ['gains']) == {'gains': ('DOUBLE_ARRAY', [])}
        assert binding.values['gains'] == [] and binding.values['axes'] == ['y']
        for name, value, reason in (('gains', ['a'], 'gains items must be numbers'),
                                    ('gains', [1.0, 11.0], 'gains=11 is above its range'),
                                    ('axes', ['w'], 'axes items must be among x, y, z'),
                                    ('nodes', ['hardware'], 'read-only'),
                                    ('scale', 'big', 'wrong parameter type')):
            result = node.set_parameters([Parameter(name, value=value)])[0]
            assert not result.successful and reason in result.reason.lower(), result
        assert binding.values == {'nodes': [], 'axes': ['y'], 'gains': [], 'scale': 1.0}
    finally:
        node.destroy_node()


def test_an_empty_list_from_a_parameter_file_is_the_empty_list(tmp_path, ros_env) -> None:
    import rclpy

    from ecat_arm.runtime.parameter_binding import ParameterBinding
    params = tmp_path / 'p.yaml'
    params.write_text("bound:\n  ros__parameters:\n    nodes: []\n    axes: []\n"
                      "    gains: [0.5, 2.0]\n")
    context = rclpy.Context()
    rclpy.init(args=['--ros-args', '--params-file', str(params)], context=context,
               domain_id=int(ros_env['ROS_DOMAIN_ID']))
    try:
        node = _node(context)
        binding = ParameterBinding(node, SPECS)
        assert binding.values == {'nodes': [], 'axes': [], 'gains': [0.5, 2.0], 'scale': 1.0}
        got = _readable(node, ['nodes', 'axes', 'gains'])
        assert {k: v[1] for k, v in got.items()} == {'nodes': [], 'axes': [],
                                                     'gains': [0.5, 2.0]}
        node.destroy_node()
    finally:
        rclpy.shutdown(context=context)
