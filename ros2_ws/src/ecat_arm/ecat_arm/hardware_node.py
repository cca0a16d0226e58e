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
"""
from __future__ import annotations

import json
import time
from collections import deque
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

from ecat_arm.hardware_messages import (
    CLOCK,
    DIAGNOSTICS,
    JOINT_STATES,
    MOTOR_STATES,
    RECORDER_PROGRESS,
    TOPIC_TYPES,
    TRUE_FRICTION,
    WRENCH,
    DiagnosticsSchedule,
    HardwareEncoder,
    clock_stamp_ns,
    diagnostics_message,
)
from ecat_arm.joint_state_codec import JointStateCodec, LayoutMismatch
from ecat_arm.node_runtime import STATE_QOS, run_node
from ecat_arm.parameter_binding import ParameterBinding
from ecat_arm_core.hardware import HARDWARE_PARAMETERS, ArmHardware
from ecat_arm_core.parameters import ParamSpec, Value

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
    ParamSpec('stats_file', '', 'write cycle count, wall time, lost frames, deadline misses '
              'and latency percentiles here (JSON) when the run ends', read_only=True),
)
PARAMETERS: tuple[ParamSpec, ...] = tuple(HARDWARE_PARAMETERS) + NODE_PARAMETERS
_PLANT_NAMES = frozenset(s.name for s in HARDWARE_PARAMETERS)


class HardwareNode(Node):
    """The ``hardware`` node (see module docstring)."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('hardware', **kwargs)
        self._hw: ArmHardware | None = None
        # The hardware is the clock of the graph: its own timers run on the steady clock.
        self._wall = RosClock(clock_type=ClockType.STEADY_TIME)
        self.params = ParameterBinding(self, PARAMETERS, validate_extra=self._refuse_plant_change)
        p = self.params.values
        self._hw = hw = ArmHardware({k: v for k, v in p.items() if k in _PLANT_NAMES})
        self.finished: Future = Future()
        self.exit_code = 0
        names = list(hw.joint_names)
        self._n = n = hw.n
        self._h_ns = int(round(hw.cycle_time * 1e9))
        self._realtime = p.get('mode') == 'realtime'
        self._joint_names = names
        self._encoder = HardwareEncoder(names)
        types = {'rosgraph_msgs/msg/Clock': Clock, 'sensor_msgs/msg/JointState': JointState,
                 'geometry_msgs/msg/WrenchStamped': WrenchStamped}
        self._state_pubs = [self.create_publisher(types[TOPIC_TYPES[topic]], topic, STATE_QOS)
                            for topic in (CLOCK, JOINT_STATES, MOTOR_STATES, WRENCH,
                                          TRUE_FRICTION)]
        self._pub_diag = self.create_publisher(DiagnosticArray, DIAGNOSTICS, STATE_QOS)
        self._cmd = np.zeros(n)
        self._received = np.zeros(n, dtype=bool)
        self._misses = np.zeros(n, dtype=np.int64)
        self._cmd_codecs = [JointStateCodec([name], with_position=False, with_velocity=False)
                            for name in names]
        self._cmd_subs = [
            self.create_subscription(JointState, f'/{name}/motor_torque_command',
                                     self._command_callback(i), STATE_QOS, raw=True)
            for i, name in enumerate(names)]
        self.create_service(Trigger, '~/enable', self._service(hw.enable))
        self.create_service(Trigger, '~/disable', self._service(hw.disable))
        self._commanded = hw.commanded_joints().copy()
        # Lock-step waits for every servo of the graph (a braked or faulted joint's servo still
        # answers), so what a cycle applies never depends on arrival order; a hardware started
        # on its own waits for the commanded drives.
        expected = set(p['wait_for_nodes'])  # type: ignore[arg-type]
        self._servo_listed = any(f'{j}_torque_servo' in expected for j in names)
        self._expected = (np.array([f'{j}_torque_servo' in expected for j in names])
                          if self._servo_listed else self._commanded.copy())
        self._gone = np.zeros(n, dtype=bool)
        lag = float(p['recorder_max_lag'])
        self._recorder_lag_ns = int(round(lag * 1e9)) if (
            lag > 0.0 and not self._realtime and 'recorder' in expected) else None
        self._recorder_t = -1            # stamp the recorder has written up to (-1: nothing)
        self._held_since: float | None = None  # wall time the bus has been held for it
        self.recorder_holds = 0     # times the bus was held for the recorder
        self._hold_reported = False
        self.recorder_hold_s = 0.0  # wall time it was held, in total
        if self._recorder_lag_ns is not None:
            self.create_subscription(Clock, RECORDER_PROGRESS, self._on_recorder_progress,
                                     STATE_QOS, raw=True)
        self._waited: list[bool] = [False] * n
        self._outstanding = 0
        self._t_ns = 0
        self._cycle_started = 0.0
        self._dropped_warned = 0.0
        self.dropped_commands = 0   # malformed commands (wrong joint name or length)
        self.dropped_warnings = 0   # warnings about them (throttled to one a second)
        self.create_service(Trigger, '~/reset_faults', self._service(hw.reset_faults))
        self._started = False
        self._startup_deadline = time.monotonic() + float(p['startup_timeout'])
        self._settle_until: float | None = None
        self._diag_schedule = DiagnosticsSchedule(float(p['diagnostics_period']))
        self.lockstep_timeouts = 0
        self.deadline_misses = 0
        self.latencies_us: deque[float] = deque(maxlen=1_000_000)
        self._published_at = 0.0
        self._duration_ns = int(round(float(p['duration']) * 1e9))
        self._run_started = time.monotonic()
        self._startup_timer = self.create_timer(0.02, self._startup_check, clock=self._wall)

    # -- parameters ------------------------------------------------------------------------
    def _refuse_plant_change(self, proposed: dict[str, Value]) -> str | None:
        if self._hw is None:
            return None
        for name in _PLANT_NAMES:
            if proposed.get(name) != self.params.values.get(name):
                return f'{name} is a plant parameter, fixed while the hardware runs'
        return None

    # -- start-up ----------------------------------------------------------------------------
    def _startup_check(self) -> None:
        if self._started:
            return
        missing = self._graph_missing()
        now = time.monotonic()
        if missing:
            self._settle_until = None
            if now > self._startup_deadline:
                self.get_logger().error(f'graph did not come up: {missing}')
                self.exit_code = 1
                self._finish()
            return
        # Matching is asynchronous on both sides: give the readers a moment more.
        if self._settle_until is None:
            self._settle_until = now + float(self.params.values['startup_settle'])
        if now >= self._settle_until:
            self._started = True
            self._startup_timer.cancel()
            self.destroy_timer(self._startup_timer)
            self._begin()

    def _graph_missing(self) -> str:
        """What the graph still lacks before cycle 0 ('' when complete)."""
        expected = list(self.params.values['wait_for_nodes'])  # type: ignore[arg-type]
        present = set(self.get_node_names())
        absent = [n for n in expected if n not in present]
        if absent:
            return 'nodes not up: ' + ', '.join(absent)
        needed: dict[str, int] = {}
        for node in expected:
            try:
                topics = self.get_subscriber_names_and_types_by_node(node, '/')
            except Exception:  # the node vanished between the two graph queries
                return f'node {node} not ready'
            for topic, _types in topics:
                needed[topic] = needed.get(topic, 0) + 1
        for pub in (*self._state_pubs, self._pub_diag):
            # Every reader the graph knows of, not only one per node: a node may read a topic
            # twice (the recorder: /clock for its time source and for the bag).
            want = max(needed.get(pub.topic_name, 0), self.count_subscribers(pub.topic_name))
            if pub.get_subscription_count() < want:
                return f'{pub.topic_name}: {pub.get_subscription_count()}/{want} matched'
        for i, sub in enumerate(self._cmd_subs):
            if self._expected[i] and f'{self._joint_names[i]}_torque_servo' in expected:
                if sub.get_publisher_count() < 1:
                    return f'{sub.topic_name}: no publisher'
        if self._recorder_lag_ns is not None and self._recorder_t < 0:
            return 'recorder: its readers have not matched every publisher yet'
        return ''

    def _begin(self) -> None:
        self.get_logger().info(
            f'{"real-time" if self._realtime else "lock-step"} at h = '
            f'{self._h_ns / 1e6:g} ms, commanded joints: '
            f'{[self._joint_names[i] for i in np.flatnonzero(self._commanded)]}')
        self._run_started = time.monotonic()
        self._publish_state()
        if self._realtime:
            self._next_tick = time.monotonic() + self._h_ns * 1e-9
            self.create_timer(self._h_ns * 1e-9, self._realtime_tick, clock=self._wall)
        else:
            self.create_timer(0.001, self._lockstep_watchdog, clock=self._wall)

    # -- the cycle ---------------------------------------------------------------------------
    def _publish_state(self) -> None:
        hw = self._hw
        assert hw is not None
        self._t_ns = t_ns = hw.cycle * self._h_ns
        for pub, (_topic, data) in zip(self._state_pubs, self._encoder.cycle(t_ns, hw.state())):
            pub.publish(data)
        self._publish_diagnostics(t_ns)
        self._received[:] = False
        # The joints this cycle waits for, as plain bools and a count: each command then
        # costs a decrement, not three array operations.
        self._waited = (self._expected & ~self._gone).tolist()
        self._outstanding = sum(self._waited)
        self._cycle_started = self._published_at = time.monotonic()

    def _command_callback(self, i: int):
        codec = self._cmd_codecs[i]

        def on_command(data: bytes) -> None:
            try:
                sec, nsec, _q, _v, effort = codec.decode_joint(data, 0)
            except LayoutMismatch as exc:
                self._warn_dropped(f'dropped a command on {self._cmd_subs[i].topic_name}: {exc}')
                return
            if self._realtime:
                self._cmd[i] = effort
                if not self._received[i]:
                    self.latencies_us.append((time.monotonic() - self._published_at) * 1e6)
                self._received[i] = True
                return
            if sec * 1_000_000_000 + nsec != self._t_ns or not self._started \
                    or self.finished.done():
                return  # late answer to a frame already lost
            self._cmd[i] = effort
            if not self._received[i]:
                self._received[i] = True
                if self._waited[i]:
                    self._outstanding -= 1
            self._misses[i] = 0
            self._gone[i] = False
            if self._outstanding <= 0:
                self._advance()
        return on_command

    def _warn_dropped(self, text: str) -> None:
        self.dropped_commands += 1
        now = time.monotonic()
        if now - self._dropped_warned > 1.0:
            self._dropped_warned = now
            self.dropped_warnings += 1
            self.get_logger().warning(text)

    def _recorder_behind(self) -> bool:
        lag = self._recorder_lag_ns
        return lag is not None and self._t_ns - self._recorder_t > lag

    def _on_recorder_progress(self, data: bytes) -> None:
        self._recorder_t = clock_stamp_ns(data)
        if self._held_since is not None and not self._recorder_behind():
            self.recorder_hold_s += time.monotonic() - self._held_since
            self._held_since = None
            self._advance()

    def _advance(self) -> None:
        hw = self._hw
        assert hw is not None
        if self._recorder_behind():
            if self._held_since is None:
                self._held_since = time.monotonic()  # resumed by the recorder's progress
                self._hold_reported = False
                self.recorder_holds += 1
            return
        hw.step(self._cmd, self._received)
        self._commanded = hw.commanded_joints()
        if not self._servo_listed:
            self._expected = self._commanded
        if self._duration_ns and hw.cycle * self._h_ns >= self._duration_ns:
            self._publish_state()
            self._finish()
            return
        self._publish_state()

    def _lockstep_watchdog(self) -> None:
        """Runs every millisecond: free-runs the plant while no drive is waited for (all braked
        or faulted), and counts a frame lost when its commands are overdue."""
        if self.finished.done() or not self._started:
            return
        if self._held_since is not None:
            timeout = float(self.params.values['lockstep_timeout'])
            limit = timeout * int(self.params.values['lockstep_max_misses'])
            held = time.monotonic() - self._held_since
            if held > timeout and not self._hold_reported:
                self._hold_reported = True  # the servos will notice the pause: say why
                self.get_logger().warning(
                    f'holding the bus at t={self._t_ns * 1e-9:.3f} s: the recorder has written '
                    f'up to t={max(self._recorder_t, 0) * 1e-9:.3f} s only')
            if held > limit:
                self.get_logger().error(
                    f'the recorder has reported no progress for {limit:g} s: no longer waiting '
                    'for it (its bag may miss messages)')
                self._recorder_lag_ns = None
                self._held_since = None
                self._advance()
            return
        need = self._expected & ~self._gone
        if not np.any(need):
            burst_end = time.monotonic() + 0.0005  # then let the executor serve the rest
            while not self.finished.done() and time.monotonic() < burst_end:
                self._advance()
                if np.any(self._expected & ~self._gone):
                    break
            return
        if time.monotonic() - self._cycle_started < float(self.params.values['lockstep_timeout']):
            return
        late = need & ~self._received
        self.lockstep_timeouts += 1
        self._misses[late] += 1
        gone = late & (self._misses >= int(self.params.values['lockstep_max_misses']))
        if np.any(gone):
            self._gone |= gone
            self.get_logger().error(
                'no command from ' + ', '.join(self._joint_names[i]
                                               for i in np.flatnonzero(gone))
                + ': no longer waiting for them (their drives\' watchdogs will trip)')
        self._advance()

    def _realtime_tick(self) -> None:
        if self.finished.done():
            return
        now = time.monotonic()
        late = now - self._next_tick
        h = self._h_ns * 1e-9
        if late > h:
            missed = int(late / h)
            self.deadline_misses += missed
            self._next_tick += missed * h
        self._next_tick += h
        self._advance()

    def _finish(self) -> None:
        if self.finished.done():
            return
        stats_file = str(self.params.values['stats_file'])
        if stats_file and self._hw is not None:
            stats = {'cycles': self._hw.cycle, 'wall_s': time.monotonic() - self._run_started,
                     'cycle_time': self._h_ns * 1e-9, 'lockstep_timeouts': self.lockstep_timeouts,
                     'deadline_misses': self.deadline_misses,
                     'recorder_holds': self.recorder_holds,
                     'recorder_hold_s': self.recorder_hold_s, **self.latency_summary()}
            Path(stats_file).write_text(json.dumps(stats, indent=2))
        self.finished.set_result(self.exit_code)

    # -- diagnostics and services --------------------------------------------------------------
    def _publish_diagnostics(self, t_ns: int) -> None:
        """On a drive state change at once, else every diagnostics_period."""
        hw = self._hw
        assert hw is not None
        drives = self._diag_schedule.poll(t_ns, hw)
        if drives is None:
            return
        bus = {'mode': 'real-time' if self._realtime else 'lock-step', 'cycle': hw.cycle,
               'lockstep_timeouts': self.lockstep_timeouts,
               'deadline_misses': self.deadline_misses,
               'dropped_commands': self.dropped_commands}
        self._pub_diag.publish(diagnostics_message(t_ns, drives, bus))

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
        for pub in (*self._state_pubs, self._pub_diag):
            pub.wait_for_all_acked(Duration(seconds=1.0))
        if self._hw is not None:
            self._hw.close()

    def latency_summary(self) -> dict[str, float | None]:
        """Real-time mode: percentiles of state publish → command arrival (µs)."""
        lat = np.asarray(self.latencies_us)
        if lat.size == 0:
            return {'p50_us': None, 'p99_us': None}
        return {'p50_us': float(np.percentile(lat, 50)), 'p99_us': float(np.percentile(lat, 99))}


def main(args: list[str] | None = None) -> int:
    return run_node(HardwareNode, args)
