"""Controller crash: SIGKILL of one servo process in the middle of the polishing graph
(``--processes``; joints 2, 4, 6 under impedance control on the foam).

Expected, in numbers: the killed joint's drive trips its command timeout (fault 0x8250; its
frames still come, so the ESC's sync-manager watchdog stays quiet) ``command_timeout`` (10 ms,
simulated) +- 1 cycle after its last command, torque off and brake closed; with
``fault.stop_all_on_fault`` (default) the other drives go to Quick stop active at the next
cycle, with quick stop option code 7 (default) torque off and brake closed at once; until the
command timeout the killed drive applies the last target it got; with every brake closed the
motors stay locked until the faults are reset, and the tool moves less than 5 mm; /diagnostics
names the drive and the cause; the recorder goes on and the bag holds every cycle. After the
servo is started again by hand with the run's parameters, ``/hardware/reset_faults`` and
``/hardware/enable`` bring every drive back to Operation enabled and the servo commands again.
"""
from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from conftest import cmdline, descendants
from ecat_arm.bag.reader import BagReader
from ecat_arm.topics import STATE_QOS
from ecat_arm_core.arm_model import ArmModel
from ecat_arm_core.config import base_parameters

pytestmark = [pytest.mark.ros, pytest.mark.slow]

H = 0.001
COMMAND_TIMEOUT = base_parameters()['hardware']['command_timeout']
MOST_TRAVEL = 0.005  # m, of the tool from the kill to the reset
ACTIVE = ('joint2', 'joint4', 'joint6')
SERVO = 'joint4_torque_servo'
#: Fast DDS's default participant profile for the restarted servo: an id beyond the run's.
RESTARTED_PROFILE = '''<?xml version="1.0" encoding="UTF-8"?>
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="restarted_servo" is_default_profile="true">
    <rtps><participantID>90</participantID></rtps>
  </participant>
</profiles>
'''


class Probe:
    """Watches /diagnostics (drive states, simulated time) and the servo's commands, and calls
    the hardware's services."""

    def __init__(self, context) -> None:
        self.node = Node('fault_probe', context=context)
        self.t = -1.0
        self.states: dict[str, str] = {}
        self.commands = 0
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diag, STATE_QOS)
        self.node.create_subscription(JointState, f'/{SERVO[:6]}/motor_torque_command',
                                      self._on_command, STATE_QOS)
        self.clients = {name: self.node.create_client(Trigger, f'/hardware/{name}')
                        for name in ('reset_faults', 'enable')}
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)

    def _on_diag(self, msg: DiagnosticArray) -> None:
        self.t = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
        for status in msg.status:
            values = {kv.key: kv.value for kv in status.values}
            if 'state' in values:
                self.states[status.hardware_id] = values['state']

    def _on_command(self, _msg: JointState) -> None:
        self.commands += 1

    def wait(self, condition, timeout: float, what: str) -> None:
        deadline = time.monotonic() + timeout
        while not condition():
            assert time.monotonic() < deadline, f'timed out waiting for {what}: {self.states}'
            self.executor.spin_once(timeout_sec=0.05)

    def call(self, service: str) -> Trigger.Response:
        client = self.clients[service]
        assert client.wait_for_service(timeout_sec=10.0)
        future = client.call_async(Trigger.Request())
        self.executor.spin_until_future_complete(future, timeout_sec=10.0)
        assert future.done(), f'/hardware/{service} did not answer'
        return future.result()


def _diagnostics(reader: BagReader) -> list[tuple[float, dict[str, dict[str, str]]]]:
    """(stamp s, {drive: {key: value}}) of every recorded /diagnostics message."""
    out = []
    for m in reader.messages(['/diagnostics'], raw=False):
        stamp = m.data.header.stamp.sec + m.data.header.stamp.nanosec * 1e-9
        drives = {s.hardware_id: {kv.key: kv.value for kv in s.values} | {'_msg': s.message,
                  '_name': s.name} for s in m.data.status}
        out.append((stamp, drives))
    return out


def test_killed_servo_trips_its_command_timeout_stops_the_arm_and_recovers_after_restart(
        ros_env, rclpy_context, processes, tmp_path) -> None:
    log = (tmp_path / 'run.log').open('w')
    run = subprocess.Popen([sys.executable, '-m', 'ecat_arm.cli', 'run', 'polishing',
                            '--processes', '--duration', '600', '--bag', 'bags/run'],
                           env=ros_env, cwd=tmp_path, stdout=log, stderr=subprocess.STDOUT,
                           start_new_session=True)
    processes.append(run)
    probe = Probe(rclpy_context)
    probe.wait(lambda: probe.t >= 0.5, 120, 'the graph to run 0.5 s')
    assert all(probe.states[j] == 'Operation enabled' for j in ACTIVE), probe.states

    servo = [k for k in descendants(run.pid) if f'__node:={SERVO}' in cmdline(k)]
    assert len(servo) == 1
    cmd = cmdline(servo[0])
    params = tmp_path / 'servo_parameters.yaml'  # the launcher's file goes with the run
    shutil.copy(cmd[cmd.index('--params-file') + 1], params)
    os.kill(servo[0], signal.SIGKILL)
    probe.wait(lambda: probe.states['joint4'] == 'Fault' and all(
        probe.states[j] == 'Quick stop active' for j in ('joint2', 'joint6')), 60,
        'the command timeout and the quick stop of the others')

    # The restarted servo must not take the killed one's participant id: a process that takes
    # a dead participant's id takes over its shared-memory port and clears it as a zombie,
    # which deletes the segment the surviving participants still write to
    # (eProsima/Fast-DDS#4728). Once in about a dozen runs the restarted servo then never got
    # /joint_states, or the recorder never got its commands. A profile gives it an id no
    # participant of this run had, so its ports are fresh.
    profile = tmp_path / 'restarted_servo.xml'
    profile.write_text(RESTARTED_PROFILE)
    restarted = subprocess.Popen(
        [sys.executable, '-c', 'import sys; from ecat_arm.nodes.torque_servo import main; '
         'sys.exit(main())', '--ros-args', '-r', f'__node:={SERVO}', '-p', 'use_sim_time:=true',
         '--params-file', str(params)],
        env={**ros_env, 'FASTRTPS_DEFAULT_PROFILES_FILE': str(profile)}, stdout=log,
        stderr=subprocess.STDOUT, start_new_session=True)
    processes.append(restarted)
    before = probe.commands
    probe.wait(lambda: probe.commands >= before + 100, 60, 'the restarted servo to command')
    reset = probe.call('reset_faults')
    assert reset.success and 'joint4' in reset.message
    probe.wait(lambda: probe.states['joint4'] == 'Switch on disabled', 30, 'the fault reset')
    enabled = probe.call('enable')
    assert enabled.success, enabled.message
    probe.wait(lambda: all(probe.states[j] == 'Operation enabled' for j in ACTIVE), 30,
               'Operation enabled again')
    t_enabled = probe.t
    # The restarted servo keeps its drive alive well past a command timeout.
    probe.wait(lambda: probe.t >= t_enabled + 30 * COMMAND_TIMEOUT, 60, 'the run to go on')
    assert all(probe.states[j] == 'Operation enabled' for j in ACTIVE)

    os.killpg(run.pid, signal.SIGINT)
    assert run.wait(timeout=60) == 1  # a node died during the run: reported failed
    restarted.send_signal(signal.SIGINT)
    restarted.wait(timeout=20)
    probe.node.destroy_node()
    log.close()
    output = (tmp_path / 'run.log').read_text()
    assert f'node {SERVO} died' in output

    reader = BagReader(tmp_path / 'bags' / 'run')
    counts = {t: i.count for t, i in reader.topics.items()}
    cycles = counts['/joint_states']
    assert cycles > 1000
    for topic in ('/motor_states', '/ft_sensor/wrench', '/hardware/true_friction'):
        assert counts[topic] == cycles, topic
    # /clock goes out first: the stop may come between it and the rest of the last cycle.
    assert cycles <= counts['/clock'] <= cycles + 1
    states = reader.series('/joint_states')
    np.testing.assert_allclose(np.diff(states['t']), H, atol=1e-9)  # no cycle missing
    t_cmd = reader.series(f'/{SERVO[:6]}/motor_torque_command')['t']
    # The kill leaves a gap in joint 4's commands until the restarted servo answers.
    assert np.diff(t_cmd).max() > COMMAND_TIMEOUT, (
        f'no gap in joint 4\'s recorded commands (the last at {t_cmd[-1]:.3f} s, states up to '
        f'{states["t"][-1]:.3f} s): the restarted servo\'s messages are not in the bag '
        f'({counts.get("/parameter_events", 0)} /parameter_events)')
    # The killed servo's last command: the last one before the drive tripped (the restarted
    # servo answers only after the trip, and may itself pause while the bus is held).
    diags = _diagnostics(reader)
    trip_t, trip = next((t, d) for t, d in diags if d['joint4']['state'] in (
        'Fault reaction active', 'Fault'))
    last = int(np.flatnonzero(t_cmd < trip_t)[-1])
    t_last = t_cmd[last]
    # From the kill on, the recorder has every cycle of the living servos and the impedance
    # node (the stop may cut the last one).
    for topic in ('/joint2/motor_torque_command', '/joint6/motor_torque_command',
                  '/desired_joint_torques'):
        t = reader.series(topic)['t']
        after = t[t >= t_last]
        assert after[0] == pytest.approx(t_last, abs=1e-9), topic
        assert after[-1] >= states['t'][-1] - 2 * H, topic
        np.testing.assert_allclose(np.diff(after), H, atol=1e-9, err_msg=topic)

    # The command timeout: command_timeout +- 1 cycle after the last command of the killed servo.
    # A state published at t_k shows the drives after the exchange of cycle k-1.
    assert abs((trip_t - H) - t_last - COMMAND_TIMEOUT) <= H + 1e-9
    j4 = trip['joint4']
    # Frames still reach the drive (its ESC is in OP, the sync-manager watchdog stays quiet):
    # what trips is the drive's own command timeout, fault 0x8250.
    assert j4['fault_cause'] == 'command timeout' and j4['brake_engaged'] == 'True'
    assert j4['fault_code'] == str(0x8250) and j4['al_state'] == 'OP', j4
    assert j4['command_timeouts'] == '1' and j4['watchdog_trips'] == '0', j4
    assert j4['_name'] == 'hardware: drive joint4' and j4['_msg'] == 'command timeout'
    stop_t, stopped = next((t, d) for t, d in diags if t >= trip_t and all(
        d[j]['state'] == 'Quick stop active' for j in ('joint2', 'joint6')))
    assert stop_t - trip_t <= 2 * H  # the master's one-cycle reaction
    assert stopped['joint2']['cause'] == 'quick stop: joint4 faulted'
    # Quick stop option code 7: torque off and brake closed in the cycle of the quick stop.
    hw = reader.run_info().run_parameters['hardware']['ros__parameters']
    assert hw['command_timeout'] == COMMAND_TIMEOUT and hw['quick_stop.option_code'] == 7
    assert all(stopped[j]['brake_engaged'] == 'True' for j in ('joint2', 'joint6')), stopped

    # Until its command timeout the killed servo's drive applies the last target it got (the
    # PDO's rounding of the last command), from the state io_delay_cycles + 1 after the one
    # that command answered; from the trip on, no torque until the reset.
    reset_t = next(t for t, d in diags if t > trip_t and d['joint4']['state'] ==
                   'Switch on disabled')
    motors = reader.series('/motor_states')
    u_last = float(reader.series(f'/{SERVO[:6]}/motor_torque_command')['effort'][
        last][0])
    step = hw['joint4.torque_limit'] / 1000.0  # the PDO's torque resolution (per mille)
    # The drive's last command is COMMAND_TIMEOUT before the trip. The bag holds it, or lacks
    # only it: a servo killed while it sends may reach the hardware and not the recorder.
    t_taken = trip_t - H - COMMAND_TIMEOUT
    in_bag = abs(t_taken - t_last) <= 1e-9
    assert in_bag or abs(t_taken - (t_last + H)) <= 1e-9, (t_taken, t_last)
    held = (motors['t'] >= t_taken + (hw['io_delay_cycles'] + 1) * H - 1e-9) & (
        motors['t'] <= trip_t - H + 1e-9)
    assert held.sum() == round(COMMAND_TIMEOUT / H) - hw['io_delay_cycles']
    applied = motors['effort'][held, 3]
    assert np.all(applied == applied[0])
    if in_bag:  # else the value it holds is the one the bag lacks
        assert abs(applied[0] - u_last) <= step / 2 + 1e-9
    off = (motors['t'] >= trip_t - 1e-9) & (motors['t'] <= reset_t + 1e-9)
    assert np.all(motors['effort'][off, 3] == 0.0)

    # The quick stop: from the cycle after the trip joints 2 and 6 apply no torque, and from
    # the state after it every motor is locked until the reset.
    stopped_k = (motors['t'] >= trip_t + 2 * H - 1e-9) & (motors['t'] <= reset_t + 1e-9)
    assert np.all(motors['effort'][stopped_k][:, [1, 5]] == 0.0)
    braked = (motors['t'] >= stop_t + H - 1e-9) & (motors['t'] <= reset_t + 1e-9)
    for i in (1, 3, 5):
        assert np.ptp(motors['position'][braked, i]) == 0.0, f'motor {i + 1} moved braked'
    # The tool, from the kill to the reset: the stale target acts for the command timeout,
    # then the brakes hold the motors and the links rest on their joints' elasticity.
    tool_offset = reader.run_info().run_parameters['impedance']['ros__parameters'][
        'tool_offset']
    model = ArmModel(tool_offset=tool_offset)
    window = (states['t'] >= t_last - 1e-9) & (states['t'] <= reset_t + 1e-9)
    tool = np.array([model.tool_pose(q)[0] for q in states['position'][window]])
    moved = float(np.linalg.norm(tool - tool[0], axis=1).max())
    assert moved < MOST_TRAVEL, f'the tool moved {moved * 1e3:.1f} mm after the kill'

    # Back: every active drive enabled and the restarted servo answering to the end.
    assert all(diags[-1][1][j]['state'] == 'Operation enabled' for j in ACTIVE)
    assert t_cmd[-1] >= states['t'][-1] - 2 * H
    print(f'command timeout {1e3 * (trip_t - H - t_last):.1f} ms after the last command, '
          f'tool moved up to {moved * 1e3:.1f} mm until the reset, {cycles} cycles recorded')
