"""The live view's link transforms (ecat_arm_core.link_frames): composed from the world along
the URDF's joints they put the F/T sensor where PyBullet's plant has it, for any posture."""
from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from ecat_arm_core.arm_world import SENSOR_JOINT, TOOL_LINK, ArmWorld
from ecat_arm_core.hardware import robot_description
from ecat_arm_core.link_frames import WORLD, LinkFrames


def _chain_pose(transforms, link: str) -> pin.SE3:
    """World pose of ``link``, composed from the parent → child transforms."""
    by_child = {t.child: t for t in transforms}
    pose = pin.SE3.Identity()
    while link != WORLD:
        t = by_child[link]
        x, y, z, w = t.rotation
        pose = pin.SE3(pin.Quaternion(w, x, y, z).matrix(), np.array(t.translation)) * pose
        link = t.parent
    return pose


@pytest.fixture(scope='module')
def world():
    arm = ArmWorld()
    yield arm
    arm.close()


def test_transforms_put_the_sensor_where_the_plant_has_it(world) -> None:
    urdf, joints = robot_description({'tool.flange_offset': 0.05, 'cycle_time': 0.001})
    assert f'name="{SENSOR_JOINT}"' in urdf and joints == ()
    frames = LinkFrames(urdf, joints)
    rng = np.random.default_rng(7)
    for _ in range(5):
        q = rng.uniform(-1.0, 1.0, size=7)
        world.reset(q.tolist())
        position, rotation = world.sensor_pose()
        transforms = frames.transforms(q.tolist())
        assert transforms[0].parent == WORLD and transforms[0].child == frames.root_link
        assert len({t.child for t in transforms}) == len(transforms)  # one parent per link
        pose = _chain_pose(transforms, TOOL_LINK)
        # The plant's tool is 0.045 m behind the flange; this description's 0.05 m.
        offset = rotation[:, 2] * (0.05 - 0.045)
        np.testing.assert_allclose(pose.translation, position + offset, atol=1e-6)
        np.testing.assert_allclose(pose.rotation, rotation, atol=1e-6)
        for t in transforms:
            assert abs(np.linalg.norm(t.rotation) - 1.0) < 1e-12


def test_bad_descriptions_are_refused() -> None:
    urdf, _ = robot_description({})
    with pytest.raises(ValueError, match='no movable joint'):
        LinkFrames(urdf, ['not_a_joint'] * 7)
    with pytest.raises(ValueError, match='not valid XML'):
        LinkFrames('<robot', ())
    with pytest.raises(ValueError, match='expected 7 joint positions'):
        LinkFrames(urdf).transforms([0.0] * 6)
