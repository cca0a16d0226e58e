"""Launch an ecat_arm experiment's graph on a full ROS 2 install.

    ros2 launch ecat_arm ecat_arm.launch.py experiment:=torque_step_rigid controller:=pd_adrc

The parameters resolve exactly as for ``ecat-arm run`` (ecat_arm.launcher.plan_run: defaults,
config/*.yaml, the experiment), so both ways of starting the graph run the same configuration;
the launch file only turns the plan into Node actions, one process per node.
"""
import tempfile

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from ecat_arm import graph
from ecat_arm.launcher import plan_run
from ecat_arm_core.config import dump_parameters


def _graph(context):
    experiment = LaunchConfiguration('experiment').perform(context)
    controller = LaunchConfiguration('controller').perform(context) or None
    plan = plan_run(experiment, controller=controller)
    params = tempfile.NamedTemporaryFile('w', prefix='ecat_arm_', suffix='.yaml', delete=False)
    params.write(dump_parameters(plan.params))
    params.close()
    return [Node(package='ecat_arm', executable=graph.KINDS[graph.kind_of(name)].executable,
                 name=name, output='screen',
                 parameters=[params.name, {'use_sim_time': name != 'hardware'}])
            for name in plan.nodes]


def generate_launch_description():
    return LaunchDescription([
        DeclareLaunchArgument('experiment', default_value='torque_step_rigid',
                              description='a name under config/experiments/ or a YAML file'),
        DeclareLaunchArgument('controller', default_value='',
                              description='pd_adrc, adrc, dlr, tdc or pid '
                                          '(default: the experiment)'),
        OpaqueFunction(function=_graph),
    ])
