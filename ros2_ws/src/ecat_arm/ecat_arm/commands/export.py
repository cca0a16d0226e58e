"""``ecat-arm export BAG --format csv|parquet [--topics T ...] [--out DIR]``: a bag as tables.

One file per topic, named after it (``/joint_states`` → ``DIR/joint_states.csv``,
``/joint4/motor_torque_command`` → ``DIR/joint4/motor_torque_command.csv``), one row per
message: the time column ``t`` (s), ``log_time`` (s), then one column per field, as
:meth:`ecat_arm.bag.BagReader.table` names them (JointState: ``joint4.position``,
``joint4.velocity``, ``joint4.effort`` …). Without ``--topics`` every topic with messages is
written. CSV numbers keep every digit (a missing one is an empty cell); Parquet needs pyarrow.
Bad input (a bag that cannot be read, an unknown or empty topic, an output that is not a
directory) is one line and exit code 2.
"""
from __future__ import annotations

import argparse
import csv
import math
from pathlib import Path

import numpy as np

from ecat_arm.cli import UsageError

FORMATS = ('csv', 'parquet')


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument('bag', help='bag directory or .mcap file')
    p.add_argument('--format', choices=FORMATS, default='csv', help='file format (default csv)')
    p.add_argument('--topics', nargs='+', metavar='T', help='export only these topics')
    p.add_argument('--out', type=Path, help='output directory (default reports/<run>/<format>)')


def topic_path(out: Path, topic: str, suffix: str) -> Path:
    """Where a topic's file goes: its name's parts as directories below ``out``."""
    return out.joinpath(*topic.strip('/').split('/')).with_suffix('.' + suffix)


def write_csv(path: Path, columns: dict[str, np.ndarray]) -> None:
    names = list(columns)
    cells = [[_cell(v) for v in columns[n].tolist()] for n in names]
    with path.open('w', newline='') as f:
        out = csv.writer(f)
        out.writerow(names)
        out.writerows(zip(*cells))


def _cell(value: object) -> object:
    if isinstance(value, float):
        return '' if math.isnan(value) else repr(value)  # repr: the shortest exact form
    return value


def write_parquet(path: Path, columns: dict[str, np.ndarray]) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq
    table = pa.table({n: pa.array(v.tolist() if v.dtype == object else v)
                      for n, v in columns.items()})
    pq.write_table(table, path)


def run(args: argparse.Namespace) -> int:
    if args.format == 'parquet':
        try:
            import pyarrow.parquet  # noqa: F401
        except ModuleNotFoundError:
            raise UsageError('--format parquet needs the pyarrow package, which is not '
                             'installed (pip install pyarrow); --format csv needs nothing'
                             ) from None
    from ecat_arm.bag import BagReader
    try:
        reader = BagReader(args.bag)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    topics = reader.topics
    if args.topics:
        missing = [t for t in args.topics if t not in topics]
        if missing:
            raise UsageError(f'{args.bag}: no topic {", ".join(missing)} in the bag '
                             f'(topics: {", ".join(topics)})')
        empty = [t for t in args.topics if not topics[t].count]
        if empty:
            raise UsageError(f'{args.bag}: no messages on {", ".join(empty)}')
        selected = list(args.topics)
    else:
        selected = [t for t, info in topics.items() if info.count]
    out = args.out if args.out is not None else Path('reports') / reader.name / args.format
    if out.exists() and not out.is_dir():
        raise UsageError(f'--out {out}: exists and is not a directory')
    write = write_csv if args.format == 'csv' else write_parquet
    for topic in selected:
        try:
            columns = reader.table(topic)
        except ValueError as exc:
            raise UsageError(str(exc)) from None
        path = topic_path(out, topic, args.format)
        path.parent.mkdir(parents=True, exist_ok=True)
        write(path, columns)
        print(f'{path}: {len(next(iter(columns.values())))} rows, {len(columns)} columns')
    return 0
