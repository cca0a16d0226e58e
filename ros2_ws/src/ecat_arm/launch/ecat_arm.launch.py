"""Launch an ecat_arm experiment's graph on a full ROS 2 install.

    ros2 launch ecat_arm ecat_arm.launch.py experiment:=torque_step_rigid controller:=pd_adrc

The parameters resolve exactly as for ``ecat-arm run`` (ecat_arm.runtime.launcher.plan_run:
defaults, config/*.yaml, the experiment), and the nodes start as ``ecat-arm run --processes``
starts them (ecat_arm.runtime.launcher.startup_plan: the order, use_sim_time, the hardware's
start-up settle); the launch file only turns that plan into Node actions.
"""
import tempfile

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from ecat_arm.runtime.launcher import parameter_file, plan_run, startup_plan


def _graph(context):
    experiment = LaunchConfiguration('experiment').perform(context)
    controller = LaunchConfiguration('controller').perform(context) or None
    starts = startup_plan(plan_run(experiment, controller=controller))
    params = tempfile.NamedTemporaryFile('w', prefix='ecat_arm_', suffix='.yaml', delete=False)
    params.write(parameter_file(starts))
    params.close()
    return [Node(package='ecat_arm', executable=start.kind.executable, name=start.name,
                 output='screen', parameters=[params.name])
            for start in starts]


def generate_launch_description():
    return LaunchDescription([
        DeclareLaunchArgument('experiment', default_value='torque_step_rigid',
                              description='a name under config/experiments/ or a YAML file'),
        DeclareLaunchArgument('controller', default_value='',
                              description='pd_adrc, adrc, dlr, tdc or pid '
                                          '(default: the experiment)'),
        OpaqueFunction(function=_graph),
    ])
