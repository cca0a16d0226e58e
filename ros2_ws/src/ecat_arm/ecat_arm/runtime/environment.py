"""Environment defaults the project sets for its own processes.

Set before rclpy initialises: the Fast DDS rmw (the one installed from PyPI), discovery limited to
this machine (the emulated robot is not exposed on the network unless the user asks, by exporting
``ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET`` themselves), and ``AMENT_PREFIX_PATH`` including this
Python environment's prefix, where the pip-installed interface packages keep their files;
``ECAT_ARM_EXECUTOR``, the executor every node process spins on (``lean``: the project's
:class:`~ecat_arm.runtime.lean_executor.LeanExecutor`, or ``events``: rclpy's C++ EventsExecutor;
see
:func:`ecat_arm.runtime.node_runtime.make_executor`). A value the user exported wins; nothing is
overwritten.

``ECAT_ARM_PROGRESS_FILE`` is no default: the launcher sets it for one process of a run, which
then rewrites that file every PROGRESS_PERIOD with its simulated time
(:func:`ecat_arm.runtime.node_runtime.report_progress`).
"""
from __future__ import annotations

import os
import sys
from collections.abc import MutableMapping

DEFAULTS = {
    'RMW_IMPLEMENTATION': 'rmw_fastrtps_cpp',
    'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST',
    'ECAT_ARM_EXECUTOR': 'lean',
}

PROGRESS_FILE = 'ECAT_ARM_PROGRESS_FILE'
PROGRESS_PERIOD = 0.2  # s, wall clock


def apply_defaults(env: MutableMapping[str, str] | None = None) -> MutableMapping[str, str]:
    """Fill in the project's defaults in ``env`` (``os.environ`` by default) and return it."""
    env = os.environ if env is None else env
    for key, value in DEFAULTS.items():
        env.setdefault(key, value)
    prefixes = [p for p in env.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]
    if sys.prefix not in prefixes:
        env['AMENT_PREFIX_PATH'] = os.pathsep.join(prefixes + [sys.prefix])
    return env
