"""Synthetic bags for the bag, report and replay tests, written with the project's writer."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import yaml
from rclpy.serialization import serialize_message

from ecat_arm.bag import Rosbag2McapWriter


def joint_state(t_ns: int, names: list[str], position=(), velocity=(), effort=()):
    from sensor_msgs.msg import JointState
    m = JointState()
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(int(t_ns), 1_000_000_000)
    m.header.frame_id = 'base'
    m.name = list(names)
    m.position = [float(v) for v in position]
    m.velocity = [float(v) for v in velocity]
    m.effort = [float(v) for v in effort]
    return m


def write_torque_bag(bag_dir: Path, t: np.ndarray, reference: np.ndarray, sensed: np.ndarray,
                     experiment: dict, parameters: dict | None = None,
                     joint: str = 'joint4') -> Path:
    """/desired_joint_torques = reference and /joint_states effort = sensed on ``joint`` (the
    other joints zero), stamped t; the experiment and parameters stored as the recorder does."""
    names = [f'joint{i}' for i in range(1, 8)]
    j = names.index(joint)
    with Rosbag2McapWriter(bag_dir) as w:
        ref = w.add_topic('/desired_joint_torques', 'sensor_msgs/msg/JointState')
        js = w.add_topic('/joint_states', 'sensor_msgs/msg/JointState')
        w.add_run_info(experiment=yaml.safe_dump(experiment),
                       run_parameters=yaml.safe_dump(parameters or {}), git_revision='test')
        for tk, rk, yk in zip(t, reference, sensed):
            ns = int(round(tk * 1e9))
            e_ref = np.zeros(7)
            e_ref[j] = rk
            e_y = np.zeros(7)
            e_y[j] = yk
            w.write(ref, serialize_message(joint_state(ns, names, effort=e_ref)), ns, ns)
            w.write(js, serialize_message(joint_state(ns, names, np.zeros(7), np.zeros(7), e_y)),
                    ns, ns)
    return bag_dir


def write_polishing_bag(bag_dir: Path, t: np.ndarray, fz: np.ndarray, x: np.ndarray,
                        x_ref: np.ndarray, experiment: dict,
                        parameters: dict | None = None) -> Path:
    """/ft_sensor/wrench force.z = fz, /impedance/pose x, /impedance/reference_pose x_r."""
    from geometry_msgs.msg import PoseStamped, WrenchStamped
    with Rosbag2McapWriter(bag_dir) as w:
        ft = w.add_topic('/ft_sensor/wrench', 'geometry_msgs/msg/WrenchStamped')
        pose = w.add_topic('/impedance/pose', 'geometry_msgs/msg/PoseStamped')
        ref = w.add_topic('/impedance/reference_pose', 'geometry_msgs/msg/PoseStamped')
        w.add_run_info(experiment=yaml.safe_dump(experiment),
                       run_parameters=yaml.safe_dump(parameters or {}))
        for tk, f, xk, xr in zip(t, fz, x, x_ref):
            ns = int(round(tk * 1e9))
            m = WrenchStamped()
            m.header.stamp.sec, m.header.stamp.nanosec = divmod(ns, 1_000_000_000)
            m.wrench.force.z = float(f)
            w.write(ft, serialize_message(m), ns, ns)
            for channel, value in ((pose, xk), (ref, xr)):
                p = PoseStamped()
                p.header.stamp = m.header.stamp
                p.pose.position.x = float(value)
                p.pose.position.z = 0.3
                p.pose.orientation.w = 1.0
                w.write(channel, serialize_message(p), ns, ns)
    return bag_dir
