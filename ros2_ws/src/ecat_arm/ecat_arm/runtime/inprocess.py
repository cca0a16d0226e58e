"""In-process runner: an experiment's plant and controllers in one loop, without ROS.

``ecat-arm run EXPERIMENT --inprocess`` (and ``bench --inprocess``, ``sweep``) runs the same
ArmHardware, TorqueServo, reference and impedance code as the graph, with the same resolved
parameters and seed, in the order the lock-step timing contract fixes (docs/design.md §2):

    cycle k:  HardwareCycle.messages(): s_k stamped t_k   → /clock, /joint_states, ...
              every ServoCycle.answer(s_k), tau_d[k-1]     → /joint{i}/motor_torque_command
              reference / impedance: tau_d[k] from t_k or s_k → /desired_joint_torques, ...
              HardwareCycle.advance(u, received)            → s_{k+1}

The hardware's, the servos' and the sources' work per cycle are the very objects the nodes
compose (HardwareCycle, ServoCycle, ReferenceCycle, ImpedanceCycle); there is no DDS and no
executor, so the bag it writes holds byte-identical joint data to a lock-step graph run of the
same experiment (a test asserts it). Only what the graph's middleware adds is missing from the
bag: /rosout, /parameter_events.
"""
from __future__ import annotations

import contextlib
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from ecat_arm.bag.writer_process import sigint_deferred
from ecat_arm.nodes.hardware_cycle import HardwareCycle
from ecat_arm.nodes.torque_servo import ServoCycle
from ecat_arm.runtime import graph
from ecat_arm.runtime.environment import PROGRESS_PERIOD
from ecat_arm.runtime.launcher import RunPlan
from ecat_arm.topics import DESIRED_TORQUES, STATE_QOS, published_topics


@dataclass
class InprocessResult:
    cycles: int
    wall_time: float
    cycle_time: float

    @property
    def real_time_factor(self) -> float:
        """Simulated time per wall-clock time."""
        return self.cycles * self.cycle_time / self.wall_time if self.wall_time > 0 else 0.0


Demand = dict[str, tuple[float, float]]
Source = Callable[[int, Any], list[tuple[str, bytes, Demand]]]


def _reference_source(params: dict[str, Any]) -> Source:
    from ecat_arm.nodes.reference import ReferenceCycle
    reference = ReferenceCycle(params)

    def cycle(t_ns: int, _state: Any) -> list[tuple[str, bytes, Demand]]:
        return [(DESIRED_TORQUES, *reference.step(t_ns))]
    return cycle


def _impedance_source(params: dict[str, Any]) -> Source:
    from ecat_arm.nodes.impedance import ImpedanceCycle
    impedance = ImpedanceCycle(params)

    def cycle(t_ns: int, state: Any) -> list[tuple[str, bytes, Demand]]:
        q, v = np.asarray(state.q, dtype=float), np.asarray(state.dq, dtype=float)
        if impedance.origin is None:
            impedance.engage(t_ns, q)  # ValueError: the task cannot be done from here
        return impedance.step(t_ns, q, v, np.asarray(state.tau, dtype=float))
    return cycle


SOURCES = {'reference': _reference_source, 'impedance': _impedance_source}


Progress = Callable[[float], None]


def run_inprocess(plan: RunPlan, *, on_progress: Progress | None = None,
                  record: bool = True) -> int:
    """Run the plan without ROS; writes plan.bag_dir when the experiment records. Exit code."""
    result = simulate(plan, on_progress=on_progress, record=record)
    print(f'in-process: {result.cycles} cycles in {result.wall_time:.2f} s '
          f'({result.real_time_factor:.1f} x real time)', file=sys.stderr)
    return 0


def simulate(plan: RunPlan, *, on_progress: Progress | None = None,
             record: bool = True) -> InprocessResult:
    """The loop of the module docstring; returns cycle count and wall time. ``on_progress``
    gets the simulated time t_k (s) every PROGRESS_PERIOD of wall clock."""
    with contextlib.ExitStack() as started:  # what set-up started, closed whatever comes
        # A Ctrl-C during set-up is held until all of it is ours to close (a bag writer it
        # started would finalise its bag only after we exit) and then raised here, not inside
        # a library: Cython's memoryview code, imported with numpy.random by the plant,
        # swallows a KeyboardInterrupt at import (a bare except), and the run would go on.
        with sigint_deferred():
            hardware = HardwareCycle(plan.params['hardware'], 'in-process')
            started.callback(hardware.close)
            h = hardware.hardware.cycle_time
            cycles = max(1, hardware.cycles)
            servos = [ServoCycle(plan.params[n], h) for n in plan.nodes
                      if graph.kind_of(n) == 'servo']
            sources = [SOURCES[n](plan.params[n]) for n in plan.nodes if n in SOURCES]
            received = np.zeros(hardware.hardware.n, dtype=bool)
            for s in servos:
                received[s.index] = True
            command = np.zeros(hardware.hardware.n)
            writer = _open_bag(plan, [s.joint for s in servos]) \
                if record and plan.bag_dir is not None else None
            if writer is not None:
                started.callback(writer.writer.close)
        channels = writer.channels if writer is not None else {}
        # Every payload here is exact CDR: the codecs' own, or types without 8-byte sequences.
        write = writer.writer.write if writer is not None else None
        start = time.perf_counter()
        next_report = start + PROGRESS_PERIOD
        # A Ctrl-C ends the run between two cycles, so the bag holds whole cycles only.
        with sigint_deferred() as interrupted:
            for k in range(cycles + 1):
                if interrupted:
                    break
                t_ns = hardware.t_ns
                state = hardware.state()
                if write is not None:
                    for topic, data in hardware.messages(state):
                        write(channels[topic], data, t_ns, t_ns)
                for s in servos:
                    i = s.index
                    data = s.answer(t_ns, float(state.tau[i]), float(state.vm[i]),
                                    float(state.tau_m[i]))
                    command[s.index] = s.servo.u
                    if write is not None:
                        write(channels[s.topic], data, t_ns, t_ns)
                for source in sources:
                    for topic, data, demand in source(t_ns, state):
                        if write is not None:
                            write(channels[topic], data, t_ns, t_ns)
                        if topic == DESIRED_TORQUES:
                            for s in servos:
                                tau_d, v_ff = demand.get(s.joint, (None, 0.0))
                                s.receive_desired(t_ns, tau_d, v_ff)
                if k == cycles:
                    break  # the graph answers the last state too, but the plant stops there
                hardware.advance(command, received)
                if on_progress is not None and time.perf_counter() > next_report:
                    next_report += PROGRESS_PERIOD
                    on_progress(k * h)
    return InprocessResult(cycles, time.perf_counter() - start, h)


@dataclass
class _Bag:
    writer: Any
    channels: dict[str, int]


def _open_bag(plan: RunPlan, servo_joints: list[str]) -> _Bag:
    from ecat_arm.bag.writer_process import WriterProcess
    from ecat_arm.nodes.recorder import qos_to_dict
    rec = plan.params['recorder']
    assert plan.bag_dir is not None
    # The writing runs in a child process, on the other core (as the graph's recorder does).
    writer = WriterProcess(plan.bag_dir, flush_period=float(rec.get('flush_period', 1.0)))
    qos = qos_to_dict(STATE_QOS)  # what the graph's publishers offer
    channels = {topic: writer.add_topic(topic, type_name, qos)
                for topic, type_name in published_topics(plan.nodes, servo_joints).items()}
    writer.add_run_info(experiment=str(rec.get('experiment', '')),
                        run_parameters=str(rec.get('run_parameters', '')),
                        git_revision=str(rec.get('git_revision', '')))
    return _Bag(writer, channels)
