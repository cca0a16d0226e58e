"""docs/design.md against the code: its generated tables are what scripts/design_tables.py makes
of the code now, its section numbering is the one the code cites, and every ``design.md §N``
reference in the repository names a section that exists."""
from __future__ import annotations

import importlib.util
import json
import re
import subprocess
import sys
from pathlib import Path
from types import ModuleType

import pytest

from conftest import REPO

DOC = REPO / 'docs' / 'design.md'
SECTIONS = {
    1: 'Who uses it and how',
    2: 'The graph',
    3: 'The emulated hardware',
    4: 'Controllers',
    5: 'Impedance node',
    6: 'Experiments',
    7: 'Bags',
    8: 'Runtimes',
    9: 'Command line and file contracts',
    10: 'Live view and external controllers',
    11: 'The EtherCAT wire',
}


def _tables() -> ModuleType:
    spec = importlib.util.spec_from_file_location('design_tables',
                                                  REPO / 'scripts' / 'design_tables.py')
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


TABLES = _tables()


@pytest.fixture(scope='module')
def generated() -> dict[str, str | None]:
    """Every block as the script makes it, in a fresh interpreter: a test that registers a toy
    controller in this process must not change the tables."""
    result = subprocess.run([sys.executable, str(REPO / 'scripts' / 'design_tables.py'),
                             '--json'], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr[-3000:]
    return json.loads(result.stdout)


@pytest.mark.parametrize('name', list(TABLES.BLOCKS))
def test_generated_block_matches_the_code(name: str, generated: dict[str, str | None]) -> None:
    text = generated[name]
    if text is None:
        pytest.skip(f'{name}: its source module is not installed')
    assert TABLES.marked(name, text) in DOC.read_text(), (
        f'docs/design.md block {name} is out of date: run python scripts/design_tables.py --write')


def test_write_leaves_an_up_to_date_document_unchanged(generated: dict[str, str | None]) -> None:
    document = DOC.read_text()
    available = {name: text for name, text in generated.items() if text is not None}
    assert TABLES.updated(document, available) == document


def test_actuator_table_has_every_joint() -> None:
    from ecat_arm_core.actuator import ACTUATORS
    labels = [joints for joints, _ in TABLES._joint_groups()]
    assert [j for group in labels for j in group] == list(ACTUATORS)


def test_sections_keep_the_numbering_the_code_cites() -> None:
    headings = re.findall(r'^## (\d+)\. (.+)$', DOC.read_text(), flags=re.MULTILINE)
    assert {int(n): title for n, title in headings} == SECTIONS
    assert [int(n) for n, _ in headings] == sorted(SECTIONS)


def test_the_io_delay_is_stated() -> None:
    text = DOC.read_text()
    assert re.search(r'^#### I/O delay$', text, flags=re.MULTILINE)
    assert 'hardware.io_delay_cycles' in text


def _cited_sections(path: Path) -> list[int]:
    text = path.read_text(errors='replace')
    return [int(n) for n in re.findall(r'design\.md\s*§\s*(\d+)', text)]


def test_references_name_existing_sections() -> None:
    paths = [*REPO.joinpath('ros2_ws', 'src').rglob('*.py'),
             *REPO.joinpath('config').rglob('*.yaml'), *REPO.joinpath('docs').glob('*.md'),
             REPO / 'README.md']
    bad = {str(p.relative_to(REPO)): n for p in paths for n in _cited_sections(p)
           if n not in SECTIONS}
    assert not bad, f'references to sections docs/design.md does not have: {bad}'


def test_the_document_refers_to_nothing_outside_the_repository() -> None:
    text = DOC.read_text()
    # Every document it names by its upper-case file name (README.md ...) is in the repository.
    tracked = {Path(f).name for f in subprocess.run(
        ['git', 'ls-files'], cwd=REPO, capture_output=True, text=True, check=True).stdout.split()}
    named = set(re.findall(r'\b[A-Z][A-Z_]*\.md\b', text))
    assert named <= tracked, named - tracked
    links = re.findall(r'\]\(([^)#]+)', text)
    missing = [link for link in links if not link.startswith('http')
               and not (DOC.parent / link).exists()]
    assert not missing, missing
