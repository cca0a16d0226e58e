"""The composed graph delivers between its nodes in memory (ecat_arm/runtime/intra_process.py),
and a reader in another process still gets every message: a counter of /joint_states started
beside a lock-step and a real-time run sees each cycle's state exactly once, from the cycle it
was matched to the last, the same stamps as the bag. The run is stopped (Ctrl-C) once the
counter has heard HEARD states, so no assumption is made on how fast discovery is."""
from __future__ import annotations

import os
import select
import signal
import subprocess
import sys

import numpy as np
import pytest

from ecat_arm.bag.reader import BagReader

pytestmark = [pytest.mark.ros, pytest.mark.slow]

# The counter takes every queued message at each wake-up (the lean executor, without in-memory
# delivery): a lock-step graph runs at several times real time, and a reader taking one message
# per spin falls more than the writers' 1000 messages of history behind on a loaded machine.
COUNTER = '''
import signal, sys, rclpy
from rclpy.node import Node
from sensor_msgs.msg import JointState
from ecat_arm.runtime.lean_executor import LeanExecutor
from ecat_arm.topics import STATE_QOS
rclpy.init()
node = Node('outside_counter')
executor = LeanExecutor(intra_process=False)
executor.add_node(node)
stamps = []
node.create_subscription(JointState, '/joint_states',
                         lambda b: stamps.append(int.from_bytes(b[4:8], 'little') * 10**9
                                                 + int.from_bytes(b[8:12], 'little')),
                         STATE_QOS, raw=True)
stop = []
signal.signal(signal.SIGTERM, lambda *_: stop.append(1))
print('ready', flush=True)
told = False
while not stop:
    executor.spin_once(0.05)
    if not told and len(stamps) >= int(sys.argv[2]):
        told = True
        print('heard', flush=True)
for _ in range(40):  # what is still queued
    executor.spin_once(0.005)
executor.shutdown()
open(sys.argv[1], 'w').write('\\n'.join(map(str, stamps)))
node.destroy_node()
rclpy.shutdown()
'''


HEARD = 1000


def _line(stream, timeout: float) -> str:
    ready, _, _ = select.select([stream], [], [], timeout)
    assert ready, f'no line from the counter within {timeout} s'
    return stream.readline().strip()


@pytest.mark.parametrize('mode', ['lockstep', 'realtime'])
def test_a_reader_in_another_process_gets_every_state_once(mode, ros_env, tmp_path, processes):
    out = tmp_path / 'stamps.txt'
    counter = subprocess.Popen([sys.executable, '-c', COUNTER, str(out), str(HEARD)],
                               env=ros_env, stdout=subprocess.PIPE, text=True,
                               start_new_session=True)
    processes.append(counter)
    assert counter.stdout is not None and _line(counter.stdout, 60) == 'ready'
    run = subprocess.Popen(
        [sys.executable, '-m', 'ecat_arm.cli', 'run', 'torque_step_rigid', '--duration', '600',
         '--bag', str(tmp_path / 'bag')] + (['--realtime'] if mode == 'realtime' else []),
        env=ros_env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
        start_new_session=True)
    processes.append(run)
    assert _line(counter.stdout, 120) == 'heard'
    os.killpg(run.pid, signal.SIGINT)
    _, err = run.communicate(timeout=120)
    assert run.returncode == 0, err[-2000:]
    os.killpg(counter.pid, signal.SIGTERM)
    counter.wait(timeout=30)
    assert counter.returncode == 0
    heard = np.array([int(s) for s in out.read_text().split()], dtype=np.int64)
    reader = BagReader(tmp_path / 'bag')
    assert reader.complete
    _log, recorded, _data = reader.raw('/joint_states')
    recorded = np.sort(recorded)
    assert heard.size >= HEARD and np.unique(heard).size == heard.size  # no state twice
    # every state from the first one heard to the last, in the order published
    assert np.array_equal(heard, recorded[recorded >= heard[0]])
    if mode == 'lockstep':  # every cycle, none skipped
        assert np.array_equal(recorded, np.arange(recorded.size) * 1_000_000)
