"""``ecat-arm run EXPERIMENT``: run an experiment's graph and record it."""
from __future__ import annotations

import argparse
import os

from ecat_arm.cli import UsageError
from ecat_arm_core.config import ConfigError


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument('experiment', help='a name under config/experiments/ or a YAML file')
    p.add_argument('--controller', help='controller of every servo: pd_adrc, adrc, dlr, tdc, pid')
    p.add_argument('--duration', type=float, help='simulated seconds (default: the experiment)')
    p.add_argument('--seed', type=int, help='random seed of the emulation')
    p.add_argument('--set', action='append', default=[], metavar='NODE.PARAM=VALUE',
                   help='override any parameter of any node (repeatable)')
    p.add_argument('--bag', help='bag directory (default: bags/<experiment>_<controller>_<time>)')
    how = p.add_mutually_exclusive_group()
    how.add_argument('--processes', action='store_true', help='one process per node')
    how.add_argument('--inprocess', action='store_true',
                     help='no ROS: the same plant and controllers in one loop (same bag)')
    p.add_argument('--realtime', action='store_true', help='wall-clock real time, not lock-step')
    add_executor_argument(p)


def add_executor_argument(p: argparse.ArgumentParser) -> None:
    from ecat_arm.node_runtime import EXECUTORS
    p.add_argument('--executor', choices=EXECUTORS,
                   help='executor of the node processes (default: $ECAT_ARM_EXECUTOR or lean)')


def choose_executor(args: argparse.Namespace) -> str:
    """Export the executor choice to the node processes (returned); refuse a bad one."""
    from ecat_arm.node_runtime import executor_name
    if args.executor:
        os.environ['ECAT_ARM_EXECUTOR'] = args.executor
    try:
        return executor_name()
    except ValueError as exc:
        raise UsageError(str(exc)) from None


def run(args: argparse.Namespace) -> int:
    from ecat_arm.launcher import Supervisor, plan_run
    choose_executor(args)
    try:
        plan = plan_run(args.experiment, controller=args.controller, duration=args.duration,
                        seed=args.seed, sets=args.set, bag=args.bag, realtime=args.realtime)
    except ConfigError as exc:
        raise UsageError(str(exc)) from None
    exp = plan.experiment
    mode = 'in-process' if args.inprocess else ('one process per node' if args.processes
                                                 else 'composed')
    print(f'ecat-arm run: {exp.name} ({mode}, {plan.params["hardware"]["mode"]}, '
          f'{plan.params["hardware"]["duration"]} s'
          + (f', controller {plan.controller}' if plan.controller else '') + ')')
    if args.inprocess:
        if args.realtime:
            raise UsageError('--inprocess runs as fast as it can; it has no --realtime')
        from ecat_arm.inprocess import run_inprocess
        code = run_inprocess(plan)
    else:
        supervisor = Supervisor(plan, processes=args.processes)
        supervisor.start()
        code = supervisor.wait()
    if plan.bag_dir is not None:
        print(f'bag: {plan.bag_dir}')
    return code
