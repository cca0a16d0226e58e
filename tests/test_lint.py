"""Lint and type checks run as tests (as demo_nodes_py's test_flake8 / test_mypy do)."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from conftest import REPO

BIN = Path(sys.prefix) / 'bin'


def test_ruff_is_clean() -> None:
    result = subprocess.run([str(BIN / 'ruff'), 'check', 'ros2_ws/src', 'tests'], cwd=REPO,
                            capture_output=True, text=True)
    assert result.returncode == 0, result.stdout[-4000:]


def test_mypy_is_clean() -> None:
    result = subprocess.run([str(BIN / 'mypy')], cwd=REPO, capture_output=True, text=True,
                            timeout=600)
    assert result.returncode == 0, result.stdout[-4000:]


def test_core_imports_no_rclpy() -> None:
    """The pure core must run without ROS: importing every module loads no rclpy."""
    core = REPO / 'ros2_ws' / 'src' / 'ecat_arm_core' / 'ecat_arm_core'
    modules = sorted('ecat_arm_core.' + '.'.join(p.relative_to(core).with_suffix('').parts)
                     for p in core.rglob('*.py') if p.name != '__init__.py')
    code = ('import sys\n' + ''.join(f'import {m}\n' for m in modules)
            + 'bad = [m for m in sys.modules\n'
            + '       if m.split(".")[0] in ("rclpy", "rosidl_runtime_py")]\n'
            + 'assert not bad, bad\n')
    result = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr[-2000:]
