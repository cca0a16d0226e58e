"""`ecat-arm perf` measures every mode it reports (numbers are benchmarks: only their presence
and plausibility are asserted, never a speed)."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ECAT_ARM = [sys.executable, '-m', 'ecat_arm.cli']


@pytest.mark.ros
@pytest.mark.slow
def test_perf_json_has_every_measurement(ros_env, tmp_path: Path) -> None:
    out = tmp_path / 'perf.json'
    result = subprocess.run(
        [*ECAT_ARM, 'perf', '--experiment', 'torque_step_rigid', '--cycles', '300',
         '--json', str(out)], env=ros_env, cwd=tmp_path, capture_output=True, text=True,
        timeout=900)
    assert result.returncode == 0, result.stderr[-3000:]
    doc = json.loads(out.read_text())
    for key in ('rtf_lockstep_composed', 'rtf_lockstep_processes', 'rtf_inprocess'):
        assert 0.0 < doc[key] < 1000.0, key
    assert doc['rt_miss_per_10k'] >= 0.0
    assert 0.0 < doc['rt_latency_p50_us'] <= doc['rt_latency_p99_us']
    assert doc['machine']['cpus'] >= 1 and doc['cycles'] == 300
    assert doc['lockstep_timeouts_composed'] == 0  # a healthy lock-step run loses no frame


def test_perf_refuses_bad_arguments(ros_env) -> None:
    for args, message in ((['--cycles', '5'], 'at least 100'),
                          (['--only', 'warp'], 'unknown mode')):
        result = subprocess.run([*ECAT_ARM, 'perf', *args], env=ros_env, capture_output=True,
                                text=True, timeout=120)
        assert result.returncode == 2 and message in result.stderr
