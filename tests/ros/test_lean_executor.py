"""LeanExecutor delivers every message in order, runs timers, and serves parameter services."""
from __future__ import annotations

import threading
import time

import pytest
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from std_msgs.msg import Int64

from ecat_arm.runtime.lean_executor import LeanExecutor
from ecat_arm.runtime.parameter_binding import ParameterBinding
from ecat_arm.topics import STATE_QOS
from ecat_arm_core.parameters import ParamSpec


class Echo(Node):
    def __init__(self, context):
        super().__init__('echo', context=context)
        self.got: list[int] = []
        self.raw_sizes: list[int] = []
        self.ticks = 0
        self.binding = ParameterBinding(self, (ParamSpec('gain', 1.0, 'g', 0.0, 10.0),))
        self.create_subscription(Int64, '/numbers', lambda m: self.got.append(m.data), STATE_QOS)
        self.create_subscription(Int64, '/numbers', lambda b: self.raw_sizes.append(len(b)),
                                 STATE_QOS, raw=True)
        self.create_timer(0.01, self._tick)

    def _tick(self):
        self.ticks += 1


def test_messages_timers_and_parameters(rclpy_context, ros_env) -> None:
    echo = Echo(rclpy_context)
    source = Node('source', context=rclpy_context)
    pub = source.create_publisher(Int64, '/numbers', STATE_QOS)
    executor = LeanExecutor(context=rclpy_context)
    executor.add_node(echo)
    executor.add_node(source)
    deadline = time.monotonic() + 10
    while pub.get_subscription_count() < 2 and time.monotonic() < deadline:
        executor.spin_once(0.05)
    for i in range(500):
        pub.publish(Int64(data=i))
        if i % 50 == 0:
            executor.spin_once(0.0)
    deadline = time.monotonic() + 10
    while len(echo.got) < 500 and time.monotonic() < deadline:
        executor.spin_once(0.05)
    assert echo.got == list(range(500))
    assert len(echo.raw_sizes) == 500 and set(echo.raw_sizes) == {12}  # CDR header + int64

    # A parameter client in another context (as `ecat-arm param` is) against the lean executor.
    other = Context()
    rclpy.init(context=other, domain_id=int(ros_env['ROS_DOMAIN_ID']))
    client_node = Node('client', context=other)
    client_exec = SingleThreadedExecutor(context=other)
    client_exec.add_node(client_node)
    results: dict[str, object] = {}

    def ask():
        client = AsyncParameterClient(client_node, 'echo')
        assert client.wait_for_services(timeout_sec=10)
        for value in (5.0, 50.0):
            future = client.set_parameters([Parameter('gain', value=value)])
            client_exec.spin_until_future_complete(future, timeout_sec=10)
            results[str(value)] = future.result().results[0]

    thread = threading.Thread(target=ask)
    thread.start()
    deadline = time.monotonic() + 20
    while thread.is_alive() and time.monotonic() < deadline:
        executor.spin_once(0.01)
    thread.join(timeout=1)
    try:
        assert results['5.0'].successful
        assert not results['50.0'].successful and 'out of range' in results['50.0'].reason
        assert echo.binding.values['gain'] == 5.0
        assert echo.ticks >= 5
    finally:
        client_exec.shutdown()
        client_node.destroy_node()
        rclpy.shutdown(context=other)
        echo.destroy_node()
        source.destroy_node()


def _in_thread(target) -> threading.Thread:
    thread = threading.Thread(target=target, daemon=True)
    thread.start()
    return thread


def test_spin_returns_on_shutdown(rclpy_context) -> None:
    executor = LeanExecutor(context=rclpy_context)
    node = Node('idle', context=rclpy_context)
    executor.add_node(node)
    spinning = _in_thread(executor.spin)
    deadline = time.monotonic() + 30
    while not executor._in_wait:  # blocked in its wait set: the case shutdown must wake
        assert spinning.is_alive() and time.monotonic() < deadline, 'spin() did not wait'
        time.sleep(0.001)
    executor.shutdown()
    spinning.join(timeout=30)
    assert not spinning.is_alive(), 'spin() did not return after shutdown()'
    node.destroy_node()


@pytest.mark.parametrize('timeout', [0.0, 0.05])
def test_spin_once_returns_when_nothing_is_ready(rclpy_context, timeout) -> None:
    executor = LeanExecutor(context=rclpy_context)
    node = Node('quiet', context=rclpy_context)
    executor.add_node(node)
    spinning = _in_thread(lambda: executor.spin_once(timeout))
    spinning.join(timeout=30)
    assert not spinning.is_alive(), f'spin_once({timeout}) blocked with nothing ready'
    executor.shutdown()
    node.destroy_node()


@pytest.mark.parametrize('executor_first', [True, False], ids=['run_node', 'composition'])
def test_teardown_destroys_the_node_in_either_order(rclpy_context, ros_env,
                                                    executor_first) -> None:
    """The handles the executor holds for its wait sets are let go at shutdown(), so the
    node goes from the graph whether it is destroyed after shutdown() (as run_node does) or
    before (as the composition does). Held, the node and its participant would outlive
    rclpy.shutdown() and be torn down while the interpreter exits, where it can hang."""
    executor = LeanExecutor(context=rclpy_context)
    node = Node('torn_down', context=rclpy_context)
    node.create_publisher(Int64, '/numbers', STATE_QOS)
    node.create_subscription(Int64, '/numbers', lambda _m: None, STATE_QOS)
    node.create_timer(0.01, lambda: None)
    executor.add_node(node)
    other = Context()
    rclpy.init(context=other, domain_id=int(ros_env['ROS_DOMAIN_ID']))
    watcher = Node('watcher', context=other)
    try:
        deadline = time.monotonic() + 30
        while 'torn_down' not in watcher.get_node_names():
            assert time.monotonic() < deadline, 'the node never showed in the graph'
            executor.spin_once(0.01)  # its handles are held in the wait sets now
        if executor_first:
            executor.shutdown()
            node.destroy_node()
        else:
            node.destroy_node()
            executor.shutdown()
        deadline = time.monotonic() + 30
        while 'torn_down' in watcher.get_node_names():
            assert time.monotonic() < deadline, 'the node outlived its teardown'
            time.sleep(0.01)
    finally:
        watcher.destroy_node()
        rclpy.shutdown(context=other)


def test_a_client_future_runs_its_done_callbacks_and_leaves_no_pending_request(
        rclpy_context) -> None:
    """The executor runs no tasks: it completes a client's future itself, so done callbacks
    (rclpy's removal of the pending request among them) run at once, not never."""
    from std_srvs.srv import Trigger
    server = Node('server', context=rclpy_context)
    server.create_service(Trigger, '/poke', lambda _req, res: setattr(res, 'success', True)
                          or res)
    caller = Node('caller', context=rclpy_context)
    client = caller.create_client(Trigger, '/poke')
    executor = LeanExecutor(context=rclpy_context)
    executor.add_node(server)
    executor.add_node(caller)
    try:
        deadline = time.monotonic() + 10
        while not client.service_is_ready() and time.monotonic() < deadline:
            executor.spin_once(0.05)
        called: list[bool] = []
        for _ in range(20):
            future = client.call_async(Trigger.Request())
            future.add_done_callback(lambda f: called.append(f.result().success))
            executor.spin_until_future_complete(future, timeout_sec=10)
        assert called == [True] * 20
        assert not client._pending_requests  # rclpy's table of requests awaiting an answer
    finally:
        executor.shutdown()
        caller.destroy_node()
        server.destroy_node()
