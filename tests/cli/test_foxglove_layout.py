"""The shipped Foxglove layout is what scripts/foxglove_layout.py builds from foxglove-sdk's layout
types, and it shows the graph's topics: τ and τ_d per joint, F_z, the arm, parameters, drives."""
from __future__ import annotations

import json
import subprocess
import sys

from conftest import REPO
from ecat_arm.topics import GRAPH_TOPICS

LAYOUT = REPO / 'config' / 'foxglove' / 'ecat_arm.json'


def test_the_shipped_layout_is_current() -> None:
    out = subprocess.run([sys.executable, str(REPO / 'scripts' / 'foxglove_layout.py'),
                          '--check'], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stdout + out.stderr


def _panels(node):
    if isinstance(node, dict):
        if node.get('type') == 'panel':
            yield node
        for value in node.values():
            yield from _panels(value)
    elif isinstance(node, list):
        for value in node:
            yield from _panels(value)


def test_the_layout_plots_the_graph_topics() -> None:
    layout = json.loads(LAYOUT.read_text())
    panels = list(_panels(layout['content']))
    kinds = {p['panelType'] for p in panels}
    assert {'Plot', 'ThreeDee', 'Parameters', 'DiagnosticsSummary'} <= kinds
    paths = [s['value'] for p in panels if p['panelType'] == 'Plot'
             for s in p['config']['paths']]
    for i in range(7):
        assert f'/joint_states.effort[{i}]' in paths
        assert f'/desired_joint_torques.effort[{i}]' in paths
    assert '/ft_sensor/wrench.wrench.force.z' in paths
    assert all(path.split('.', 1)[0] in GRAPH_TOPICS for path in paths)
    urdf = [p for p in panels if p['panelType'] == 'ThreeDee'][0]['config']['layers']['robot']
    assert (urdf['sourceType'], urdf['topic']) == ('topic', '/robot_description')
