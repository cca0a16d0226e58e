"""scripts/perf_results.py: README's performance block from `ecat-arm perf --json` files."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
SCRIPT = REPO / 'scripts' / 'perf_results.py'
MACHINE = {'cpus': 2, 'cpu_model': 'Test CPU', 'python': '3.11.7', 'load_average_1min': 0.5,
           'reference_loop_s': 1.25}


def _perf(tmp_path: Path, name: str, experiment: str, **values: float) -> Path:
    path = tmp_path / f'{name}.json'
    path.write_text(json.dumps({'experiment': experiment, 'cycles': 5000, 'machine': MACHINE,
                                'rt_scheduling': 'SCHED_FIFO 80, CPUs 0,1', **values}))
    return path


def _run(*args: object) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(SCRIPT), *map(str, args)], capture_output=True,
                          text=True, timeout=60)


def test_medians_ranges_and_verdicts_come_from_the_runs(tmp_path) -> None:
    files = [_perf(tmp_path, 'a', 'free_space', rtf_lockstep_composed=1.2, rt_miss_per_10k=4.0,
                   rtf_inprocess=2.5),
             _perf(tmp_path, 'b', 'free_space', rtf_lockstep_composed=1.6, rt_miss_per_10k=30.0,
                   rtf_inprocess=2.7),
             _perf(tmp_path, 'c', 'free_space', rtf_lockstep_composed=1.4, rt_miss_per_10k=8.0,
                   rtf_inprocess=2.6),
             _perf(tmp_path, 'd', 'config/experiments/torque_step_rigid.yaml',
                   rtf_lockstep_composed=3.4)]
    result = _run(*files)
    assert result.returncode == 0, result.stderr
    rows = {line.split(' | ')[0]: line for line in result.stdout.splitlines()}
    composed = rows['| lock-step composed, × real time']
    # median 1.40 of three (range 1.20–1.60); torque step 3.40; full graph < 1.5, step ≥ 3
    assert '| 1.40 (1.20–1.60) | 3.40 |' in composed
    assert 'free_space: **missed**; torque_step_rigid: met' in composed
    assert '| 8 (4–30) | — | < 10 | met |' in rows['| real time: missed deadlines per 10k cycles']
    assert '**missed**' in rows['| in-process, × real time']
    assert '`free_space` (3 runs) | `torque_step_rigid` (1 run)' in result.stdout
    assert 'load average when each run began: 0.50, 0.50, 0.50, 0.50;' in result.stdout
    assert '(`reference_loop_s`, less is faster): 1.25 s, 1.25 s, 1.25 s, 1.25 s.' \
        in result.stdout


def test_the_block_is_rewritten_between_its_markers_and_bad_input_exits_2(tmp_path) -> None:
    doc = tmp_path / 'README.md'
    doc.write_text('intro\n<!-- perf-results:begin -->\nold\n<!-- perf-results:end -->\nrest\n')
    sys.path.insert(0, str(SCRIPT.parent))
    try:
        import perf_results
    finally:
        sys.path.remove(str(SCRIPT.parent))
    perf_results.write_doc('new\n', doc)
    assert doc.read_text() == ('intro\n<!-- perf-results:begin -->\nnew\n'
                               '<!-- perf-results:end -->\nrest\n')
    bad = tmp_path / 'bad.json'
    bad.write_text('{"x": 1}')
    result = _run(bad)
    assert result.returncode == 2 and 'not an ecat-arm perf --json file' in result.stderr
    assert result.stderr.count('\n') == 1


def test_a_soak_run_gets_a_table_of_its_own(tmp_path) -> None:
    full = _perf(tmp_path, 'a', 'free_space', rtf_lockstep_composed=1.2, rt_miss_per_10k=4.0)
    soak = _perf(tmp_path, 'soak', 'free_space', soak_s=600.0, cycles=600000,
                 rt_miss_per_10k=12.5, rt_missed_commands_per_10k=3.0, rt_latency_p99_us=880.0,
                 rss_growth_percent=1.25, rss_start_kib=204800, rss_end_kib=207360,
                 bag_complete=True, bag_states_missing={})
    result = _run(full, soak)
    assert result.returncode == 0, result.stderr
    assert '`free_space` (1 run)' in result.stdout  # the soak is not a run of the table
    assert ('| 600 s of `free_space` | 600,000 | 12 | 3 | 880 | 1.2 % (200 → 202 MiB) '
            '(target < 5 %) | every cycle of every state topic |') in result.stdout
