"""``hardware``: the emulated EtherCAT arm as a ROS node (a thin wrapper of ArmHardware).

Each bus cycle k the node publishes ``/clock`` (t_k), ``/joint_states``, ``/motor_states``,
``/ft_sensor/wrench`` and ``/hardware/true_friction``, all stamped t_k, and then

- **lock-step** (default): waits until it holds a command stamped t_k from every commanded
  drive (not braked, enabled), then integrates the plant to t_{k+1} and publishes the next
  state. A drive whose command has not come within ``lockstep_timeout`` (wall clock) loses that
  frame — it keeps its previous target, as a real drive does on a working-counter error — and
  after ``lockstep_max_misses`` consecutive losses it is no longer waited for (its sync-manager
  watchdog then trips in simulated time) until it sends again;
- **real-time**: a wall-clock timer runs the cycle at 1/h with the newest commands, and counts
  deadline misses and the state-to-command latency, as an EtherCAT master does.

Before cycle 0 the node waits until the nodes in ``wait_for_nodes`` are up and matched, so no
message of the run is lost; when the recorder is one of them, lock-step also holds the bus while
the recorder's ``/recorder/progress`` lags more than ``recorder_max_lag`` behind (a recorder
that falls behind makes the run slower, not lossy), and stops waiting for a recorder that has
reported nothing for ``lockstep_max_misses`` x ``lockstep_timeout``. ``/diagnostics`` reports
every drive (CiA 402 state, statusword, fault cause, working counter, lost frames, clamped
commands) every ``diagnostics_period`` and at once on a drive state change. Services
``~/enable``, ``~/disable``, ``~/reset_faults``.

``joint_commands_topic`` adds a second way in, for ros2_control's
``joint_state_topic_hardware_interface/JointStateTopicSystem`` and any controller that speaks
its convention: one sensor_msgs/JointState with ``effort[i]`` the motor torque command of joint
``name[i]`` (reliable, depth 1). Each named joint's command is taken exactly as one on its own
command topic: held by the drive until the next, the same command timeout, and in lock-step
only when stamped t_k.
"""
from __future__ import annotations

import json
import time
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import WrenchStamped
from rclpy.clock import Clock as RosClock
from rclpy.clock_type import ClockType
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.task import Future
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from ecat_arm.joint_state_codec import JointStateCodec, LayoutMismatch
from ecat_arm.nodes.hardware_cycle import HardwareCycle, clock_stamp_ns
from ecat_arm.nodes.hardware_pacing import LockstepPacer, RealtimePacer, RecorderHold
from ecat_arm.runtime import realtime
from ecat_arm.runtime.lean_executor import LeanExecutor
from ecat_arm.runtime.node_runtime import run_node
from ecat_arm.runtime.parameter_binding import ParameterBinding
from ecat_arm.topics import (
    HARDWARE_TOPICS,
    JOINT_COMMANDS_QOS,
    RECORDER_PROGRESS,
    STATE_QOS,
    motor_torque_command,
)
from ecat_arm_core.hardware import HARDWARE_PARAMETERS
from ecat_arm_core.parameters import ParamSpec

NODE_PARAMETERS: tuple[ParamSpec, ...] = (
    ParamSpec('duration', 0.0, 'stop after this much simulated time (s); 0 runs until stopped',
              0.0, 1e6, read_only=True),
    ParamSpec('lockstep_timeout', 1.0, 'wall-clock wait for a cycle\'s commands before the frame '
              'is counted lost (s)', 0.001, 60.0),
    ParamSpec('lockstep_max_misses', 3, 'consecutive lost frames after which a drive is no longer '
              'waited for', 1, 1000),
    ParamSpec('wait_for_nodes', [], 'nodes that must be up and matched before cycle 0',
              item_type=str, read_only=True),
    ParamSpec('startup_timeout', 30.0, 'how long to wait for wait_for_nodes (s)', 0.1, 600.0,
              read_only=True),
    ParamSpec('startup_settle', 0.5, 'once the graph is matched to the hardware, wait this '
              'long (s) for the other nodes to match each other (the recorder above all)',
              0.0, 30.0, read_only=True),
    ParamSpec('recorder_max_lag', 0.5, 'lock-step with the recorder in wait_for_nodes: hold the '
              'bus while the recorder has written up to less than t_k minus this (s, simulated; '
              'keep it below the recorder queue depth x h); 0: never wait', 0.0, 60.0,
              read_only=True),
    ParamSpec('diagnostics_period', 0.1, 'simulated time between /diagnostics messages (s)',
              0.001, 10.0),
    ParamSpec('realtime.priority', 80, 'real-time mode: SCHED_FIFO priority of the spinning '
              'thread when the kernel permits (0: normal scheduling)', 0, 99, read_only=True),
    ParamSpec('realtime.cpu', -1, 'real-time mode: pin the spinning thread to this CPU when it '
              'is one the process may use (-1: no pinning)', -1, 1023, read_only=True),
    ParamSpec('joint_commands_topic', '', 'also take motor torque commands on this one '
              'sensor_msgs/JointState topic: effort[] by name[] (ros2_control\'s '
              'JointStateTopicSystem convention; reliable, depth 1); empty: none',
              read_only=True),
    ParamSpec('stats_file', '', 'write cycle count, wall time, lost frames, deadline misses '
              'and latency percentiles here (JSON) when the run ends', read_only=True),
)
PARAMETERS: tuple[ParamSpec, ...] = tuple(HARDWARE_PARAMETERS) + NODE_PARAMETERS
_MESSAGES = {'rosgraph_msgs/msg/Clock': Clock, 'sensor_msgs/msg/JointState': JointState,
             'geometry_msgs/msg/WrenchStamped': WrenchStamped,
             'diagnostic_msgs/msg/DiagnosticArray': DiagnosticArray}


class StartupGate:
    """Before cycle 0: every node of ``wait_for_nodes`` up, every reader of the hardware's
    topics matched, a publisher on each waited-for command topic, the recorder's readers
    matched (its first progress), then ``startup_settle`` more for the other nodes to match
    each other. Fails after ``startup_timeout``."""

    def __init__(self, node: HardwareNode, expected: list[str], timeout: float,
                 settle: float) -> None:
        self._node = node
        self.expected = expected
        self._deadline = time.monotonic() + timeout
        self._settle = settle
        self._settle_until: float | None = None
        self.failure = ''

    def poll(self, now: float) -> bool:
        """True once the graph is up (then the gate stays open); on a timeout ``failure``
        says what was missing."""
        missing = self.missing()
        if missing:
            self._settle_until = None
            if now > self._deadline:
                self.failure = f'graph did not come up: {missing}'
            return False
        # Matching is asynchronous on both sides: give the readers a moment more.
        if self._settle_until is None:
            self._settle_until = now + self._settle
        return now >= self._settle_until

    def missing(self) -> str:
        """What the graph still lacks before cycle 0 ('' when complete)."""
        node = self._node
        present = set(node.get_node_names())
        absent = [n for n in self.expected if n not in present]
        if absent:
            return 'nodes not up: ' + ', '.join(absent)
        needed: dict[str, int] = {}
        for name in self.expected:
            try:
                topics = node.get_subscriber_names_and_types_by_node(name, '/')
            except Exception:  # the node vanished between the two graph queries
                return f'node {name} not ready'
            for topic, _types in topics:
                needed[topic] = needed.get(topic, 0) + 1
        for pub in node.state_publishers.values():
            # Every reader the graph knows of, not only one per node: a node may read a topic
            # twice (the recorder: /clock for its time source and for the bag).
            want = max(needed.get(pub.topic_name, 0), node.count_subscribers(pub.topic_name))
            if pub.get_subscription_count() < want:
                return f'{pub.topic_name}: {pub.get_subscription_count()}/{want} matched'
        for sub in node.command_subscriptions_waited():
            if sub.get_publisher_count() < 1:
                return f'{sub.topic_name}: no publisher'
        if node.recorder_hold is not None and node.recorder_hold.written_t < 0:
            return 'recorder: its readers have not matched every publisher yet'
        return ''


class HardwareNode(Node):
    """The ``hardware`` node (see module docstring): parameters in, HardwareCycle driven by a
    pacer, messages out."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('hardware', **kwargs)
        # The hardware is the clock of the graph: its own timers run on the steady clock.
        self._wall = RosClock(clock_type=ClockType.STEADY_TIME)
        self.params = ParameterBinding(self, PARAMETERS)
        p = self.params.values
        self._realtime = p['mode'] == 'realtime'
        self._cycle = cycle = HardwareCycle(p, 'real-time' if self._realtime else 'lock-step')
        hw = cycle.hardware
        self.finished: Future = Future()
        self.exit_code = 0
        self._names = list(hw.joint_names)
        self.state_publishers = {
            topic: self.create_publisher(_MESSAGES[type_name], topic, STATE_QOS)
            for topic, type_name in HARDWARE_TOPICS.items()}
        self._cmd = np.zeros(hw.n)
        self._cmd_subs = [
            self.create_subscription(JointState, motor_torque_command(name),
                                     self._command_callback(i), STATE_QOS, raw=True)
            for i, name in enumerate(self._names)]
        self._index = {name: i for i, name in enumerate(self._names)}
        bridge = str(p['joint_commands_topic'])
        if bridge:
            self.create_subscription(JointState, bridge, self._on_joint_commands,
                                     JOINT_COMMANDS_QOS)
        for service, action in (('enable', hw.enable), ('disable', hw.disable),
                                ('reset_faults', hw.reset_faults)):
            self.create_service(Trigger, f'~/{service}', self._service(action))
        # Lock-step waits for every servo of the graph (a braked or faulted joint's servo still
        # answers), so what a cycle applies never depends on arrival order; a hardware started
        # on its own waits for the commanded drives.
        wait_for = [str(n) for n in p['wait_for_nodes']]
        listed = np.array([f'{j}_torque_servo' in wait_for for j in self._names])
        self._servo_listed = bool(listed.any())
        self.lockstep = LockstepPacer(listed if self._servo_listed else hw.commanded_joints())
        self.realtime = RealtimePacer(hw.cycle_time, hw.n) if self._realtime else None
        lag = float(p['recorder_max_lag'])
        # With the recorder in the graph cycle 0 waits for its first progress (its readers
        # matched, its channels made), in real time too, where its progress never holds the
        # bus: a recorder still making its channels would stall the first cycles.
        self.recorder_hold = RecorderHold(int(round(lag * 1e9))) if (
            (lag > 0.0 or self._realtime) and 'recorder' in wait_for) else None
        if self.recorder_hold is not None and self._realtime:
            self.recorder_hold.active = False
        if self.recorder_hold is not None:
            self.create_subscription(Clock, RECORDER_PROGRESS, self._on_recorder_progress,
                                     STATE_QOS, raw=True)
        self._gate = StartupGate(self, wait_for, float(p['startup_timeout']),
                                 float(p['startup_settle']))
        self._started = False
        self._commanded_version = -1
        self._commanded_names: list[str] | None = None
        self._dropped_warned = 0.0
        self.dropped_warnings = 0   # warnings about malformed commands (one a second at most)
        self._run_started = time.monotonic()
        self._stats_written = False
        self._startup_timer = self.create_timer(0.02, self._startup_check, clock=self._wall)

    # -- what the run reports ------------------------------------------------------------------
    @property
    def dropped_commands(self) -> int:
        """Malformed commands (wrong joint name or length) dropped so far."""
        return self._cycle.counters.dropped_commands

    def command_subscriptions_waited(self) -> list[Any]:
        """The command subscriptions of the servos the start-up waits for."""
        return [sub for name, sub in zip(self._names, self._cmd_subs, strict=True)
                if f'{name}_torque_servo' in self._gate.expected]

    # -- start-up ----------------------------------------------------------------------------
    def _startup_check(self) -> None:
        if self._started:
            return
        if not self._gate.poll(time.monotonic()):
            if self._gate.failure:
                self._startup_timer.cancel()  # said once: the run ends here
                self.get_logger().error(self._gate.failure)
                self.exit_code = 1
                self._finish()
            return
        self._started = True
        self._startup_timer.cancel()
        self.destroy_timer(self._startup_timer)
        self.get_logger().info(
            f'{"real-time" if self._realtime else "lock-step"} at h = '
            f'{self._cycle.h_ns / 1e6:g} ms'
            + (f' for {self._cycle.duration_ns * 1e-9:g} s' if self._cycle.duration_ns else ''))
        if self.realtime is not None:
            self._enter_realtime()  # first: its collection must not delay state 0's answers
        self._run_started = time.monotonic()
        self._publish_state()
        if self.realtime is not None:
            self.realtime.start(time.monotonic())
            self.create_timer(self.realtime.period, self._realtime_tick, clock=self._wall)
        else:
            self.create_timer(0.001, self._lockstep_watchdog, clock=self._wall)

    def _enter_realtime(self) -> None:
        """Real-time scheduling for the thread that spins this node (the whole graph when
        composed), and the garbage collector moved to the executor's idle time."""
        p = self.params.values
        granted = realtime.enter(int(p['realtime.priority']), int(p['realtime.cpu']))
        executor = self.executor
        if isinstance(executor, LeanExecutor):
            executor.idle_collection = realtime.IdleCollection()
        self.get_logger().info(f'real-time scheduling: {granted}')

    # -- the cycle ---------------------------------------------------------------------------
    def _publish_state(self) -> None:
        pubs = self.state_publishers
        for topic, data in self._cycle.messages():
            pubs[topic].publish(data)
        now = time.monotonic()
        if self.realtime is not None:
            self.realtime.begin(self._cycle.t_ns, now)
        else:
            self.lockstep.begin(now)

    def _command_callback(self, i: int):
        codec = JointStateCodec([self._names[i]], with_position=False, with_velocity=False)

        def on_command(data: bytes) -> None:
            try:
                sec, nsec, _q, _v, effort = codec.decode_joint(data, 0)
            except LayoutMismatch as exc:
                self._warn_dropped(f'dropped a command on {self._cmd_subs[i].topic_name}: {exc}')
                return
            self._take_commands(sec * 1_000_000_000 + nsec, ((i, effort),))
        return on_command

    def _on_joint_commands(self, msg: JointState) -> None:
        """Commands of the named joints in one message, each taken as its joint's command
        topic takes it (same stamp rule, same hold and timeout)."""
        names, effort = list(msg.name), list(msg.effort)
        unknown = [n for n in names if n not in self._index]
        if len(effort) != len(names) or unknown:
            self._warn_dropped(f'dropped a joint command message: {len(names)} names, '
                               f'{len(effort)} efforts' + (f', unknown joints {unknown}'
                                                           if unknown else ''))
            return
        stamp = msg.header.stamp
        self._take_commands(stamp.sec * 1_000_000_000 + stamp.nanosec,
                            [(self._index[n], e) for n, e in zip(names, effort)])

    def _take_commands(self, stamp_ns: int, commands: Iterable[tuple[int, float]]) -> None:
        """Motor torque commands (drive index, effort) stamped ``stamp_ns``: in real time the
        newest, as a drive's PDO holds it; in lock-step only as the answer to state t_k, the
        cycle advancing once it holds every command it waits for."""
        if self.realtime is not None:
            now = time.monotonic()
            for i, effort in commands:
                self._cmd[i] = effort
                self.realtime.take(i, stamp_ns, now)
            return
        if stamp_ns != self._cycle.t_ns or not self._started or self.finished.done():
            return  # late answer to a frame already lost
        complete = False
        for i, effort in commands:
            self._cmd[i] = effort
            complete = self.lockstep.take(i)
        if complete:
            self._advance()

    def _warn_dropped(self, text: str) -> None:
        self._cycle.counters.dropped_commands += 1
        now = time.monotonic()
        if now - self._dropped_warned > 1.0:
            self._dropped_warned = now
            self.dropped_warnings += 1
            self.get_logger().warning(text)

    def _on_recorder_progress(self, data: bytes) -> None:
        hold = self.recorder_hold
        assert hold is not None
        if hold.progress(clock_stamp_ns(data), self._cycle.t_ns, time.monotonic()):
            self._advance()

    def _advance(self) -> None:
        cycle = self._cycle
        hold = self.recorder_hold
        if hold is not None and hold.behind(cycle.t_ns):
            hold.hold(time.monotonic())  # resumed by the recorder's progress
            return
        pacer = self.realtime if self.realtime is not None else self.lockstep
        cycle.advance(self._cmd, pacer.received)
        self._track_commanded()
        self._publish_state()
        if cycle.finished:
            self._finish()

    def _track_commanded(self) -> None:
        """Follow the drives' states: a hardware started without its servos listed waits for the
        commanded drives; a change of the commanded set is logged when it happens."""
        hw = self._cycle.hardware
        version = hw.diagnostics_version
        if version == self._commanded_version:
            return
        self._commanded_version = version
        commanded = hw.commanded_joints()
        if not self._servo_listed:
            self.lockstep.expected = commanded.copy()
        names = [self._names[i] for i in np.flatnonzero(commanded)]
        if names != self._commanded_names:
            self._commanded_names = names
            self.get_logger().info(f't={hw.cycle * hw.cycle_time:.3f} s: commanded joints: '
                                   f'{", ".join(names) or "none"}')

    def _lockstep_watchdog(self) -> None:
        """Runs every millisecond: free-runs the plant while no drive is waited for (all braked
        or faulted), and counts a frame lost when its commands are overdue."""
        if self.finished.done() or not self._started:
            return
        now = time.monotonic()
        hold = self.recorder_hold
        if hold is not None and hold.held_since is not None:
            timeout = float(self.params.values['lockstep_timeout'])
            limit = timeout * int(self.params.values['lockstep_max_misses'])
            held = now - hold.held_since
            if held > timeout and not hold.reported:
                hold.reported = True  # the servos will notice the pause: say why
                self.get_logger().warning(
                    f'holding the bus at t={self._cycle.t_ns * 1e-9:.3f} s: the recorder has '
                    f'written up to t={max(hold.written_t, 0) * 1e-9:.3f} s only')
            if held > limit:
                self.get_logger().error(
                    f'the recorder has reported no progress for {limit:g} s: no longer waiting '
                    'for it (its bag may miss messages)')
                hold.abandon()
                self._advance()
            return
        pacer = self.lockstep
        if pacer.idle:
            burst_end = now + 0.0005  # then let the executor serve the rest
            while not self.finished.done() and time.monotonic() < burst_end:
                self._advance()
                if not pacer.idle or (hold is not None and hold.held_since is not None):
                    break
            return
        if not pacer.overdue(now, float(self.params.values['lockstep_timeout'])):
            return
        given_up = pacer.lose_frame(int(self.params.values['lockstep_max_misses']))
        self._cycle.counters.lockstep_timeouts = pacer.timeouts
        if given_up:
            self.get_logger().error(
                'no command from ' + ', '.join(self._names[i] for i in given_up)
                + ': no longer waiting for them (their drives\' watchdogs will trip)')
        self._advance()

    def _realtime_tick(self) -> None:
        if self.finished.done():
            return
        pacer = self.realtime
        assert pacer is not None
        pacer.tick(time.monotonic(), self.lockstep.expected)
        counters = self._cycle.counters
        counters.deadline_misses = pacer.deadline_misses
        counters.realtime = pacer
        self._advance()

    def _finish(self) -> None:
        if self.finished.done():
            return
        self._leave_realtime()
        self._write_stats()
        self.finished.set_result(self.exit_code)

    def _leave_realtime(self) -> None:
        """The garbage collector back as usual, for the teardown."""
        executor = self.executor
        if isinstance(executor, LeanExecutor) and executor.idle_collection is not None:
            executor.idle_collection.stop()
            executor.idle_collection = None

    def _write_stats(self) -> None:
        """The run's statistics into ``stats_file``, once: when the duration is run, or at
        the teardown of a run stopped early (the closing lines of ``ecat-arm run``)."""
        stats_file = str(self.params.values['stats_file'])
        if stats_file and not self._stats_written:
            self._stats_written = True
            hold = self.recorder_hold
            counters = self._cycle.counters
            stats = {'mode': 'realtime' if self._realtime else 'lockstep',
                     'cycles': self._cycle.hardware.cycle,
                     'wall_s': time.monotonic() - self._run_started,
                     'cycle_time': self._cycle.h_ns * 1e-9,
                     'joint_names': self._names,
                     'lockstep_timeouts': counters.lockstep_timeouts,
                     'dropped_commands': counters.dropped_commands,
                     'recorder_holds': hold.holds if hold is not None else 0,
                     'recorder_hold_s': hold.held_s if hold is not None else 0.0,
                     'scheduling': realtime.scheduling(),
                     **self._publication_counts(),
                     **self._cycle.hardware.bus_statistics(),
                     **(self.realtime.summary() if self.realtime is not None
                        else {'deadline_misses': 0})}
            Path(stats_file).write_text(json.dumps(stats, indent=2))

    def _publication_counts(self) -> dict[str, int | None]:
        """Publishes of this process's graph topics through DDS and in memory (None when
        the executor delivers nothing in memory)."""
        executor = self.executor
        router = executor.intra_process if isinstance(executor, LeanExecutor) else None
        if router is None:
            return {'dds_publications': None, 'memory_publications': None}
        return {'dds_publications': router.dds_publications,
                'memory_publications': router.memory_publications}

    # -- services ------------------------------------------------------------------------------
    def _service(self, action):
        def serve(_request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
            ok, message = action()
            response.success, response.message = bool(ok), str(message)
            self.get_logger().info(f'{message}')
            return response
        return serve

    def close(self) -> None:
        # Reliable delivery of the last cycle before the publishers go (recorders in other
        # processes would otherwise miss it).
        for pub in self.state_publishers.values():
            pub.wait_for_all_acked(Duration(seconds=1.0))
        if self._started:
            self._leave_realtime()
            self._write_stats()
        self._cycle.close()


def main(args: list[str] | None = None) -> int:
    return run_node(HardwareNode, args)
