"""``ecat-arm perf``: how fast the emulation runs, measured on this machine.

Runs the full graph of an experiment (default ``free_space``: hardware with physics, seven
PD-ADRC servos, the impedance node, the recorder) for a fixed number of cycles and reports

- ``rtf_lockstep_composed`` / ``rtf_lockstep_processes``: simulated time per wall time of the
  lock-step graph, composed and one process per node (measured by the hardware from its first
  to its last cycle, start-up excluded);
- ``dds_publications_per_cycle`` (composed; the rest of its publications stay in memory,
  ``memory_publications_per_cycle``), and the same with a reader of ``/joint_states`` in
  another process (``outside`` mode, with its ``rtf_lockstep_composed_outside_reader``);
- ``rt_miss_per_10k``, ``rt_missed_commands_per_10k``, ``rt_latency_p50_us``,
  ``rt_latency_p99_us``, ``rt_latency_max_us``, ``rt_latency_histogram_us``,
  ``rt_wakeup_p99_us``, ``rt_scheduling``: the composed graph in real-time mode at 1/h —
  missed bus deadlines per 10,000 cycles, commands that missed their frame per 10,000 drive
  cycles, the delay from publishing a state to receiving each servo's command for it (late ones
  included), how late the cycle's timer woke, and the scheduling the cycle got;
- ``rtf_lockstep_composed_foxglove``: the composed lock-step graph with its live view and a
  Foxglove client (``foxglove`` mode: a websockets client in a process of its own) subscribed to
  ``/joint_states``, ``/ft_sensor/wrench`` and ``/transforms``, ``foxglove_messages`` what it
  got and ``foxglove_first_stamp_s`` the stamp of the first (how soon it was subscribed);
- ``rtf_inprocess``: the same experiment in the in-process runner (no DDS), with its bag;
- ``rtf_lockstep_composed_wire``: the composed lock-step graph with ``hardware.bus: wire`` (a
  SOEM master of the emulated segment, docs/design.md §11), its cycle frames per second of wall
  time (``wire_frames_per_s``), the master's mean exchange time per cycle
  (``wire_exchange_us``: send to receive, the slaves included) and the slaves' processing time
  per cycle frame (``wire_slave_us_per_cycle_frame``: datagrams, drives and plant step; the
  drives' and plant's share ``wire_slave_plant_us_per_cycle_frame``).

``--soak SECONDS`` instead runs the composed real-time graph with its recorder for that long
and reports its misses, the growth of the process's resident memory from the end of the first
tenth of the run to the end, and whether the bag holds every cycle's messages.

Every number comes from a run made by this command; nothing is copied.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

from ecat_arm.cli import UsageError
from ecat_arm.commands.run import add_executor_argument, choose_executor


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument('--cycles', type=int, default=5000, help='bus cycles per measurement')
    p.add_argument('--experiment', default='free_space', help='experiment whose graph to run')
    p.add_argument('--json', type=Path, help='write the results here')
    p.add_argument('--only', help='comma-separated subset: ' + ','.join(MODES))
    p.add_argument('--soak', type=float, metavar='SECONDS',
                   help='only a soak run: the composed real-time graph for this long')
    add_executor_argument(p)


MODES = ('composed', 'outside', 'foxglove', 'processes', 'realtime', 'inprocess', 'wire')

OUTSIDE_READER_NODE = 'perf_outside_reader'
#: A reader of /joint_states in a process of its own (``outside`` mode): counts what it gets.
OUTSIDE_READER = '''
import signal, sys, rclpy
from rclpy.node import Node
from sensor_msgs.msg import JointState
from ecat_arm.topics import STATE_QOS
rclpy.init()
node = Node('perf_outside_reader')  # OUTSIDE_READER_NODE
heard = []
node.create_subscription(JointState, '/joint_states', lambda b: heard.append(1), STATE_QOS,
                         raw=True)
stop = []
signal.signal(signal.SIGTERM, lambda *_: stop.append(1))
print('ready', flush=True)
while not stop:
    rclpy.spin_once(node, timeout_sec=0.05)
print(len(heard), flush=True)
'''

FOXGLOVE_TOPICS = ('/joint_states', '/ft_sensor/wrench', '/transforms')
#: A Foxglove client of the live view (``foxglove`` mode): subscribes to FOXGLOVE_TOPICS,
#: counts the messages and remembers the first one's log time.
FOXGLOVE_WATCHER = '''
import json, signal, struct, sys, time
from websockets.sync.client import connect
url, topics = sys.argv[1], set(sys.argv[2:])
stop = []
signal.signal(signal.SIGTERM, lambda *_: stop.append(1))
deadline = time.monotonic() + 120
while True:
    try:
        ws = connect(url, subprotocols=['foxglove.sdk.v1'], max_size=None, proxy=None,
                     legacy=True)
        break
    except OSError:
        if time.monotonic() > deadline:
            raise
        time.sleep(0.05)
count, first = 0, None
with ws:
    wanted = {}
    while len(wanted) < len(topics):
        msg = ws.recv()
        if isinstance(msg, str):
            msg = json.loads(msg)
            if msg.get('op') == 'advertise':
                wanted.update({c['topic']: c['id'] for c in msg['channels']
                               if c['topic'] in topics})
    ws.send(json.dumps({'op': 'subscribe', 'subscriptions': [
        {'id': i, 'channelId': c} for i, c in enumerate(wanted.values())]}))
    print('ready', flush=True)
    while not stop:
        try:
            msg = ws.recv(timeout=0.05)
        except TimeoutError:
            continue
        except Exception:
            break
        if isinstance(msg, bytes) and msg[0] == 1:
            count += 1
            if first is None:
                first = struct.unpack_from('<Q', msg, 5)[0]
print(count, first, flush=True)
'''


def _free_port() -> int:
    import socket
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return int(s.getsockname()[1])


def _rss_kib(pid: int) -> int | None:
    try:
        for line in Path(f'/proc/{pid}/status').read_text().splitlines():
            if line.startswith('VmRSS:'):
                return int(line.split()[1])
    except OSError:
        pass
    return None


def _graph(plan, processes: bool, outside_reader: bool = False,
           rss_samples: list[tuple[float, int]] | None = None,
           foxglove_port: int | None = None) -> dict:
    """Run the plan's graph; the hardware's statistics (and the outside reader's count,
    ``outside_heard``; the composed process's RSS every second into ``rss_samples``; the
    Foxglove client's count and first log time, ``foxglove_heard``, when the plan serves a live
    view on ``foxglove_port``)."""
    from ecat_arm.runtime.launcher import Supervisor
    stats = Path(tempfile.mkdtemp(prefix='ecat_arm_perf_')) / 'stats.json'
    plan.params['hardware']['stats_file'] = str(stats)
    if outside_reader:  # the hardware waits for it as for its own nodes
        plan.params['hardware']['wait_for_nodes'] = [
            *plan.params['hardware']['wait_for_nodes'], OUTSIDE_READER_NODE]
    supervisor = Supervisor(plan, processes=processes, log=lambda line: print(line,
                                                                             file=sys.stderr))
    reader = None
    if outside_reader:  # started first
        reader = subprocess.Popen([sys.executable, '-c', OUTSIDE_READER], env=supervisor.env,
                                  stdout=subprocess.PIPE, text=True, start_new_session=True)
        assert reader.stdout is not None
        if reader.stdout.readline().strip() != 'ready':
            reader.kill()
            raise RuntimeError('the outside reader did not start')
    stop = threading.Event()
    sampler = None
    watcher = None
    try:
        supervisor.start()
        if foxglove_port is not None:  # subscribes while the hardware waits for its graph
            watcher = subprocess.Popen(
                [sys.executable, '-c', FOXGLOVE_WATCHER, f'ws://127.0.0.1:{foxglove_port}',
                 *FOXGLOVE_TOPICS], stdout=subprocess.PIPE, text=True, start_new_session=True)
        if rss_samples is not None:
            pid = next(iter(supervisor.children.values())).pid
            start = time.monotonic()

            def sample() -> None:
                while not stop.wait(1.0):
                    rss = _rss_kib(pid)
                    if rss is not None:
                        rss_samples.append((time.monotonic() - start, rss))
            sampler = threading.Thread(target=sample, daemon=True)
            sampler.start()
        code = supervisor.wait()
    finally:
        stop.set()
        if sampler is not None:
            sampler.join()
        foxglove_heard = None
        if watcher is not None:
            watcher.send_signal(signal.SIGTERM)
            out, _ = watcher.communicate(timeout=30)
            words = out.split()
            foxglove_heard = (int(words[-2]), None if words[-1] == 'None' else int(words[-1])) \
                if len(words) >= 3 else None
        heard = None
        if reader is not None:
            reader.send_signal(signal.SIGTERM)
            out, _ = reader.communicate(timeout=30)
            heard = int(out.split()[-1]) if out.split() else None
    if code != 0 or not stats.exists():
        raise RuntimeError(f'the graph run failed (exit code {code})')
    result = json.loads(stats.read_text())
    result['outside_heard'] = heard
    result['foxglove_heard'] = foxglove_heard
    return result


def _per_cycle(stats: dict, key: str) -> float | None:
    value = stats.get(key)
    return None if value is None else value / max(int(stats['cycles']), 1)


def _realtime_results(stats: dict) -> dict[str, object]:
    drives = sum(1 for _ in stats['missed_commands'])
    return {'rt_miss_per_10k': stats['deadline_misses'] / stats['cycles'] * 1e4,
            'rt_missed_commands_per_10k': sum(stats['missed_commands'])
            / max(stats['frames'] * drives, 1) * 1e4,
            'rt_latency_p50_us': stats['p50_us'], 'rt_latency_p99_us': stats['p99_us'],
            'rt_latency_max_us': stats['max_us'],
            'rt_latency_histogram_us': stats['latency_histogram_us'],
            'rt_wakeup_p99_us': stats['wakeup_p99_us'], 'rt_scheduling': stats['scheduling']}


def soak(plan, seconds: float) -> dict[str, object]:
    """The composed real-time graph with its recorder for ``seconds`` (module docstring)."""
    from ecat_arm.bag.reader import BagReader
    from ecat_arm.topics import HARDWARE_TOPICS
    samples: list[tuple[float, int]] = []
    stats = _graph(plan, processes=False, rss_samples=samples)
    out: dict[str, object] = {'soak_s': seconds, 'cycles': stats['cycles'],
                              **_realtime_results(stats)}
    settled = [rss for t, rss in samples if t >= seconds / 10]
    if len(settled) >= 2:
        out['rss_start_kib'], out['rss_end_kib'] = settled[0], settled[-1]
        out['rss_growth_percent'] = 100.0 * (settled[-1] - settled[0]) / settled[0]
    if plan.bag_dir is not None:
        reader = BagReader(plan.bag_dir)
        counts = {name: info.count for name, info in reader.topics.items()}
        per_cycle = [t for t in HARDWARE_TOPICS if t != '/diagnostics']
        # Every state of cycles 0..N and its servos' commands (one per state each).
        states = int(stats['cycles']) + 1
        out['bag_complete'] = reader.complete
        out['bag_states_missing'] = {t: states - counts.get(t, 0) for t in per_cycle
                                     if counts.get(t, 0) != states}
    return out


def _machine() -> dict[str, object]:
    model = ''
    try:
        for line in Path('/proc/cpuinfo').read_text().splitlines():
            if line.startswith('model name'):
                model = line.split(':', 1)[1].strip()
                break
    except OSError:
        pass
    return {'cpus': os.cpu_count(), 'cpu_model': model, 'python': platform.python_version(),
            'platform': platform.platform(), 'load_average_1min': os.getloadavg()[0],
            'reference_loop_s': reference_loop()}


def reference_loop() -> float:
    """Seconds this Python takes for a fixed loop (5 million multiply-adds): how fast the
    machine is at the moment, so runs made at different times (a shared host, a CPU that
    throttles) can be compared."""
    start = time.perf_counter()
    total = 0
    for i in range(5_000_000):
        total += i * i
    return time.perf_counter() - start


def run(args: argparse.Namespace) -> int:
    from ecat_arm.runtime.inprocess import simulate
    from ecat_arm.runtime.launcher import plan_run
    from ecat_arm_core.config import ConfigError
    if args.cycles < 100:
        raise UsageError('--cycles must be at least 100')
    if args.soak is not None and not args.soak >= 1.0:
        raise UsageError('--soak must be at least 1 second')
    executor = choose_executor(args)
    modes = MODES if not args.only else tuple(m.strip() for m in args.only.split(','))
    unknown = set(modes) - set(MODES)
    if unknown:
        raise UsageError(f'--only: unknown mode {sorted(unknown)[0]!r} ({", ".join(MODES)})')
    work = Path(tempfile.mkdtemp(prefix='ecat_arm_perf_'))

    def plan(name: str, realtime: bool = False, foxglove: tuple[str, int] | None = None):
        try:
            probe = plan_run(args.experiment, bag=str(work / f'{name}_probe'), realtime=realtime)
            h = float(probe.params['hardware']['cycle_time'])
            return plan_run(args.experiment, duration=args.cycles * h, bag=str(work / name),
                            realtime=realtime, foxglove=foxglove), h
        except ConfigError as exc:
            raise UsageError(str(exc)) from None

    results: dict[str, object] = {'experiment': args.experiment, 'cycles': args.cycles,
                                  'executor': executor,
                                  'machine': _machine()}
    if args.soak is not None:
        modes = ()
        print(f'perf: soak of {args.soak:g} s ...', file=sys.stderr, flush=True)
        p, h = plan('soak', realtime=True)
        p.params['hardware']['duration'] = args.soak
        results.update(soak(p, args.soak))
    for mode in modes:
        print(f'perf: {mode} ...', file=sys.stderr, flush=True)
        if mode == 'inprocess':
            p, h = plan('inprocess')
            r = simulate(p)
            results['rtf_inprocess'] = r.real_time_factor
        elif mode == 'realtime':
            p, h = plan('realtime', realtime=True)
            results.update(_realtime_results(_graph(p, processes=False)))
        elif mode == 'foxglove':
            port = _free_port()
            p, h = plan('foxglove', foxglove=('127.0.0.1', port))
            stats = _graph(p, processes=False, foxglove_port=port)
            results['rtf_lockstep_composed_foxglove'] = stats['cycles'] * h / stats['wall_s']
            heard = stats['foxglove_heard']
            results['foxglove_messages'] = heard[0] if heard else None
            results['foxglove_first_stamp_s'] = (heard[1] * 1e-9 if heard and heard[1] is not None
                                                  else None)
        elif mode == 'wire':
            p, h = plan('wire')
            p.params['hardware']['bus'] = 'wire'
            stats = _graph(p, processes=False)
            results['rtf_lockstep_composed_wire'] = stats['cycles'] * h / stats['wall_s']
            results['wire_frames_per_s'] = stats['wire_cycles'] / stats['wall_s']
            results.update({key: stats[key] for key in (
                'wire_lost_frames', 'wire_exchange_us', 'wire_slave_frames',
                'wire_slave_us_per_cycle_frame', 'wire_slave_plant_us_per_cycle_frame',
                'wire_slave_max_us')})
        elif mode == 'outside':
            p, h = plan('outside')
            stats = _graph(p, processes=False, outside_reader=True)
            results['rtf_lockstep_composed_outside_reader'] = stats['cycles'] * h / stats['wall_s']
            results['dds_publications_per_cycle_outside_reader'] = _per_cycle(
                stats, 'dds_publications')
            results['outside_reader_states'] = stats['outside_heard']
        else:
            p, h = plan(mode)
            stats = _graph(p, processes=mode == 'processes')
            results[f'rtf_lockstep_{mode}'] = stats['cycles'] * h / stats['wall_s']
            results[f'lockstep_timeouts_{mode}'] = stats['lockstep_timeouts']
            results[f'recorder_hold_s_{mode}'] = stats['recorder_hold_s']
            if mode == 'composed':
                results['dds_publications_per_cycle'] = _per_cycle(stats, 'dds_publications')
                results['memory_publications_per_cycle'] = _per_cycle(
                    stats, 'memory_publications')
    for key, value in results.items():
        if key != 'machine':
            print(f'{key}: {value:.3g}' if isinstance(value, float) else f'{key}: {value}')
    if args.json:
        args.json.write_text(json.dumps(results, indent=2))
    return 0
