"""``ecat-arm param set joint4_torque_servo pd_adrc.kp 0.05``: "applied at the next cycle, without
a bump"; a refused value changes nothing; "every accepted change is logged and, via
/parameter_events, recorded in the bag" (README, Change a gain live).

The servo says which cycle a change applies from (``applied from the state after t=...``: the
next state it answers). The bag holds every input the servo had (sensed torque, motor velocity
and torque actual, the desired torques), so its commands can be replayed in-process, bit for bit,
with the change at any cycle and without it:

- the live commands equal the replay with the change applied at that next cycle, and neither
  one cycle earlier nor one later;
- the cycle that applies the change commands exactly what the old law commands at that sample
  (the jump against the old law is zero, its bound), the new gain shows from the cycle after.
"""
from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pytest
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock

from ecat_arm.bag.reader import BagReader
from ecat_arm.joint_state_codec import JointStateCodec
from ecat_arm.nodes.torque_servo import DesiredTorque, ServoCycle
from ecat_arm_core.config import parse_param_tree
from ecat_arm_core.parameters import joint_names

pytestmark = [pytest.mark.ros, pytest.mark.slow]
ECAT_ARM = [sys.executable, '-m', 'ecat_arm.cli']
SERVO = 'joint4_torque_servo'
NEW_KP = 0.002
H_NS = 1_000_000


class SimulatedTime:
    """The graph's /clock, seen from the test (best effort, newest only)."""

    def __init__(self, context, run: subprocess.Popen, output: Path) -> None:
        import rclpy
        self.node = rclpy.create_node('test_clock_watch', context=context)
        self.t_ns = -1
        newest = QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT)
        self.node.create_subscription(Clock, '/clock', self._on_clock, newest)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self._run, self._output = run, output

    def _on_clock(self, msg: Clock) -> None:
        self.t_ns = msg.clock.sec * 1_000_000_000 + msg.clock.nanosec

    def wait_until(self, condition: Callable[[], bool], what: str, timeout: float = 180) -> None:
        deadline = time.monotonic() + timeout
        while not condition():
            if self._run.poll() is not None:
                pytest.fail(f'the run ended ({self._run.returncode}) before {what}:\n'
                            + self._output.read_text()[-3000:])
            if time.monotonic() > deadline:
                pytest.fail(f'no {what} within {timeout} s (simulated time {self.t_ns} ns):\n'
                            + self._output.read_text()[-3000:])
            self.executor.spin_once(timeout_sec=0.05)

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()


def _param_set(value: str, env: dict[str, str]) -> subprocess.CompletedProcess:
    return subprocess.run([*ECAT_ARM, 'param', 'set', SERVO, 'pd_adrc.kp', value], env=env,
                          capture_output=True, text=True, timeout=120)


def _replay(bag: BagReader, params: dict, change_at: int | None) -> dict[int, bytes]:
    """The servo's commands computed in-process from the bag's inputs, in the graph's order
    (answer the state of t_k with the desired torque of t_{k-1}, then take that of t_k), with
    ``pd_adrc.kp = NEW_KP`` set just before the state stamped ``change_at`` is answered."""
    names = list(joint_names())
    joint = names.index('joint4')
    codec = JointStateCodec(names)

    def by_stamp(topic: str) -> dict[int, bytes]:
        _log, stamps, data = bag.raw(topic)
        return dict(zip(stamps.tolist(), data))

    states, motors = by_stamp('/joint_states'), by_stamp('/motor_states')
    desired = by_stamp('/desired_joint_torques')
    servo, reader = ServoCycle(params, float(params['cycle_time'])), DesiredTorque('joint4')
    out = {}
    for t in sorted(states):
        if t == change_at:
            servo.servo.set_params({'pd_adrc.kp': NEW_KP})
        _s, _n, _q, _v, tau = codec.decode_joint(states[t], joint)
        _s, _n, _qm, v_m, tau_m = codec.decode_joint(motors[t], joint)
        out[t] = servo.answer(t, tau, v_m, tau_m)
        if t in desired:
            servo.receive_desired(*reader.read(desired[t]))
    return out


def test_a_live_gain_change_applies_at_the_next_cycle_without_a_bump_and_is_logged(
        ros_env, rclpy_context, processes, tmp_path) -> None:
    output = tmp_path / 'run.txt'
    with output.open('w') as out:
        run = subprocess.Popen(
            [*ECAT_ARM, 'run', 'torque_step_elastic', '--duration', '600', '--bag', 'bags/live',
             '--set', 'hardware.lockstep_timeout=30'],
            env=ros_env, cwd=tmp_path, stdout=out, stderr=subprocess.STDOUT,
            start_new_session=True)
    processes.append(run)
    clock = SimulatedTime(rclpy_context, run, output)
    try:
        clock.wait_until(lambda: clock.t_ns >= 300 * H_NS, 'simulated t = 0.3 s')
        refused = _param_set('-3', ros_env)
        assert refused.returncode == 1, refused.stdout + refused.stderr
        assert 'refused' in refused.stdout and 'pd_adrc.kp' in refused.stdout
        accepted = _param_set(str(NEW_KP), ros_env)
        assert accepted.returncode == 0, accepted.stdout + accepted.stderr
        clock.t_ns = -1  # what it held is from before the two requests
        clock.wait_until(lambda: clock.t_ns >= 0, 'the simulated time after the change')
        set_by = clock.t_ns
        clock.wait_until(lambda: clock.t_ns >= set_by + 300 * H_NS, '0.3 s more after the change')
    finally:
        clock.close()
    os.killpg(run.pid, signal.SIGINT)
    assert run.wait(timeout=120) == 0, output.read_text()[-3000:]  # Ctrl-C is a clean stop
    bag = BagReader(tmp_path / 'bags' / 'live')
    assert bag.complete

    # Logged: one line and one /parameter_events entry for the accepted change, none for the
    # refused one (which never reached the servo's state).
    events = [m.data for m in bag.messages(['/parameter_events'], raw=False)
              if m.data.node == f'/{SERVO}' and m.data.changed_parameters]
    assert len(events) == 1
    [change] = events[0].changed_parameters
    assert change.name == 'pd_adrc.kp' and change.value.double_value == NEW_KP
    event_ns = events[0].stamp.sec * 1_000_000_000 + events[0].stamp.nanosec
    lines = [m.data.msg for m in bag.messages(['/rosout'], raw=False) if m.data.name == SERVO]
    log = (tmp_path / 'bags' / 'live' / 'log.txt').read_text()
    assert [line for line in lines if 'parameters changed' in line] == [
        f'parameters changed: pd_adrc.kp={NEW_KP}']
    assert log.count(f'parameters changed: pd_adrc.kp={NEW_KP}') == 1
    assert not [line for line in lines if '-3' in line] and 'pd_adrc.kp=-3' not in log
    applied = [re.fullmatch(r'applied from the state after t=(\d+\.\d{6}) s', line)
               for line in lines if line.startswith('applied from')]
    assert len(applied) == 1 and applied[0] is not None, lines
    assert log.count('applied from the state after') == 1
    applied_at = round(float(applied[0].group(1)) * 1e6) * 1000 + H_NS  # the next state
    # The event's stamp is the servo's clock when it accepted: the last /clock its graph took,
    # at most a cycle or two behind the states it has answered.
    assert 0 <= applied_at - event_ns <= 2 * H_NS, (applied_at, event_ns)

    # The next cycle, exactly: the live commands are the replay with the change there, not a
    # cycle earlier or later.
    params = parse_param_tree(bag.run_info().run_parameters, 'the bag')[SERVO]
    _log, stamps, data = bag.raw('/joint4/motor_torque_command')
    live = dict(zip(stamps.tolist(), data))
    assert applied_at + 200 * H_NS < max(live)
    replayed = _replay(bag, params, applied_at)
    mismatched = [t for t in live if replayed[t] != live[t]]
    assert not mismatched, f'{len(mismatched)} commands differ from the replay, first at ' \
        f't={min(mismatched)} ns (change at {applied_at})'
    for wrong in (applied_at - H_NS, applied_at + H_NS):
        other = _replay(bag, params, wrong)
        assert any(other[t] != live[t] for t in live), f'a change at {wrong} fits too'

    # Without a bump: the applying cycle commands what the old law would have (the replay
    # without the change) at that very sample; the new gain shows from the cycle after.
    old = _replay(bag, params, None)
    effort = JointStateCodec(['joint4'], with_position=False, with_velocity=False)

    def u(commands: dict[int, bytes], t: int) -> float:
        return effort.decode_joint(commands[t], 0)[4]

    assert all(live[t] == old[t] for t in live if t <= applied_at)
    assert u(live, applied_at) == u(old, applied_at)  # jump against the old law: 0
    assert live[applied_at + H_NS] != old[applied_at + H_NS]
    later = [t for t in live if t > applied_at]
    assert max(abs(u(live, t) - u(old, t)) for t in later) > 0.05  # the gain did change
