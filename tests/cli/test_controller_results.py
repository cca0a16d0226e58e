"""scripts/controller_results.py: docs/controllers.md's results block from a bench's output."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
SCRIPT = REPO / 'scripts' / 'controller_results.py'
STEP = {'rise_time_ms': 65.0, 'overshoot_pct': 1.268, 'settling_time_ms': None,
        'ess_nm': 0.0614, 'friction_reduction_pct': 99.7}
REPORT = '''# bench

## Table 2

| x |

## Where the targets stand

### PD-ADRC

| target | limit | here | |
|---|---:|---:|---|
| e_ss rigid [Nm] | ≤ 0.1 | 0.061 | met |

## Runs
'''


def _bench(out: Path) -> Path:
    out.mkdir()
    (out / 'table1.json').write_text(json.dumps(
        {'pd_adrc': {'rigid': STEP, 'elastic': dict(STEP, settling_time_ms=499.6)}}))
    (out / 'harmonic.json').write_text(json.dumps(
        {'dlr': {'0.1hz': {'rms_nm': 1.618, 'lag_ms': 127.0},
                 '1hz': {'rms_nm': 2.462, 'lag_ms': 17.4}}}))
    (out / 'table2.json').write_text(json.dumps(
        {'tdc': {'fz_mean_n': 284.795, 'fz_max_n': 410.31, 'x_max_mm': 157.46,
                 'vx_mean_mms': 149.83}}))
    (out / 'report.md').write_text(REPORT)
    return out


def _script(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, str(SCRIPT), *args], capture_output=True, text=True,
                          timeout=60, cwd=REPO)


def test_the_block_has_each_laws_row_and_the_reports_targets(tmp_path):
    proc = _script(str(_bench(tmp_path / 'bench')))
    assert proc.returncode == 0, proc.stderr
    text = proc.stdout
    assert '| PD-ADRC | 65 | 1.3 | ∞ | 0.061 | 65 | 1.3 | 500 | 0.061 |' in text
    assert '| DLR | 1.62 | 127 | 2.46 | 17 |' in text
    assert '| TDC | 284.80 | 410.31 | 157.46 | 149.83 |' in text
    # the report's section, its headings one level down, and nothing after it
    assert '#### PD-ADRC\n\n| target | limit | here | |' in text
    assert '| e_ss rigid [Nm] | ≤ 0.1 | 0.061 | met |' in text and '## Runs' not in text


def test_a_bench_without_its_files_is_refused_in_one_line(tmp_path):
    proc = _script(str(tmp_path / 'nothing'))
    assert proc.returncode == 2
    assert proc.stderr.startswith('controller_results: ') and proc.stderr.count('\n') == 1


def test_the_documents_block_is_the_one_the_script_writes():
    # docs/controllers.md holds a rendered block: its markers are there, once, and it has the
    # five laws' rows of every table
    text = (REPO / 'docs' / 'controllers.md').read_text()
    assert text.count('<!-- bench-results:begin -->') == 1
    block = text.split('<!-- bench-results:begin -->')[1].split('<!-- bench-results:end -->')[0]
    for law in ('TDC', 'DLR', 'ADRC', 'PD-ADRC', 'PID'):
        assert block.count(f'\n| {law} | ') == 3, law
    assert '#### Where the targets stand' in block
