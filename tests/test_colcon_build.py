"""The ament_python packages build with colcon (from PyPI) and install their executables."""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import REPO

EXECUTABLES = ['ecat-arm', 'hardware', 'torque_servo', 'impedance', 'reference', 'recorder']


@pytest.mark.slow
def test_colcon_build_installs_lib_executables_and_share(tmp_path: Path) -> None:
    colcon = Path(sys.prefix) / 'bin' / 'colcon'
    if not colcon.exists():
        colcon = Path(shutil.which('colcon') or 'colcon')
    env = dict(os.environ, AMENT_PREFIX_PATH=sys.prefix)
    result = subprocess.run(
        [str(colcon), '--log-base', str(tmp_path / 'log'), 'build',
         '--base-paths', str(REPO / 'ros2_ws' / 'src'),
         '--build-base', str(tmp_path / 'build'), '--install-base', str(tmp_path / 'install')],
        cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stdout[-2000:] + result.stderr[-2000:]
    assert '2 packages finished' in result.stdout
    lib = tmp_path / 'install' / 'ecat_arm' / 'lib' / 'ecat_arm'
    for exe in EXECUTABLES:
        assert os.access(lib / exe, os.X_OK), exe
    share = tmp_path / 'install' / 'ecat_arm' / 'share' / 'ecat_arm'
    assert (share / 'launch' / 'ecat_arm.launch.py').is_file()
    assert (share / 'config' / 'hardware.yaml').is_file()
    assert (share / 'config' / 'experiments' / 'torque_step_rigid.yaml').is_file()
    index = tmp_path / 'install' / 'ecat_arm' / 'share' / 'ament_index' / 'resource_index'
    assert (index / 'packages' / 'ecat_arm').is_file()
    core_share = tmp_path / 'install' / 'ecat_arm_core' / 'share' / 'ecat_arm_core'
    assert (core_share / 'package.xml').is_file()
