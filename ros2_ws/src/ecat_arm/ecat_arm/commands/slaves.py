"""``ecat-arm slaves IFACE [--netns NAME | --veth PEER] [--experiment NAME] [--set
hardware.PARAM=VALUE …]``: the emulated EtherCAT segment on a network interface, for any master
(docs/design.md §11).

Seven CiA 402 drive slaves (:mod:`ecat_arm_core.drive_slave`: the ESI's identity, SII, CoE
object dictionary, PDOs) with the arm, plant and environment of the experiment's hardware
parameters behind them answer the EtherCAT frames (ethertype 0x88A4) arriving on IFACE until
Ctrl-C. Each process data frame is one bus cycle of the plant (``cycle_time`` of simulated time,
however fast the master cycles; a master that spreads its process data over several frames a
cycle steps it for each); the sync-manager watchdog runs on the wall clock (``--clock plant``:
on the plant's time, for a lock-step master). Needs CAP_NET_RAW (root) for the raw socket, and
CAP_NET_ADMIN and CAP_SYS_ADMIN with ``--veth``. On exit one line gives the frames served, the
cycles, the lost frames and the slaves' processing time per frame.

``hardware.bus: wire`` runs it with ``--veth`` (a namespace of its own), ``--params-file`` (the
hardware's parameters), ``--plant-memory``/``--plant-fd`` (what is not on the bus goes to the
master through shared memory, a byte on the pipe after each cycle frame) and ``--clock plant``.
"""
from __future__ import annotations

import argparse
import contextlib
import os
import sys
import threading
import time
from pathlib import Path
from typing import TYPE_CHECKING

from ecat_arm.cli import UsageError

if TYPE_CHECKING:
    from ecat_arm.ethernet import SegmentServer
    from ecat_arm_core.drive_slave import ArmSegment
    from ecat_arm_core.parameters import Value


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument('iface', metavar='IFACE', help='the network interface to serve')
    namespace = p.add_mutually_exclusive_group()
    namespace.add_argument('--netns', metavar='NAME',
                           help='the network namespace IFACE is in (default: this process\'s)')
    namespace.add_argument('--veth', metavar='PEER',
                           help='create IFACE as a veth pair with PEER, in a network namespace '
                                'of this process\'s own (a master enters it through '
                                '/proc/PID/ns/net); it goes when the last process or socket in '
                                'it does')
    where = p.add_mutually_exclusive_group()
    where.add_argument('--experiment', default='free_space',
                       help='experiment whose hardware parameters make the plant (default '
                            'free_space)')
    where.add_argument('--params-file', type=Path, metavar='FILE',
                       help='a ROS 2 parameter file with the hardware node\'s parameters')
    p.add_argument('--set', action='append', default=[], metavar='hardware.PARAM=VALUE',
                   help='override a hardware parameter (repeatable; with --experiment)')
    p.add_argument('--clock', choices=('wall', 'plant'), default='wall',
                   help='the clock of the sync-manager watchdog: wall (default) or the plant\'s '
                        'simulated time (a lock-step master)')
    p.add_argument('--plant-memory', metavar='NAME',
                   help='shared memory to hand the plant\'s signals that are not on the bus to '
                        'a master (hardware.bus: wire)')
    p.add_argument('--plant-fd', type=int, metavar='FD',
                   help='with --plant-memory: a pipe to write a byte to after each cycle frame')


def _hardware_parameters(args: argparse.Namespace) -> dict[str, Value]:
    """The plant parameters of the command line (UsageError for bad input)."""
    from ecat_arm.nodes.hardware_cycle import PLANT_PARAMETERS
    from ecat_arm.runtime.graph import specs_for
    from ecat_arm_core.config import ConfigError, load_experiment, load_param_file, resolve

    try:
        if args.params_file is not None:
            if args.set:
                raise UsageError('--set goes with --experiment, not --params-file')
            params = load_param_file(args.params_file).get('hardware')
            if params is None:
                raise UsageError(f'{args.params_file}: no parameters of the hardware node')
            return {k: v for k, v in params.items() if k in PLANT_PARAMETERS}
        experiment = load_experiment(args.experiment)
        experiment.nodes = ['hardware']
        experiment.parameters = {'hardware': experiment.parameters.get('hardware', {})}
        resolved = resolve(experiment, specs_for, sets=args.set)['hardware']
    except ConfigError as exc:
        raise UsageError(str(exc)) from None
    return {k: v for k, v in resolved.items() if k in PLANT_PARAMETERS}


def run(args: argparse.Namespace) -> int:
    from ecat_arm.ethernet import (
        SegmentServer,
        WireError,
        entered_namespace,
        open_raw_socket,
        own_veth_pair,
    )
    from ecat_arm.runtime.launcher import die_with_parent
    from ecat_arm_core.drive_slave import ArmSegment

    if args.plant_memory:  # the wire's slaves: they go with their master
        die_with_parent()
        if os.getppid() == 1:
            return 1
    params = _hardware_parameters(args)
    try:
        with contextlib.ExitStack() as stack:
            if args.veth:
                own_veth_pair(args.iface, args.veth)
            elif args.netns:
                stack.enter_context(entered_namespace(args.netns))
            sock = open_raw_socket(args.iface)
    except PermissionError:
        raise UsageError(f'{args.iface}: a raw EtherCAT socket needs CAP_NET_RAW '
                         '(run as root)') from None
    except WireError as exc:
        raise UsageError(str(exc)) from None
    except (OSError, ValueError) as exc:
        reason = exc.strerror if isinstance(exc, OSError) and exc.strerror else exc
        raise UsageError(f'{args.iface}: cannot open a raw socket ({reason})') from None
    try:
        try:
            arm = ArmSegment(params)
        except ValueError as exc:
            raise UsageError(str(exc)) from None
        try:
            clock = (lambda: arm.t) if args.clock == 'plant' else time.monotonic
            server = SegmentServer(arm.segment, sock, clock=clock)
            if args.plant_memory:
                if args.plant_fd is None:
                    raise UsageError('--plant-memory needs --plant-fd')
                _hand_over(arm, server, args.plant_memory, args.plant_fd)
            vendor, product, _ = arm.escs[0].identity
            print(f'ecat-arm slaves: {len(arm.escs)} CiA 402 drive slaves (vendor '
                  f'0x{vendor:08X}, product 0x{product:08X}) on {args.iface}; Ctrl-C stops',
                  file=sys.stderr, flush=True)
            try:
                server.serve_forever(threading.Event())
            finally:
                per_frame = 1e6 * server.process_seconds / max(server.frames, 1)
                print(f'ecat-arm slaves: {server.frames} frames, {server.cycle_frames} cycles '
                      f'({arm.t:.3f} s of plant time), {server.lost_frames} lost, '
                      f'{per_frame:.0f} us per frame in the slaves (longest '
                      f'{1e6 * server.max_process_seconds:.0f} us)', file=sys.stderr)
        finally:
            arm.close()
    finally:
        sock.close()
    return 0


def _hand_over(arm: ArmSegment, server: SegmentServer, name: str, done_fd: int) -> None:
    """Hand the master what is not on the bus through its shared memory block: the plant's
    signals and the counters after every cycle, and the cycle's number once its frame is
    answered (or lost); the state of cycle 0 now, then say ready."""
    from ecat_arm.wire import PlantSignals

    signals = PlantSignals.attach(name, arm.hardware.n, done_fd)

    def publish() -> None:
        signals.publish(arm.hardware.state(), (
            server.frames, server.cycle_frames, server.lost_frames, server.process_seconds,
            server.max_process_seconds, server.cycle_process_seconds, arm.cycle_seconds))

    arm.after_cycle = publish
    server.after_cycle_frame = lambda: signals.done(arm.hardware.cycle)
    publish()
    signals.set_ready()
