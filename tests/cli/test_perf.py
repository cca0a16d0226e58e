"""`ecat-arm perf` measures every mode it reports (numbers are benchmarks: only their presence
and plausibility are asserted, never a speed)."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from ecat_arm_core.config import config_dir

ECAT_ARM = [sys.executable, '-m', 'ecat_arm.cli']


@pytest.mark.ros
@pytest.mark.slow
def test_perf_json_has_every_measurement(ros_env, tmp_path: Path) -> None:
    # torque_step_rigid with a generous lockstep_timeout: a frame is lost when a node stalls
    # longer than that (wall clock), which a loaded machine must not decide.
    experiment = yaml.safe_load((config_dir() / 'experiments' / 'torque_step_rigid.yaml')
                                .read_text())
    experiment['parameters']['hardware']['ros__parameters']['lockstep_timeout'] = 30.0
    path = tmp_path / 'torque_step_rigid.yaml'
    path.write_text(yaml.safe_dump(experiment))
    out = tmp_path / 'perf.json'
    result = subprocess.run(
        [*ECAT_ARM, 'perf', '--experiment', str(path), '--cycles', '300',
         '--json', str(out)], env=ros_env, cwd=tmp_path, capture_output=True, text=True,
        timeout=900)
    assert result.returncode == 0, result.stderr[-3000:]
    doc = json.loads(out.read_text())
    for key in ('rtf_lockstep_composed', 'rtf_lockstep_processes', 'rtf_inprocess'):
        assert 0.0 < doc[key] < 1000.0, key
    assert doc['rt_miss_per_10k'] >= 0.0 and 0.0 <= doc['rt_missed_commands_per_10k'] <= 1e4
    assert 0.0 < doc['rt_latency_p50_us'] <= doc['rt_latency_p99_us']
    assert sum(doc['rt_latency_histogram_us'].values()) > 0 and doc['rt_scheduling']
    # A reader in another process takes /joint_states off the in-memory path, and only that.
    assert doc['outside_reader_states'] > 0
    assert doc['memory_publications_per_cycle'] > 0
    assert doc['dds_publications_per_cycle_outside_reader'] \
        == pytest.approx(doc['dds_publications_per_cycle'] + 1.0, abs=0.01)
    assert doc['machine']['cpus'] >= 1 and doc['cycles'] == 300
    assert doc['machine']['reference_loop_s'] > 0.0
    assert doc['lockstep_timeouts_composed'] == 0  # no stall of 30 s: no frame lost


def test_perf_refuses_bad_arguments(ros_env) -> None:
    for args, message in ((['--cycles', '5'], 'at least 100'),
                          (['--only', 'warp'], 'unknown mode')):
        result = subprocess.run([*ECAT_ARM, 'perf', *args], env=ros_env, capture_output=True,
                                text=True, timeout=120)
        assert result.returncode == 2 and message in result.stderr
