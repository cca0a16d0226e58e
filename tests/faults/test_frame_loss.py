"""Frame loss: with 1 % of the bus frames lost (``hardware.fault.frame_loss=0.01``) PD-ADRC
still tracks the joint-4 torque steps on the rigid fixture (steady-state error at most twice
the nominal one, from the bags through the report's analysis), the drive never trips its
watchdog, and /diagnostics counts the lost frames (about 1 % of the cycles). In-process runs:
the same plant, servo and bag as the lock-step graph (tests/ros/test_inprocess_matches_graph.py).
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from ecat_arm.analysis.report import analyse_bag
from ecat_arm.bag.reader import BagReader
from ecat_arm.runtime.inprocess import simulate
from ecat_arm.runtime.launcher import plan_run

DURATION = 3.0
LOSS = 0.01


def _run(tmp_path, name: str, sets: list[str]):
    plan = plan_run('torque_step_rigid', duration=DURATION, sets=sets, bag=str(tmp_path / name))
    simulate(plan)
    return tmp_path / name


def _last_drive_status(bag, drive: str) -> dict[str, str]:
    last = None
    for m in BagReader(bag).messages(['/diagnostics'], raw=False):
        last = m.data
    assert last is not None
    status = next(s for s in last.status if s.hardware_id == drive)
    return {kv.key: kv.value for kv in status.values}


@pytest.fixture(scope='module')
def bags(tmp_path_factory):
    tmp_path = tmp_path_factory.mktemp('frame_loss')
    return (_run(tmp_path, 'nominal', []),
            _run(tmp_path, 'lossy', [f'hardware.fault.frame_loss={LOSS}']))


def test_pd_adrc_tracks_torque_steps_with_one_percent_frame_loss(bags) -> None:
    nominal, lossy = (analyse_bag(b) for b in bags)
    ess_nominal = nominal.metrics['step']['ess_nm']
    ess_lossy = lossy.metrics['step']['ess_nm']
    assert lossy.metrics['step']['n_steps'] == nominal.metrics['step']['n_steps'] >= 2
    assert 0.0 < ess_lossy <= 2.0 * ess_nominal
    assert lossy.metrics['step']['overshoot_pct'] <= 2.0 * nominal.metrics['step'][
        'overshoot_pct']
    # The loss did act on the loop: the sensed torque differs from the nominal run.
    assert np.abs(lossy.signals['sensed'] - nominal.signals['sensed']).max() > 0.05


def test_lost_frames_are_counted_on_diagnostics_at_the_injected_rate(bags) -> None:
    nominal = _last_drive_status(bags[0], 'joint4')
    lossy = _last_drive_status(bags[1], 'joint4')
    assert nominal['lost_frames'] == '0' and nominal['missed_commands'] == '0'
    cycles = round(DURATION / 1e-3)
    lost = int(lossy['lost_frames'])
    # Binomial(cycles, LOSS): within four standard deviations of the mean.
    assert abs(lost - cycles * LOSS) <= 4 * math.sqrt(cycles * LOSS * (1 - LOSS))
    # Every frame lost while the drive was enabled is a missed command (not during the
    # 4-cycle enable sequence); none came near the 100 ms watchdog.
    assert 0 <= lost - int(lossy['missed_commands']) <= 4
    assert lossy['watchdog_trips'] == '0' and lossy['state'] == 'Operation enabled'
