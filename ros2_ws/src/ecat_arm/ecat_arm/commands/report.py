"""``ecat-arm report BAG... [--out DIR]``: metrics, comparison tables and figures from bags.

Writes ``DIR/report.md``, ``DIR/metrics.json`` (docs/design.md §9) and PNG figures; several
bags give one comparison table per metric and overlaid plots (see :mod:`ecat_arm.analysis.report`
for what is read from each bag). A bad bag (missing, not MCAP, nothing readable, without the topics
or experiment the report needs) is one line and exit code 2, and nothing is written.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ecat_arm.cli import UsageError


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument('bags', nargs='+', metavar='BAG', help='bag directories or .mcap files')
    p.add_argument('--out', type=Path, default=None,
                   help='output directory (default reports/<run> for one bag, '
                        'reports/comparison for several)')


class _ProgressBar:
    """A one-line bar on stderr while bags are read (only on a terminal)."""

    def __call__(self, name: str, done: int, total: int) -> None:
        filled = int(30 * done / total) if total else 30
        sys.stderr.write(f'\rreading {name} [{"#" * filled}{"." * (30 - filled)}] '
                         f'{100 * done // max(total, 1):3d}%')
        if done >= total:
            sys.stderr.write('\n')
        sys.stderr.flush()


def run(args: argparse.Namespace) -> int:
    from ecat_arm.analysis.report import write_report

    out = args.out
    if out is None:
        out = Path('reports') / (Path(args.bags[0]).name if len(args.bags) == 1
                                 else 'comparison')
    progress = _ProgressBar() if sys.stderr.isatty() else None
    try:
        runs = write_report(args.bags, out, progress)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    for r in runs:
        if not r.complete:
            print(f'ecat-arm report: warning: {r.bag} was cut short (no summary); read up to '
                  'its last complete chunk', file=sys.stderr)
    print(f'{out / "report.md"}')
    return 0
