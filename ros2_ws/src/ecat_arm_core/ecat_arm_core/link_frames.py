"""The pose of every URDF link relative to its parent link, for a joint configuration q.

What ``robot_state_publisher`` computes for ``/tf``: for every joint of the URDF (fixed ones
too) the transform from its parent link's frame to its child link's frame,

    T_parent_child(q) = (oM_parent(q))^-1 · oM_child(q),

with oM the link placements in the model's root frame from Pinocchio's forward kinematics
(``framesForwardKinematics``). A viewer given these and the URDF draws the arm in its pose.
The root link is placed in ``world`` by the identity: the hardware's arm stands at the world
origin (docs/design.md §3), the frame of the impedance node's poses.
"""
from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass

import pinocchio as pin

WORLD = 'world'


@dataclass(frozen=True)
class LinkTransform:
    """``child`` in ``parent``: translation (m) and rotation as a unit quaternion x, y, z, w."""

    parent: str
    child: str
    translation: tuple[float, float, float]
    rotation: tuple[float, float, float, float]


class LinkFrames:
    """Forward kinematics of a URDF's links. ``joints`` are the URDF joints that q's entries
    drive, in q's order (empty: the revolute joints in URDF order, as the hardware maps them)."""

    def __init__(self, urdf: str, joints: Sequence[str] = ()) -> None:
        try:
            root = ET.fromstring(urdf)
        except ET.ParseError as error:
            raise ValueError(f'robot description is not valid XML: {error}') from error
        self._edges: list[tuple[str, str]] = []
        revolute: list[str] = []
        for joint in root.iter('joint'):
            parent, child = joint.find('parent'), joint.find('child')
            if parent is None or child is None:
                raise ValueError(f'URDF joint {joint.get("name")!r} lacks a parent or child')
            self._edges.append((str(parent.get('link')), str(child.get('link'))))
            if joint.get('type') in ('revolute', 'continuous'):  # as PyBullet counts them
                revolute.append(str(joint.get('name')))
        children = {child for _, child in self._edges}
        roots = [str(link.get('name')) for link in root.iter('link')
                 if link.get('name') not in children]
        if len(roots) != 1:
            raise ValueError(f'URDF must have one root link, found {roots}')
        self.root_link = roots[0]
        self.model = pin.buildModelFromXML(urdf)
        self.data = self.model.createData()
        names = list(joints) or revolute
        self._q_index: list[tuple[int, int]] = []
        for name in names:
            if not self.model.existJointName(name):
                raise ValueError(f'URDF has no movable joint {name!r}')
            joint_model = self.model.joints[self.model.getJointId(name)]
            if joint_model.nv != 1:
                raise ValueError(f'URDF joint {name!r} is not a 1-DOF joint')
            # A continuous joint's configuration is (cos q, sin q) in Pinocchio.
            self._q_index.append((joint_model.idx_q, joint_model.nq))
        self.n = len(names)
        self._frame = {link: self.model.getFrameId(link, pin.BODY)
                       for edge in self._edges for link in edge}
        self._q = pin.neutral(self.model)

    def transforms(self, q: Sequence[float]) -> list[LinkTransform]:
        """``world`` → root link, then parent → child of every URDF joint, at q (rad)."""
        if len(q) != self.n:
            raise ValueError(f'expected {self.n} joint positions, got {len(q)}')
        for (index, nq), angle in zip(self._q_index, q):
            if nq == 1:
                self._q[index] = angle
            else:
                self._q[index:index + 2] = (math.cos(angle), math.sin(angle))
        pin.framesForwardKinematics(self.model, self.data, self._q)
        placements = self.data.oMf
        out = [LinkTransform(WORLD, self.root_link, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0))]
        for parent, child in self._edges:
            relative = placements[self._frame[parent]].actInv(placements[self._frame[child]])
            xyzquat = pin.SE3ToXYZQUAT(relative)
            out.append(LinkTransform(parent, child, tuple(xyzquat[:3].tolist()),
                                     tuple(xyzquat[3:].tolist())))
        return out
