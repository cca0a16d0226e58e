"""In-process runner: an experiment's plant and controllers in one loop, without ROS.

``ecat-arm run EXPERIMENT --inprocess`` (and ``bench --inprocess``, ``sweep``) runs the same
ArmHardware, TorqueServo, reference and impedance code as the graph, with the same resolved
parameters and seed, in the order the lock-step timing contract fixes (DESIGN.md §2):

    cycle k:  state s_k = hardware.state()              → /clock, /joint_states, ...
              every servo: u_i = servo_i(s_k, tau_d[k-1]) → /joint{i}/motor_torque_command
              reference / impedance: tau_d[k] from t_k or s_k → /desired_joint_torques, ...
              hardware.step(u, received)                 → s_{k+1}

There is no DDS and no executor, and the messages are serialized by the same encoders as the
nodes', so the bag it writes holds byte-identical joint data to a lock-step graph run of the
same experiment (a test asserts it). Only what the graph's middleware adds is missing from the
bag: /rosout, /parameter_events.
"""
from __future__ import annotations

import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from ecat_arm import graph
from ecat_arm.hardware_messages import (
    DIAGNOSTICS,
    TOPIC_TYPES,
    DiagnosticsSchedule,
    HardwareEncoder,
    diagnostics_message,
)
from ecat_arm.joint_state_codec import JointStateCodec, ns_to_stamp
from ecat_arm.launcher import RunPlan
from ecat_arm_core.control.servo import TorqueServo
from ecat_arm_core.hardware import HARDWARE_PARAMETERS, ArmHardware

_PLANT = frozenset(s.name for s in HARDWARE_PARAMETERS)


@dataclass
class InprocessResult:
    cycles: int
    wall_time: float
    cycle_time: float

    @property
    def real_time_factor(self) -> float:
        """Simulated time per wall-clock time."""
        return self.cycles * self.cycle_time / self.wall_time if self.wall_time > 0 else 0.0


class _Servo:
    """One servo as its node runs it: the desired torque of the previous cycle, holding the
    last one (initially the sensed torque) when there is none for this joint."""

    def __init__(self, name: str, params: dict[str, Any], h: float) -> None:
        self.joint = str(params['joint'])
        self.index = int(self.joint.removeprefix('joint')) - 1
        self.servo = TorqueServo(params, h)
        self.topic = f'/{self.joint}/motor_torque_command'
        self.codec = JointStateCodec([self.joint], with_position=False, with_velocity=False)
        self.tau_d: float | None = None
        self.v_ff = 0.0

    def step(self, tau: float, v_m: float) -> float:
        if self.tau_d is None:
            self.tau_d = tau
        return self.servo.step(tau, v_m, self.tau_d, self.v_ff)


Source = Callable[[int, Any], list[tuple[str, bytes, dict[str, tuple[float, float]]]]]


def _reference_source(params: dict[str, Any]) -> Source:
    from ecat_arm.reference_node import ReferenceCycle
    reference = ReferenceCycle(params)

    def cycle(t_ns: int, _state: Any) -> list[tuple[str, bytes, dict[str, tuple[float, float]]]]:
        return [('/desired_joint_torques', *reference.step(t_ns))]
    return cycle


def _impedance_source(params: dict[str, Any]) -> Source:
    from ecat_arm.impedance_node import ImpedanceCycle
    impedance = ImpedanceCycle(params)

    def cycle(t_ns: int, state: Any) -> list[tuple[str, bytes, dict[str, tuple[float, float]]]]:
        q, v = np.asarray(state.q, dtype=float), np.asarray(state.dq, dtype=float)
        if impedance.origin is None:
            impedance.engage(t_ns, q)  # ValueError: the task cannot be done from here
        return impedance.step(t_ns, q, v)
    return cycle


SOURCES = {'reference': _reference_source, 'impedance': _impedance_source}


def run_inprocess(plan: RunPlan, *, progress: bool = True, record: bool = True) -> int:
    """Run the plan without ROS; writes plan.bag_dir when the experiment records. Exit code."""
    result = simulate(plan, progress=progress, record=record)
    if progress:
        print(f'in-process: {result.cycles} cycles in {result.wall_time:.2f} s '
              f'({result.real_time_factor:.1f} x real time)', file=sys.stderr)
    return 0


def simulate(plan: RunPlan, *, progress: bool = False, record: bool = True) -> InprocessResult:
    """The loop of the module docstring; returns cycle count and wall time."""
    from rclpy.serialization import serialize_message  # noqa: F401  (message types need rclpy)

    hw_params = plan.params['hardware']
    hw = ArmHardware({k: v for k, v in hw_params.items() if k in _PLANT})
    h = hw.cycle_time
    h_ns = int(round(h * 1e9))
    duration_ns = int(round(float(hw_params['duration']) * 1e9))
    cycles = max(1, -(-duration_ns // h_ns))
    encoder = HardwareEncoder(hw.joint_names)
    schedule = DiagnosticsSchedule(float(hw_params['diagnostics_period']))
    servos = [_Servo(n, plan.params[n], h) for n in plan.nodes if graph.kind_of(n) == 'servo']
    sources = [SOURCES[n](plan.params[n]) for n in plan.nodes if n in SOURCES]
    received = np.zeros(hw.n, dtype=bool)
    for s in servos:
        received[s.index] = True
    command = np.zeros(hw.n)
    writer = None
    if record and plan.bag_dir is not None:
        writer = _open_bag(plan, servos)
    channels = writer.channels if writer is not None else {}
    # Every payload here is exact CDR: the codecs' own, or types without 8-byte sequences.
    write = writer.writer.write if writer is not None else None
    start = time.perf_counter()
    next_report = start + 1.0
    try:
        for k in range(cycles + 1):
            t_ns = k * h_ns
            state = hw.state()
            if write is not None:
                for topic, data in encoder.cycle(t_ns, state):
                    write(channels[topic], data, t_ns, t_ns)
                drives = schedule.poll(t_ns, hw)
                if drives is not None:
                    bus = {'mode': 'in-process', 'cycle': hw.cycle, 'lockstep_timeouts': 0,
                           'deadline_misses': 0}
                    write(channels[DIAGNOSTICS], diagnostics_message(t_ns, drives, bus),
                          t_ns, t_ns)
            sec, nsec = ns_to_stamp(t_ns)
            for s in servos:
                u = s.step(float(state.tau[s.index]), float(state.vm[s.index]))
                command[s.index] = u
                if write is not None:
                    write(channels[s.topic], s.codec.encode(sec, nsec, effort=(u,)), t_ns, t_ns)
            for source in sources:
                for topic, data, desired in source(t_ns, state):
                    if write is not None:
                        write(channels[topic], data, t_ns, t_ns)
                    for s in servos:
                        if s.joint in desired:
                            s.tau_d, s.v_ff = desired[s.joint]
            if k == cycles:
                break  # the graph answers the last state too, but the plant stops there
            hw.step(command, received)
            if progress and time.perf_counter() > next_report:
                next_report += 1.0
                print(f'\r  {k * h:7.2f} / {cycles * h:.2f} s simulated', end='',
                      file=sys.stderr, flush=True)
    finally:
        if progress:
            print('\r', end='', file=sys.stderr)
        if writer is not None:
            writer.writer.close()
        hw.close()
    return InprocessResult(cycles, time.perf_counter() - start, h)


@dataclass
class _Bag:
    writer: Any
    channels: dict[str, int]


def _open_bag(plan: RunPlan, servos: list[_Servo]) -> _Bag:
    from ecat_arm.bag.writer_process import WriterProcess
    rec = plan.params['recorder']
    assert plan.bag_dir is not None
    # The writing runs in a child process, on the other core (as the graph's recorder does).
    writer = WriterProcess(plan.bag_dir, flush_period=float(rec.get('flush_period', 1.0)))
    topics = dict(TOPIC_TYPES)
    for s in servos:
        topics[s.topic] = 'sensor_msgs/msg/JointState'
    if any(n in plan.nodes for n in SOURCES):
        topics['/desired_joint_torques'] = 'sensor_msgs/msg/JointState'
    if 'impedance' in plan.nodes:
        topics['/impedance/pose'] = 'geometry_msgs/msg/PoseStamped'
        topics['/impedance/reference_pose'] = 'geometry_msgs/msg/PoseStamped'
    from ecat_arm.node_runtime import STATE_QOS
    from ecat_arm.recorder_node import qos_to_dict
    qos = qos_to_dict(STATE_QOS)  # what the graph's publishers offer
    channels = {topic: writer.add_topic(topic, type_name, qos)
                for topic, type_name in topics.items()}
    writer.add_run_info(experiment=str(rec.get('experiment', '')),
                        run_parameters=str(rec.get('run_parameters', '')),
                        git_revision=str(rec.get('git_revision', '')))
    return _Bag(writer, channels)
