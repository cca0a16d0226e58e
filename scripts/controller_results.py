"""The results block of docs/controllers.md ("Results on the arm"), rendered from a bench's
output: its table1.json, harmonic.json and table2.json (the five laws side by side) and the
"Where the targets stand" section of its report.md, so the document shows what the bench
measured and nothing typed by hand::

    ecat-arm bench all --inprocess --out reports/bench
    PYTHONPATH=ros2_ws/src/ecat_arm_core:ros2_ws/src/ecat_arm \\
        python scripts/controller_results.py reports/bench            # print the block
    ... python scripts/controller_results.py reports/bench --write-doc  # rewrite it in the doc
"""
from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path
from typing import Any

from doc_block import write_block  # scripts/: its own directory is on sys.path

from ecat_arm.analysis.bench.explanations import title
from ecat_arm.analysis.bench.results import fmt

DOC = Path(__file__).resolve().parents[1] / 'docs' / 'controllers.md'
BLOCK = 'bench-results'
ENVIRONMENTS = ('rigid', 'elastic')
STEP = (('rise_time_ms', 't_r ms', 0), ('overshoot_pct', 'M_p %', 1),
        ('settling_time_ms', 't_s ms', 0), ('ess_nm', 'e_ss Nm', 3))
TRACKING = (('0.1hz', '0.1 Hz'), ('1hz', '1 Hz'))
POLISHING = (('fz_mean_n', 'mean \\|F_z error\\| N', 2),
             ('fz_max_n', 'max \\|F_z error\\| N', 2), ('x_max_mm', 'max \\|x error\\| mm', 2),
             ('vx_mean_mms', 'mean \\|v_x error\\| mm/s', 2))


def _cell(value: Any, digits: int, metric: str) -> str:
    # null in table1.json: a level never reached or, for t_s, a step that never settles
    if value is None and metric == 'settling_time_ms':
        return '∞'
    return fmt(value, digits)


def _targets(report: str) -> list[str]:
    """The "Where the targets stand" section of report.md, its headings one level down."""
    match = re.search(r'^## Where the targets stand\n(.*?)(?=^## )', report, re.S | re.M)
    if match is None:
        raise ValueError('report.md has no "Where the targets stand" section')
    return [line.replace('### ', '#### ', 1) if line.startswith('### ') else line
            for line in match.group(1).strip('\n').splitlines()]


def block(bench: Path) -> str:
    """The block's markdown from the bench output directory ``bench``."""
    table1 = json.loads((bench / 'table1.json').read_text())
    harmonic = json.loads((bench / 'harmonic.json').read_text())
    table2 = json.loads((bench / 'table2.json').read_text())
    lines = ['Table 1, joint 4, mean of the steps (sensed torque):', '',
             '| controller | ' + ' | '.join(f'{env} {label}' for env in ENVIRONMENTS
                                          for _, label, _ in STEP) + ' |',
             '|---|' + '---:|' * (len(ENVIRONMENTS) * len(STEP))]
    for c, by_env in table1.items():
        lines.append(f'| {title(c)} | ' + ' | '.join(
            _cell(by_env.get(env, {}).get(metric), digits, metric)
            for env in ENVIRONMENTS for metric, _, digits in STEP) + ' |')
    lines += ['', 'Fig. 11, 25 ± 20 Nm on the foam:', '',
              '| controller | ' + ' | '.join(f'RMS {label} Nm | lag {label} ms'
                                           for _, label in TRACKING) + ' |',
              '|---|' + '---:|' * (2 * len(TRACKING))]
    for c, by_f in harmonic.items():
        lines.append(f'| {title(c)} | ' + ' | '.join(
            f'{fmt(by_f.get(key, {}).get("rms_nm"), 2)} | {fmt(by_f.get(key, {}).get("lag_ms"), 0)}'
            for key, _ in TRACKING) + ' |')
    lines += ['', 'Table 2, the polishing stroke on the foam (f_zd = −20 N), the paper\'s '
              'open-loop force law:', '',
              '| controller | ' + ' | '.join(label for _, label, _ in POLISHING) + ' |',
              '|---|' + '---:|' * len(POLISHING)]
    for c, row in table2.items():
        lines.append(f'| {title(c)} | ' + ' | '.join(fmt(row.get(metric), digits)
                                                   for metric, _, digits in POLISHING) + ' |')
    lines += ['', '#### Where the targets stand', '']
    lines += _targets((bench / 'report.md').read_text())
    return '\n'.join(lines) + '\n'


def write_doc(text: str, doc: Path = DOC) -> None:
    write_block(doc, BLOCK, text)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('bench', type=Path, help='a bench output directory (--out of ecat-arm bench)')
    ap.add_argument('--write-doc', action='store_true', help=f'rewrite the block in {DOC.name}')
    args = ap.parse_args(argv)
    try:
        text = block(args.bench)
        if args.write_doc:
            write_doc(text)
    except (OSError, ValueError) as exc:  # json.JSONDecodeError is a ValueError
        print(f'controller_results: {exc}', file=sys.stderr)
        return 2
    if not args.write_doc:
        print(text, end='')
    return 0


if __name__ == '__main__':
    sys.exit(main())
