"""Writing a bench's outputs: report.md, the JSON documents, metrics.json and the figures."""
from __future__ import annotations

import json
import shutil
import tempfile
from pathlib import Path

from ecat_arm.analysis import report as bag_report
from ecat_arm.analysis.bench.documents import DOCUMENTS
from ecat_arm.analysis.bench.narrative import markdown
from ecat_arm.analysis.bench.results import BenchResult


def write_outputs(result: BenchResult, out: Path) -> list[str]:
    """``out``/report.md, the JSON files of the benches that ran, metrics.json (every run, the
    ``ecat-arm report`` form) and the figures; staged in a temporary directory and moved in
    only when everything rendered. Returns the file names written."""
    analysed = [r.result for r in result.runs if r.ok and r.result is not None]
    with tempfile.TemporaryDirectory(prefix='.bench.', dir=out) as tmp:
        staging = Path(tmp)
        figures = bag_report.figures(analysed, staging) if analysed else []
        for bench in result.benches:
            name, document = DOCUMENTS[bench]
            (staging / name).write_text(json.dumps(document(result), indent=2,
                                                   allow_nan=False) + '\n')
        (staging / 'metrics.json').write_text(json.dumps(
            bag_report.metrics_document(analysed), indent=2, allow_nan=False) + '\n')
        (staging / 'report.md').write_text(markdown(result, [Path(f).name for f in figures]))
        written = sorted(f.name for f in staging.iterdir())
        for f in staging.iterdir():
            target = out / f.name
            if target.exists():
                target.unlink()
            shutil.move(str(f), str(target))
    return written
