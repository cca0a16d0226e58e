"""A generated block of a document: the text between ``<!-- NAME:begin -->`` and
``<!-- NAME:end -->``, rewritten by the scripts that render it from recorded data
(controller_results.py, perf_results.py)."""
from __future__ import annotations

import re
from pathlib import Path


def write_block(doc: Path, name: str, text: str) -> None:
    """Replace the block ``name`` of ``doc`` with ``text`` (ValueError if it has none)."""
    begin, end = f'<!-- {name}:begin -->', f'<!-- {name}:end -->'
    old = doc.read_text()
    pattern = re.compile(re.escape(begin) + r'.*?' + re.escape(end), re.S)
    if not pattern.search(old):
        raise ValueError(f'{doc.name} has no {begin} … {end} block')
    doc.write_text(pattern.sub(lambda _: f'{begin}\n{text}{end}', old, count=1))
