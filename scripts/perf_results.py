"""The performance block of README.md, rendered from `ecat-arm perf --json` files, so the README
shows what perf measured and nothing typed by hand::

    ecat-arm perf --json reports/perf/free_space_1.json            # as many runs as wanted
    ecat-arm perf --experiment torque_step_rigid --json reports/perf/torque_step_1.json
    PYTHONPATH=ros2_ws/src/ecat_arm_core:ros2_ws/src/ecat_arm \\
        python scripts/perf_results.py reports/perf/*.json              # print the block
    ... python scripts/perf_results.py reports/perf/*.json --write-doc  # rewrite it in README

Runs of the same experiment are summarised as their median and range: on a shared 2-core
machine the spread from run to run is part of the result.
"""
from __future__ import annotations

import argparse
import json
import statistics
import sys
from collections.abc import Callable
from pathlib import Path

from doc_block import write_block  # scripts/: its own directory is on sys.path

DOC = Path(__file__).resolve().parents[1] / 'README.md'
BLOCK = 'perf-results'
FULL, STEP = 'free_space', 'torque_step_rigid'

Target = tuple[str, Callable[[float], bool]]

#: (key, label, digits, {experiment: (the target's text, its test on the median)})
ROWS: tuple[tuple[str, str, int, dict[str, Target]], ...] = (
    ('rtf_lockstep_composed', 'lock-step composed, × real time', 2,
     {FULL: ('≥ 1.5 (stretch 2.5)', lambda v: v >= 1.5), STEP: ('≥ 3', lambda v: v >= 3.0)}),
    ('rtf_lockstep_composed_outside_reader',
     '… with a reader of /joint_states in another process', 2, {}),
    ('rtf_lockstep_composed_foxglove',
     '… with the live view and a Foxglove client of /joint_states, wrench, transforms', 2, {}),
    ('foxglove_slowdown_percent', '… the live view\'s cost, % slower than composed', 1,
     {FULL: ('≤ 10', lambda v: v <= 10.0), STEP: ('≤ 10', lambda v: v <= 10.0)}),
    ('dds_publications_per_cycle', 'DDS publications per cycle (composed)', 1, {}),
    ('dds_publications_per_cycle_outside_reader', '… with the outside reader', 1, {}),
    ('memory_publications_per_cycle', 'in-memory publications per cycle', 1, {}),
    ('rtf_lockstep_processes', 'lock-step, one process per node, × real time', 2,
     {FULL: ('≥ 0.2 (no regression)', lambda v: v >= 0.2)}),
    ('rt_miss_per_10k', 'real time: missed deadlines per 10k cycles', 0,
     {FULL: ('< 10', lambda v: v < 10.0)}),
    ('rt_missed_commands_per_10k', 'real time: missed commands per 10k drive cycles', 0, {}),
    ('rt_latency_p50_us', 'real time: state → command p50, µs', 0, {}),
    ('rt_latency_p99_us', 'real time: state → command p99, µs', 0,
     {FULL: ('< 500', lambda v: v < 500.0)}),
    ('rt_wakeup_p99_us', 'real time: timer wake-up lateness p99, µs', 0, {}),
    ('rtf_inprocess', 'in-process, × real time', 2,
     {FULL: ('≥ 5 (stretch 10)', lambda v: v >= 5.0)}),
    ('rtf_lockstep_composed_wire', 'lock-step composed on the EtherCAT wire (SOEM master, '
     'emulated segment), × real time', 2, {STEP: ('≥ 0.5', lambda v: v >= 0.5)}),
    ('wire_frames_per_s', '… cycle frames per second', 0, {}),
    ('wire_exchange_us', '… master: send to receive per cycle, µs', 0, {}),
    ('wire_slave_us_per_cycle_frame', '… slaves: processing per cycle frame, µs', 0, {}),
    ('wire_slave_plant_us_per_cycle_frame', '… of which the drives and the plant step, µs', 0,
     {}),
)


SOAK = 'soak'  # the key of `perf --soak` runs among the experiments


def load(paths: list[Path]) -> dict[str, list[dict]]:
    """The perf documents by experiment, soak runs apart (ValueError for a file that is not
    one)."""
    runs: dict[str, list[dict]] = {}
    for path in paths:
        doc = json.loads(path.read_text())
        if not isinstance(doc, dict) or 'experiment' not in doc or 'machine' not in doc:
            raise ValueError(f'{path}: not an ecat-arm perf --json file')
        key = SOAK if 'soak_s' in doc else Path(str(doc['experiment'])).stem
        composed, live = doc.get('rtf_lockstep_composed'), doc.get('rtf_lockstep_composed_foxglove')
        if composed and live:  # the same run's two measurements
            doc['foxglove_slowdown_percent'] = 100.0 * (1.0 - live / composed)
        runs.setdefault(key, []).append(doc)
    return runs


def _soak_lines(soaks: list[dict]) -> list[str]:
    lines = ['', '`perf --soak` (the composed real-time graph with its recorder):', '',
             '| run | cycles | missed deadlines per 10k | missed commands per 10k | '
             'p99 state → command µs | RSS growth | bag |', '|---|---:|---:|---:|---:|---:|---|']
    for d in soaks:
        missing = d.get('bag_states_missing')
        bag = ('every cycle of every state topic' if d.get('bag_complete') and not missing
               else f'missing: {missing}')
        growth = d.get('rss_growth_percent')
        lines.append(f'| {d["soak_s"]:g} s of `{d["experiment"]}` | {d["cycles"]:,} | '
                     f'{d["rt_miss_per_10k"]:,.0f} | {d["rt_missed_commands_per_10k"]:,.0f} | '
                     f'{d["rt_latency_p99_us"]:,.0f} | '
                     + (f'{growth:.1f} % ({d["rss_start_kib"] / 1024:.0f} → '
                        f'{d["rss_end_kib"] / 1024:.0f} MiB)' if growth is not None else '—')
                     + f' (target < 5 %) | {bag} |')
    return lines


def _summary(values: list[float], digits: int) -> str:
    med = statistics.median(values)
    text = f'{med:,.{digits}f}'
    if len(values) > 1:
        text += f' ({min(values):,.{digits}f}–{max(values):,.{digits}f})'
    return text


def block(runs: dict[str, list[dict]]) -> str:
    soaks = runs.pop(SOAK, [])
    experiments = [e for e in (FULL, STEP) if e in runs] + sorted(set(runs) - {FULL, STEP})
    if not experiments:
        raise ValueError('no perf files given')
    header = ' | '.join(f'`{e}` ({len(runs[e])} run{"s" if len(runs[e]) > 1 else ""})'
                        for e in experiments)
    lines = [f'| measured (median, range) | {header} | target | |',
             '|---|' + '---:|' * len(experiments) + '---|---|']
    for key, label, digits, targets in ROWS:
        cells, texts, verdicts = [], [], []
        for e in experiments:
            values = [float(d[key]) for d in runs[e] if d.get(key) is not None]
            cells.append(_summary(values, digits) if values else '—')
            if e in targets:
                text, test = targets[e]
                texts.append(text if len(targets) == 1 else f'{e}: {text}')
                if values:
                    verdict = 'met' if test(statistics.median(values)) else '**missed**'
                    verdicts.append(verdict if len(targets) == 1 else f'{e}: {verdict}')
        lines.append(f'| {label} | ' + ' | '.join(cells)
                     + f' | {"; ".join(texts)} | {"; ".join(verdicts)} |')
    machine = next(iter(runs[experiments[0]]))['machine']
    loads = [d['machine'].get('load_average_1min') for e in experiments for d in runs[e]]
    loops = [d['machine'].get('reference_loop_s') for e in experiments for d in runs[e]]
    lines += ['', f'{machine["cpus"]} CPUs ({machine["cpu_model"] or "model unknown"}), Python '
              f'{machine["python"]}; 1-minute load average when each run began: '
              + ', '.join(f'{x:.2f}' for x in loads if x is not None) + '; the machine\'s '
              'speed then (`reference_loop_s`, less is faster): '
              + ', '.join(f'{x:.2f} s' for x in loops if x is not None) + '.',
              'Real-time scheduling of the runs: '
              + '; '.join(sorted({str(d.get('rt_scheduling')) for e in experiments
                                  for d in runs[e] if d.get('rt_scheduling')})) + '.']
    if soaks:
        lines += _soak_lines(soaks)
    return '\n'.join(lines) + '\n'


def write_doc(text: str, doc: Path = DOC) -> None:
    write_block(doc, BLOCK, text)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('runs', type=Path, nargs='+', help='ecat-arm perf --json files')
    ap.add_argument('--write-doc', action='store_true', help=f'rewrite the block in {DOC.name}')
    args = ap.parse_args(argv)
    try:
        text = block(load(args.runs))
        if args.write_doc:
            write_doc(text)
    except (OSError, ValueError, KeyError) as exc:  # json.JSONDecodeError is a ValueError
        print(f'perf_results: {exc}', file=sys.stderr)
        return 2
    if not args.write_doc:
        print(text, end='')
    return 0


if __name__ == '__main__':
    sys.exit(main())
