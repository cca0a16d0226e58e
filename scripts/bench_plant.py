"""Cost of one emulated hardware cycle: ``ArmHardware.step()`` + ``state()``.

The scenario: 7 joints at 1 kHz, every drive enabled, a joint PD holding the start pose over
the gravity torques and joint 4 pressing the tool onto the rigid fixture with 35 +- 20 Nm at
2 Hz (see :class:`PressingArm`). It prints the microseconds per cycle of several timed blocks
(minimum and median: the minimum is the cost, the spread is the machine's load) and, with
``--breakdown``, the share of each stage (bus exchange, actuator, PyBullet, bus feedback, F/T
sensor) measured by timing the stages separately; ``--profile`` prints cProfile's top functions
instead.

    python scripts/bench_plant.py [--cycles N] [--repeats R] [--environment rigid|elastic|free]
                                  [--breakdown] [--profile]
"""
from __future__ import annotations

import argparse
import cProfile
import math
import pstats
import statistics
import time

import numpy as np

from ecat_arm_core.hardware import ArmHardware

PRESS_NM = (35.0, 20.0, 2.0)  # joint-4 press: mean and amplitude (Nm), frequency (Hz)
HOLD_GAINS = (800.0, 30.0)     # joint PD that holds the pose: Nm/rad, Nm s/rad


class PressingArm:
    """The hardware and its motor command law: gravity at the start pose, a joint PD that holds
    the pose, and joint 4 pressing the tool with 35 +- 20 Nm at 2 Hz (contact force ~8-58 N,
    joint 4's motor in stick-slip)."""

    def __init__(self, environment: str) -> None:
        self.hw = ArmHardware({'environment.type': environment, 'seed': 1})
        self.gravity = self.hw.world.gravity_torques()
        self.q0 = self.hw.state().q.copy()
        self.received = np.ones(self.hw.n, dtype=bool)
        self.run(1000)  # settle into contact

    def run(self, cycles: int) -> None:
        hw, kp, kd = self.hw, *HOLD_GAINS
        mean, amplitude, frequency = PRESS_NM
        h = hw.cycle_time
        for _ in range(cycles):
            state = hw.state()
            command = self.gravity + kp * (self.q0 - state.q) - kd * state.dq
            command[3] += mean + amplitude * math.sin(2.0 * math.pi * frequency * hw.cycle * h)
            hw.step(command, self.received)

    def time_cycles(self, cycles: int) -> tuple[float, float]:
        """Wall-clock and CPU microseconds per cycle (step() + state() + the command law, ~5 us
        of it); on a shared machine the CPU time is the steadier of the two."""
        wall, cpu = time.perf_counter(), time.process_time()
        self.run(cycles)
        return ((time.perf_counter() - wall) / cycles * 1e6,
                (time.process_time() - cpu) / cycles * 1e6)


def _timed(owner: object, name: str, totals: dict[str, float]) -> None:
    """Replace owner.name by a wrapper that adds its wall time to totals['Class.name']."""
    key = f'{type(owner).__name__}.{name}'
    function = getattr(owner, name)
    clock = time.perf_counter

    def wrapper(*args: object, **kwargs: object) -> object:
        start = clock()
        try:
            return function(*args, **kwargs)
        finally:
            totals[key] += clock() - start
    totals[key] = 0.0
    setattr(owner, name, wrapper)


def breakdown(arm: PressingArm, cycles: int) -> dict[str, float]:
    """Microseconds per cycle of each stage, by timing wrappers around the stage methods (they
    add ~0.5 us per call, so the stages sum to a little more than the plain cycle)."""
    hw = arm.hw
    totals: dict[str, float] = {}
    for owner, name in ((hw, 'step'), (hw.bus, 'exchange_lists'), (hw.world, 'advance'),
                        (hw.actuator, 'advance_lists'), (hw, '_measure'),
                        (hw.bus, 'feedback_lists'), (hw.world, 'tool_readings_lists')):
        _timed(owner, name, totals)
    arm.run(cycles)
    us = {name: value / cycles * 1e6 for name, value in totals.items()}
    actuator = us['FlexibleJointActuator.advance_lists']
    return {
        'bus exchange': us['EthercatBus.exchange_lists'],
        'actuator advance': actuator,
        'PyBullet steps + glue': us['ArmWorld.advance'] - actuator,
        'bus feedback': us['EthercatBus.feedback_lists'],
        'F/T sensor (contacts)': us['ArmWorld.tool_readings_lists'],
        'rest of _measure': us['ArmHardware._measure'] - us['EthercatBus.feedback_lists']
        - us['ArmWorld.tool_readings_lists'],
        'rest of step': us['ArmHardware.step'] - us['EthercatBus.exchange_lists']
        - us['ArmWorld.advance'] - us['ArmHardware._measure'],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--cycles', type=int, default=2000)
    parser.add_argument('--repeats', type=int, default=5)
    parser.add_argument('--environment', default='rigid', choices=('rigid', 'elastic', 'free'))
    parser.add_argument('--breakdown', action='store_true')
    parser.add_argument('--profile', action='store_true')
    args = parser.parse_args()
    arm = PressingArm(args.environment)
    if args.profile:
        profile = cProfile.Profile()
        profile.enable()
        arm.run(args.cycles)
        profile.disable()
        pstats.Stats(profile).sort_stats('tottime').print_stats(25)
        return
    walls, cpus = zip(*(arm.time_cycles(args.cycles) for _ in range(args.repeats)), strict=True)
    print(f'step()+state(), {args.environment}, {args.cycles} cycles x {args.repeats}: '
          f'wall min {min(walls):.1f} us, median {statistics.median(walls):.1f} us; '
          f'CPU min {min(cpus):.1f} us ({1e3 / min(walls):.1f} x real time at 1 kHz)')
    if args.breakdown:
        for name, value in breakdown(arm, args.cycles).items():
            print(f'  {name:24s} {value:7.1f} us')
    arm.hw.close()


if __name__ == '__main__':
    main()
