"""The in-process runner gives bit-identical joint data to the lock-step graph (docs/design.md §2):
same plant, same controllers, same seed, same message bytes, no DDS."""
from __future__ import annotations

import pytest

from conftest import messages_by_stamp, run_experiment
from ecat_arm.bag.reader import BagReader

pytestmark = [pytest.mark.ros, pytest.mark.slow]
LOCKSTEP_TIMEOUT = 30.0  # s
JOINT_TOPICS = ['/joint_states', '/motor_states', '/hardware/true_friction', '/ft_sensor/wrench']


@pytest.mark.parametrize('experiment, duration, servos', [
    ('torque_step_elastic', '0.6', ['/joint4/motor_torque_command']),
    ('polishing', '0.4', ['/joint2/motor_torque_command', '/joint4/motor_torque_command',
                          '/joint6/motor_torque_command']),
    # Past the approach (2 s): z_r corrected by the estimate from the sensed joint torques.
    ('polishing_force_corrected', '2.3', ['/joint4/motor_torque_command']),
])
def test_inprocess_bag_equals_graph_bag(experiment, duration, servos, ros_env, tmp_path) -> None:
    common = [experiment, '--duration', duration, '--seed', '7']
    # Lock-step holds only while no node stalls longer than lockstep_timeout (wall clock): a
    # generous one keeps a loaded machine from losing a frame, which would change the data.
    run_experiment([*common, '--bag', 'bags/graph', '--set',
                    f'hardware.lockstep_timeout={LOCKSTEP_TIMEOUT}'], ros_env, tmp_path)
    run_experiment([*common, '--bag', 'bags/inprocess', '--inprocess'], ros_env, tmp_path)
    graph = BagReader(tmp_path / 'bags' / 'graph')
    inproc = BagReader(tmp_path / 'bags' / 'inprocess')
    assert graph.run_info().run_parameters['hardware']['ros__parameters'][
        'lockstep_timeout'] == LOCKSTEP_TIMEOUT
    cycles = round(float(duration) * 1000) + 1
    for topic in [*JOINT_TOPICS, *servos, '/desired_joint_torques']:
        a, b = messages_by_stamp(graph, topic), messages_by_stamp(inproc, topic)
        assert len(a) == len(b) == cycles, topic
        assert a == b, f'{topic}: first difference at cycle ' + str(
            next(i for i, (x, y) in enumerate(zip(a, b)) if x != y))
    # The arm really moved and the loops really acted (not a comparison of still streams).
    states = graph.series('/joint_states')
    assert abs(states['position'][-1] - states['position'][0]).max() > 1e-4
    commands = graph.series(servos[0])['effort'][:, 0]
    assert commands.max() - commands.min() > 1.0
