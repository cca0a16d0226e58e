"""``ecat-arm param list|get|set NODE [NAME [VALUE]]``: parameters of a running node.

What ``ros2 param`` does (it is not available from pip), through the node's standard parameter
services. VALUE is read as YAML and converted to the parameter's declared type (``400`` sets a
double parameter to 400.0). A refused value prints the node's reason and exits 1; a node that
does not answer exits 1; bad arguments exit 2.

``list`` prints every parameter with its value. rclpy answers a get request naming a parameter
declared without a value with no values at all; ``list`` then asks for each parameter on its
own and names the ones it cannot read (exit 1).
"""
from __future__ import annotations

import argparse

import yaml

from ecat_arm.cli import UsageError

TIMEOUT = 5.0


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument('action', choices=['list', 'get', 'set'])
    p.add_argument('node', help='node name, e.g. joint4_torque_servo')
    p.add_argument('name', nargs='?', help='parameter name (get, set)')
    p.add_argument('value', nargs='?', help='new value (set), read as YAML')
    p.add_argument('--timeout', type=float, default=TIMEOUT, help='seconds to wait for the node')


def _python_value(pv) -> object:
    from rclpy.parameter import parameter_value_to_python
    value = parameter_value_to_python(pv)
    return list(value) if hasattr(value, 'tolist') or isinstance(value, tuple) else value


def _coerce(text: str, type_id: int) -> object:
    from rcl_interfaces.msg import ParameterType as T
    try:
        value = yaml.safe_load(text)
    except yaml.YAMLError:
        raise UsageError(f'cannot read value {text!r}') from None
    if type_id == T.PARAMETER_DOUBLE and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    if type_id == T.PARAMETER_DOUBLE_ARRAY and isinstance(value, list):
        return [float(v) if isinstance(v, int) and not isinstance(v, bool) else v for v in value]
    if type_id == T.PARAMETER_STRING and not isinstance(value, str):
        return text
    return value


def run(args: argparse.Namespace) -> int:
    if args.action in ('get', 'set') and not args.name:
        raise UsageError(f'param {args.action} needs a parameter NAME')
    if args.action == 'set' and args.value is None:
        raise UsageError('param set needs a VALUE')
    if args.action == 'list' and args.name:
        raise UsageError('param list takes only NODE')
    import rclpy
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient

    node_name = args.node.lstrip('/')
    rclpy.init()  # Jazzy's init is not a context manager
    try:
        node = rclpy.create_node('ecat_arm_param_client', start_parameter_services=False)
        try:
            client = AsyncParameterClient(node, node_name)
            if not client.wait_for_services(timeout_sec=args.timeout):
                print(f'ecat-arm param: node {node_name} is not running (no parameter services)')
                return 1

            def call(future):
                rclpy.spin_until_future_complete(node, future, timeout_sec=args.timeout)
                if not future.done():
                    raise UsageError(f'node {node_name} did not answer')
                return future.result()

            def get(names: list[str]) -> list:
                return list(call(client.get_parameters(names)).values)

            names = sorted(call(client.list_parameters()).result.names)
            if args.action == 'list':
                if not names:
                    print(f'ecat-arm param: {node_name} has no parameters')
                    return 1
                values = get(names)
                if len(values) != len(names):  # one of them cannot be read: ask one by one
                    values = [next(iter(get([name])), None) for name in names]
                unreadable = 0
                for name, pv in zip(names, values):
                    if pv is None or pv.type == 0:
                        unreadable += 1
                        print(f'{name}: <cannot be read: declared without a value>')
                    else:
                        print(f'{name}: {_python_value(pv)!r}')
                return 1 if unreadable else 0
            if args.name not in names:
                from ecat_arm_core.control.registry import RENAMED
                new = RENAMED.get(args.name)
                hint = f' (renamed, use {new})' if new in names else ''
                print(f'ecat-arm param: {node_name} has no parameter {args.name}{hint}')
                return 1
            got = get([args.name])
            if not got or got[0].type == 0:
                print(f'ecat-arm param: {node_name}: {args.name} cannot be read '
                      '(declared without a value)')
                return 1
            if args.action == 'get':
                print(_python_value(got[0]))
                return 0
            value = _coerce(args.value, got[0].type)
            try:
                param = Parameter(args.name, value=value)
            except TypeError as exc:
                raise UsageError(f'unsupported value {args.value!r}: {exc}') from None
            result = call(client.set_parameters([param])).results[0]
            if not result.successful:
                print(f'ecat-arm param: {node_name} refused {args.name}={args.value}: '
                      f'{result.reason}')
                return 1
            print(f'{node_name}: {args.name} = {value!r}')
            return 0
        finally:
            node.destroy_node()
    finally:
        rclpy.try_shutdown()
