"""The graph's topics: names, message types and QoS, in one place (docs/design.md §2).

Every node, the recorder, the in-process runner and the report take topic names from here, so a
topic is renamed or retyped once. Types are rosbag2's ``pkg/msg/Type`` strings; the classes are
imported by whoever creates a publisher or subscription.
"""
from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from ecat_arm_core.parameters import joint_names

CLOCK = '/clock'
JOINT_STATES = '/joint_states'             # q, q', sensed joint torque
MOTOR_STATES = '/motor_states'             # motor position, motor velocity, torque actual
WRENCH = '/ft_sensor/wrench'
TRUE_FRICTION = '/hardware/true_friction'  # ground truth: friction per joint, contact force
DIAGNOSTICS = '/diagnostics'
DESIRED_TORQUES = '/desired_joint_torques'  # tau_d (effort) and v_ff (velocity)
POSE = '/impedance/pose'
REFERENCE_POSE = '/impedance/reference_pose'
RECORDER_PROGRESS = '/recorder/progress'   # rosgraph_msgs/Clock: how far the bag is written
PARAMETER_EVENTS = '/parameter_events'
ROSOUT = '/rosout'


def motor_torque_command(joint: str) -> str:
    """The command topic of one joint's servo: ``/joint4/motor_torque_command``."""
    return f'/{joint}/motor_torque_command'


JOINT_STATE = 'sensor_msgs/msg/JointState'

#: What the hardware publishes every cycle, in publishing order (/clock first: the time source
#: of every other node must see t_k before anything stamped t_k).
HARDWARE_STATE_TOPICS: dict[str, str] = {
    CLOCK: 'rosgraph_msgs/msg/Clock',
    JOINT_STATES: JOINT_STATE,
    MOTOR_STATES: JOINT_STATE,
    WRENCH: 'geometry_msgs/msg/WrenchStamped',
    TRUE_FRICTION: JOINT_STATE,
}
HARDWARE_TOPICS: dict[str, str] = {**HARDWARE_STATE_TOPICS,
                                   DIAGNOSTICS: 'diagnostic_msgs/msg/DiagnosticArray'}
SERVO_TOPICS: dict[str, str] = {motor_torque_command(j): JOINT_STATE for j in joint_names()}
REFERENCE_TOPICS: dict[str, str] = {DESIRED_TORQUES: JOINT_STATE}
IMPEDANCE_TOPICS: dict[str, str] = {DESIRED_TORQUES: JOINT_STATE,
                                    POSE: 'geometry_msgs/msg/PoseStamped',
                                    REFERENCE_POSE: 'geometry_msgs/msg/PoseStamped'}
#: What the middleware adds in a ROS graph (absent from an in-process run's bag).
MIDDLEWARE_TOPICS: dict[str, str] = {PARAMETER_EVENTS: 'rcl_interfaces/msg/ParameterEvent',
                                     ROSOUT: 'rcl_interfaces/msg/Log'}
#: Every topic the recorder knows the type of, in the order it lists them.
GRAPH_TOPICS: dict[str, str] = {**HARDWARE_STATE_TOPICS, **SERVO_TOPICS, **IMPEDANCE_TOPICS,
                                DIAGNOSTICS: HARDWARE_TOPICS[DIAGNOSTICS], **MIDDLEWARE_TOPICS}

# Lossless in lock-step: reliable, and a second of cycles deep, so that a reader in another
# process (the recorder) that falls behind for a while still gets every sample re-sent.
STATE_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                       reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.VOLATILE)

#: ros2_control's topic-based hardware interfaces: a command topic is reliable, depth 1.
JOINT_COMMANDS_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                                reliability=ReliabilityPolicy.RELIABLE,
                                durability=DurabilityPolicy.VOLATILE)


def published_topics(nodes: list[str], servo_joints: list[str]) -> dict[str, str]:
    """The data topics a graph of these nodes publishes (no middleware topics): what an
    in-process run records."""
    topics = dict(HARDWARE_TOPICS) if 'hardware' in nodes else {}
    topics.update({motor_torque_command(j): JOINT_STATE for j in servo_joints})
    if 'reference' in nodes:
        topics.update(REFERENCE_TOPICS)
    if 'impedance' in nodes:
        topics.update(IMPEDANCE_TOPICS)
    return topics
