"""Write (or check) the shipped Foxglove layout, config/foxglove/ecat_arm.json.

Built with foxglove-sdk's layout types (``foxglove.layouts``), so the file is what the SDK says
a layout is:

- a tab of seven plots: joint i's sensed torque tau (``/joint_states`` effort) against tau_d
  (``/desired_joint_torques`` effort, the impedance node's seven) and the servo's motor torque
  command;
- a tab for the torque-step experiments: joint 4's tau against the reference node's tau_d (it
  publishes one joint);
- F_z of the F/T sensor with the true contact force (f_zd is the impedance parameter
  ``force.fz_desired``, shown in the parameters panel);
- the 3D panel: the URDF from ``/robot_description``, posed by the links' transforms;
- the parameters panel and the diagnostics summary.

    python scripts/foxglove_layout.py          # write it
    python scripts/foxglove_layout.py --check  # exit 1 when the file differs
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import foxglove.layouts as fl

LAYOUT = Path(__file__).resolve().parent.parent / 'config' / 'foxglove' / 'ecat_arm.json'
JOINTS = 7
# /hardware/true_friction effort: one motor friction per joint, then contact force x, y, z.
CONTACT_FORCE_Z = JOINTS + 2


def _plot(title: str, series: list[tuple[str, str]]) -> fl.PlotPanel:
    return fl.PlotPanel(title=title, config=fl.PlotConfig(
        paths=[fl.PlotSeries(value=path, label=label, timestamp_method='headerStamp')
               for path, label in series]))


def layout() -> fl.Layout:
    torques = fl.StackContainer(title='torques', panels=[
        fl.StackItem(size=1.0, panel=_plot(f'joint{i} torque (N m)', [
            (f'/joint_states.effort[{i - 1}]', 'tau (sensed)'),
            (f'/desired_joint_torques.effort[{i - 1}]', 'tau_d (impedance)'),
            (f'/joint{i}/motor_torque_command.effort[0]', 'motor torque command'),
        ])) for i in range(1, JOINTS + 1)])
    step = _plot('joint4 torque step (N m)', [
        ('/joint_states.effort[3]', 'tau (sensed)'),
        ('/desired_joint_torques.effort[0]', 'tau_d (reference)'),
        ('/joint4/motor_torque_command.effort[0]', 'motor torque command'),
    ])
    force = _plot('contact force F_z (N); f_zd: impedance force.fz_desired', [
        ('/ft_sensor/wrench.wrench.force.z', 'F_z (F/T sensor)'),
        (f'/hardware/true_friction.effort[{CONTACT_FORCE_Z}]', 'F_z (true contact)'),
    ])
    arm = fl.ThreeDeePanel(title='arm', config=fl.ThreeDeeConfig(
        follow_tf='world',
        layers={
            'grid': fl.BaseRendererGridLayerSettings(layer_id='foxglove.Grid'),
            'robot': fl.BaseRendererUrdfLayerSettings(
                layer_id='foxglove.Urdf', label='arm', source_type='topic',
                topic='/robot_description', control_mode='transforms'),
        }))
    return fl.Layout(content=fl.SplitContainer(direction='row', items=[
        fl.SplitItem(proportion=3, content=fl.TabContainer(tabs=[
            fl.TabItem(title='torques', content=torques),
            fl.TabItem(title='torque step', content=step),
            fl.TabItem(title='contact force', content=force),
        ])),
        fl.SplitItem(proportion=2, content=fl.SplitContainer(direction='column', items=[
            fl.SplitItem(proportion=2, content=arm),
            fl.SplitItem(proportion=1, content=fl.ParametersPanel(title='parameters')),
            fl.SplitItem(proportion=1, content=fl.DiagnosticsSummaryPanel(
                title='drives', config=fl.DiagnosticsSummaryConfig(
                    topic_to_render='/diagnostics'))),
        ])),
    ]))


def text() -> str:
    return json.dumps(json.loads(layout().to_json()), indent=2, sort_keys=True) + '\n'


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--check', action='store_true', help='exit 1 when the file differs')
    args = parser.parse_args(argv)
    wanted = text()
    if args.check:
        if not LAYOUT.is_file() or LAYOUT.read_text() != wanted:
            print(f'{LAYOUT.name} is out of date: run scripts/foxglove_layout.py')
            return 1
        return 0
    LAYOUT.parent.mkdir(parents=True, exist_ok=True)
    LAYOUT.write_text(wanted)
    return 0


if __name__ == '__main__':
    sys.exit(main())
