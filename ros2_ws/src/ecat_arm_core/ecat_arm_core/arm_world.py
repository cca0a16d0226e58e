"""The arm and its world in PyBullet: link dynamics, the tool behind a 6-axis F/T sensor, and the
contact environment; coupled to the flexible-joint actuators of :mod:`ecat_arm_core.actuator`.

PyBullet integrates the rigid-link dynamics of the paper's eq. (1),
``D(q) q'' + C(q, q') q' + g(q) = tau + tau_e``, with ``tau`` the transmitted joint torques of
the actuators (TORQUE_CONTROL; PyBullet's joint motors, joint damping and link damping are all
off) and ``tau_e = J^T F`` the torques of the contact force on the tool.

Coupling. The joint springs are stiff against the light distal links (joint 7: Km = 3e3 Nm/rad on
~3e-3 kg m^2, ~160 Hz): a spring torque computed once per 1 ms link step is unstable
(0.3-0.6 rad off in 0.5 s). :meth:`ArmWorld.advance` therefore steps PyBullet at
``max_time_step`` (default 0.5 ms, 2 kHz) and, per link step, integrates the actuators over that
step at >= 10 kHz with the link moving as ``q + dq t``, applying the spring torque averaged over
the sub-steps. Measured against the same model at 20 kHz (PyBullet and actuators), 0.5 s after a
5 Nm step on every joint of the free iiwa under gravity: 1.2e-4 rad with the design friction,
1.2e-4 rad without (1 kHz: 0.06 and 0.56 rad; 4 kHz: 6e-5 rad for twice the cost).

Tool and F/T sensor. The tool is appended to the URDF behind a fixed joint at the flange:
``flange_offset`` along the flange's z axis sits the sensor origin (sensor frame = flange axes),
then a rod of ``tool_length`` ending in a wheel of ``wheel_radius`` whose rim touches the surface.
The wheel contact is a sphere of that radius with the Coulomb coefficient ``tool_friction`` (a
low value: the rolling wheel offers little resistance along the surface). The sensor reading is
the wrench the environment exerts on the tool, expressed at the sensor origin in the sensor
frame (ATI convention, tool weight biased out as after a tare): pressing a downward-pointing tool
on a surface reads ``fz < 0``, like the paper's ``f_zd = -20 N``.

Environments: ``free``; ``rigid`` (a fixture, contact stiffness 1e6 N/m) and ``elastic`` (a
foam-covered plate, 5e3 N/m) — a box whose top lies ``gap`` below the wheel rim at the initial
pose, with Bullet's compliant contact (``contactStiffness``/``contactDamping``: an implicit
spring-damper per contact point, so the static normal force is stiffness times penetration).
"""
from __future__ import annotations

import math
import os
import tempfile
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from ecat_arm_core.actuator import FlexibleJointActuator

#: Nominal contact stiffness (N/m) and damping (N s/m) of the environment types.
ENVIRONMENTS: dict[str, tuple[float, float] | None] = {
    'free': None,
    'rigid': (1.0e6, 2.0e3),
    'elastic': (5.0e3, 50.0),
}


def _import_pybullet():
    """PyBullet prints its build time from C when imported: keep the command line's output
    (one clear line on an error) free of it."""
    import ctypes
    import sys
    sys.stdout.flush()
    sys.stderr.flush()
    saved = os.dup(1), os.dup(2)
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        os.dup2(devnull, 2)
        import pybullet
        ctypes.CDLL(None).fflush(None)
    finally:
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        for fd in (*saved, devnull):
            os.close(fd)
    return pybullet


p = _import_pybullet()
_TORQUE_CONTROL = p.TORQUE_CONTROL

#: iiwa pose with the tool pointing straight down (q2 - q4 + q6 = -pi in the x-z plane); a
#: positive joint-4 torque presses the tool onto a surface under it.
DEFAULT_INITIAL_POSITIONS = (0.0, -0.6, 0.0, 1.2, 0.0, -1.3416, 0.0)
SENSOR_JOINT = 'ft_sensor_joint'
TOOL_LINK = 'ft_tool'
GRAVITY = 9.81


def default_urdf() -> str:
    """The KUKA LBR iiwa URDF shipped with pybullet_data (the default arm)."""
    import pybullet_data

    return os.path.join(pybullet_data.getDataPath(), 'kuka_iiwa', 'model.urdf')


@dataclass(frozen=True)
class ToolSpec:
    """The tool behind the F/T sensor (m, kg): sensor origin ``flange_offset`` along the flange z
    axis, wheel centre ``length`` further, wheel ``wheel_radius``, mass ``mass`` (centre of mass
    half-way along the rod), wheel Coulomb coefficient ``friction``."""

    flange_offset: float = 0.045
    length: float = 0.06
    wheel_radius: float = 0.03
    mass: float = 0.3
    friction: float = 0.05

    def validate(self) -> None:
        for name in ('flange_offset', 'length', 'wheel_radius', 'mass', 'friction'):
            value = getattr(self, name)
            if not math.isfinite(value) or value < 0.0:
                raise ValueError(f'tool {name} must be a finite value >= 0, got {value}')
        if self.wheel_radius <= 0.0 or self.mass <= 0.0:
            raise ValueError('tool wheel_radius and mass must be > 0')

    @property
    def tip_offset(self) -> float:
        """Distance (m) from the flange to the wheel rim along the flange z axis."""
        return self.flange_offset + self.length + self.wheel_radius


def tip_link(root: ET.Element) -> str:
    """Name of the URDF's end link (the one link that is no joint's parent, along the chain)."""
    parents = {j.find('parent').get('link') for j in root.iter('joint')}  # type: ignore[union-attr]
    children = [j.find('child').get('link') for j in root.iter('joint')]  # type: ignore[union-attr]
    tips = [c for c in children if c not in parents]
    if len(tips) != 1:
        raise ValueError(f'URDF must be a serial chain with one end link, found {tips}')
    return str(tips[0])


def urdf_with_tool(urdf: str, tool: ToolSpec) -> tuple[str, str]:
    """The URDF text of the arm with the F/T sensor joint and the tool appended to its end link,
    and the end link's name. Relative mesh paths are made absolute so the text loads anywhere."""
    if not os.path.isfile(urdf):
        raise ValueError(f'URDF not found: {urdf}')
    try:
        root = ET.parse(urdf).getroot()
    except ET.ParseError as error:
        raise ValueError(f'URDF {urdf} is not valid XML: {error}') from error
    base = os.path.dirname(os.path.abspath(urdf))
    for mesh in root.iter('mesh'):
        filename = mesh.get('filename', '')
        if filename and not filename.startswith('package://') and not os.path.isabs(filename):
            mesh.set('filename', os.path.join(base, filename))
    flange = tip_link(root)
    joint = ET.SubElement(root, 'joint', name=SENSOR_JOINT, type='fixed')
    ET.SubElement(joint, 'parent', link=flange)
    ET.SubElement(joint, 'child', link=TOOL_LINK)
    ET.SubElement(joint, 'origin', xyz=f'0 0 {tool.flange_offset!r}', rpy='0 0 0')
    link = ET.SubElement(root, 'link', name=TOOL_LINK)
    inertial = ET.SubElement(link, 'inertial')
    ET.SubElement(inertial, 'origin', xyz=f'0 0 {tool.length / 2.0!r}', rpy='0 0 0')
    ET.SubElement(inertial, 'mass', value=repr(tool.mass))
    # A solid cylinder of the wheel's radius and the rod's length about its centre of mass.
    r, h = tool.wheel_radius, max(tool.length, tool.wheel_radius)
    side = tool.mass * (3.0 * r * r + h * h) / 12.0
    ET.SubElement(inertial, 'inertia', ixx=repr(side), iyy=repr(side),
                  izz=repr(tool.mass * r * r / 2.0), ixy='0', ixz='0', iyz='0')
    collision = ET.SubElement(link, 'collision')
    ET.SubElement(collision, 'origin', xyz=f'0 0 {tool.length!r}', rpy='0 0 0')
    ET.SubElement(ET.SubElement(collision, 'geometry'), 'sphere', radius=repr(tool.wheel_radius))
    return ET.tostring(root, encoding='unicode'), flange


class ArmWorld:
    """A 7-DOF arm (any serial URDF; ``joints`` picks and orders its revolute joints, default all
    of them in URDF order) on a fixed base in its own PyBullet DIRECT client, with the tool and an
    environment (``free|rigid|elastic``). ``stiffness``/``damping`` 0 select the type's nominal
    contact values. ``gap`` (m) is the distance of the surface below the wheel rim at
    ``initial_positions``."""

    def __init__(self, urdf: str = '', joints: Sequence[str] = (), environment: str = 'free',
                 stiffness: float = 0.0, damping: float = 0.0, gap: float = 0.001,
                 initial_positions: Sequence[float] = DEFAULT_INITIAL_POSITIONS,
                 tool: ToolSpec = ToolSpec(), max_time_step: float = 5e-4,
                 surface_friction: float = 1.0) -> None:
        if environment not in ENVIRONMENTS:
            raise ValueError(f'environment must be one of {", ".join(ENVIRONMENTS)}, '
                             f'got {environment!r}')
        for name, value in (('stiffness', stiffness), ('damping', damping), ('gap', gap),
                            ('surface_friction', surface_friction)):
            if not math.isfinite(value) or value < 0.0:
                raise ValueError(f'environment {name} must be a finite value >= 0, got {value}')
        if not (math.isfinite(max_time_step) and 0.0 < max_time_step <= 0.01):
            raise ValueError(f'max_time_step must be in (0, 0.01] s, got {max_time_step}')
        tool.validate()
        self.tool = tool
        self._reach = tool.length + tool.wheel_radius  # sensor origin to the tool point
        self.environment = environment
        self.max_time_step = float(max_time_step)
        text, self.flange_link = urdf_with_tool(urdf or default_urdf(), tool)
        self._client = p.connect(p.DIRECT)
        try:
            self._load(text, joints)
            self.initial_positions = self._checked_positions(initial_positions)
            self.reset()
            self.surface_height = math.nan
            self.contact_stiffness = 0.0
            self.contact_damping = 0.0
            self._surface = -1
            nominal = ENVIRONMENTS[environment]
            if nominal is not None:
                self.contact_stiffness = stiffness or nominal[0]
                self.contact_damping = damping or nominal[1]
                self._add_surface(gap, surface_friction)
        except BaseException:
            p.disconnect(self._client)
            raise

    # -- construction -------------------------------------------------------------------------

    def _load(self, text: str, joints: Sequence[str]) -> None:
        c = self._client
        with tempfile.NamedTemporaryFile('w', suffix='.urdf', delete=False) as handle:
            handle.write(text)
        try:
            self._body = p.loadURDF(handle.name, useFixedBase=True,
                                    flags=p.URDF_USE_INERTIA_FROM_FILE, physicsClientId=c)
        except p.error as error:
            raise ValueError(f'PyBullet could not load the URDF: {error}') from error
        finally:
            os.unlink(handle.name)
        p.setGravity(0.0, 0.0, -GRAVITY, physicsClientId=c)
        # Without slop Bullet's compliant contact force is exactly stiffness * penetration
        # (the default slop of 1e-5 m shifts it: -28 % at 25 N on the 1e6 N/m fixture).
        p.setPhysicsEngineParameter(contactSlop=0.0, physicsClientId=c)
        revolute: dict[str, int] = {}
        self._tool_index = -1
        for index in range(p.getNumJoints(self._body, physicsClientId=c)):
            info = p.getJointInfo(self._body, index, physicsClientId=c)
            name = info[1].decode()
            if info[2] == p.JOINT_REVOLUTE:
                revolute[name] = index
            elif name == SENSOR_JOINT:
                self._tool_index = index
            p.changeDynamics(self._body, index, linearDamping=0.0, angularDamping=0.0,
                             jointDamping=0.0, physicsClientId=c)
        names = list(joints) if joints else list(revolute)
        unknown = [name for name in names if name not in revolute]
        if unknown:
            raise ValueError(f'URDF has no revolute joint {unknown[0]!r} '
                             f'(it has {", ".join(revolute)})')
        if len(set(names)) != len(names):
            raise ValueError(f'URDF joints must be distinct, got {names}')
        if len(revolute) != len(names):
            raise ValueError(f'every revolute URDF joint must be mapped, got {names} '
                             f'of {list(revolute)}')
        self.urdf_joints = tuple(names)
        self.n = len(names)
        self._indices = [revolute[name] for name in names]
        # Inverse dynamics takes the DOFs in URDF order; keep the map to ours.
        urdf_order = sorted(self._indices)
        self._dof_order = [urdf_order.index(i) for i in self._indices]
        # Release PyBullet's default velocity motors so joints are torque driven only.
        p.setJointMotorControlArray(self._body, self._indices, p.VELOCITY_CONTROL,
                                    forces=[0.0] * self.n, physicsClientId=c)
        p.changeDynamics(self._body, self._tool_index, lateralFriction=self.tool.friction,
                         physicsClientId=c)
        self._time_step = self.max_time_step
        p.setTimeStep(self._time_step, physicsClientId=c)
        self._joints_cache: tuple[list[float], list[float]] | None = None
        # The last advance interval and its (link step count, link step).
        self._advance_dt = math.nan
        self._advance_steps = (1, self._time_step)

    def _checked_positions(self, positions: Sequence[float]) -> np.ndarray:
        q = np.array(positions, dtype=float, ndmin=1)
        if q.shape != (self.n,) or not np.all(np.isfinite(q)):
            raise ValueError(f'initial_positions must be {self.n} finite values, got {positions}')
        return q

    def _add_surface(self, gap: float, friction: float) -> None:
        c = self._client
        tip = self.tool_position()
        half = (0.2, 0.2, 0.05)
        self.surface_height = float(tip[2] - gap)
        shape = p.createCollisionShape(p.GEOM_BOX, halfExtents=half, physicsClientId=c)
        self._surface = p.createMultiBody(
            baseMass=0.0, baseCollisionShapeIndex=shape,
            basePosition=[tip[0], tip[1], self.surface_height - half[2]], physicsClientId=c)
        p.changeDynamics(self._surface, -1, contactStiffness=self.contact_stiffness,
                         contactDamping=self.contact_damping, lateralFriction=friction,
                         physicsClientId=c)

    # -- state --------------------------------------------------------------------------------

    def reset(self, positions: Sequence[float] | None = None) -> None:
        """Put the links at ``positions`` (default ``initial_positions``) at rest."""
        q = self.initial_positions if positions is None else self._checked_positions(positions)
        for index, value in zip(self._indices, q.tolist()):
            p.resetJointState(self._body, index, value, 0.0, physicsClientId=self._client)
        self._joints_cache = None

    def joint_state_lists(self) -> tuple[list[float], list[float]]:
        """:meth:`joint_state` as plain lists (shared: do not modify them)."""
        # Cached until the next physics step or reset: a cycle reads the links once for its
        # sensors and once per link step, and the first of those reads is the same state.
        if self._joints_cache is None:
            states = p.getJointStates(self._body, self._indices, physicsClientId=self._client)
            self._joints_cache = ([s[0] for s in states], [s[1] for s in states])
        return self._joints_cache

    def joint_state(self) -> tuple[np.ndarray, np.ndarray]:
        """Link positions q (rad) and velocities q' (rad/s), shape (n,)."""
        q, dq = self.joint_state_lists()
        return np.array(q), np.array(dq)

    def advance(self, actuator: FlexibleJointActuator, tau_m: ArrayLike, dt: float,
                locked: ArrayLike | None = None) -> None:
        """Integrate actuators and links over ``dt`` under the motor torques ``tau_m``.

        ``ceil(dt / max_time_step)`` link steps; for each, the actuators advance with the link
        moving at its current velocity and the averaged spring torque drives the links.
        """
        if actuator.n != self.n:
            raise ValueError(f'actuator has {actuator.n} joints, the arm {self.n}')
        if dt != self._advance_dt:
            count = max(1, math.ceil(dt / self.max_time_step - 1e-9))
            self._advance_steps = (count, dt / count)
            self._advance_dt = dt
        count, h = self._advance_steps
        c = self._client
        body = self._body
        indices = self._indices
        if h != self._time_step:
            p.setTimeStep(h, physicsClientId=c)
            self._time_step = h
        torques = tau_m if type(tau_m) is list else np.asarray(tau_m, dtype=float).tolist()
        brakes = locked if locked is None or type(locked) is list \
            else np.asarray(locked, dtype=bool).tolist()
        advance = actuator.advance_lists
        set_torques = p.setJointMotorControlArray
        step = p.stepSimulation
        for _ in range(count):
            q, dq = self.joint_state_lists()
            tau = advance(torques, q, dq, h, brakes)
            set_torques(body, indices, _TORQUE_CONTROL, forces=tau, physicsClientId=c)
            step(physicsClientId=c)
            self._joints_cache = None

    # -- tool, contact, sensor ----------------------------------------------------------------

    def sensor_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """World position (3,) and rotation matrix (3, 3) of the F/T sensor frame."""
        state = p.getLinkState(self._body, self._tool_index, computeForwardKinematics=True,
                               physicsClientId=self._client)
        rotation = np.array(p.getMatrixFromQuaternion(state[5])).reshape(3, 3)
        return np.array(state[4]), rotation

    def tool_position(self) -> np.ndarray:
        """World position (3,) of the tool point: the wheel rim on the tool axis."""
        return self.tool_readings()[1]

    def tool_readings(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(:meth:`wrench`, :meth:`tool_position`, :meth:`contact_force`) from one query."""
        wrench, tip, force = self.tool_readings_lists()
        return np.array(wrench), np.array(tip), np.array(force)

    def tool_readings_lists(self) -> tuple[list[float], list[float], list[float]]:
        """:meth:`tool_readings` as plain lists (6, 3, 3).

        Plain-float arithmetic: it runs every bus cycle, and numpy on 3-vectors (np.cross in
        particular) costs several times more than the PyBullet queries.
        """
        c = self._client
        link = p.getLinkState(self._body, self._tool_index, computeForwardKinematics=True,
                              physicsClientId=c)
        ox, oy, oz = link[4]
        r = p.getMatrixFromQuaternion(link[5])  # row-major 3x3, columns are the sensor axes
        reach = self._reach
        tip = [ox + r[2] * reach, oy + r[5] * reach, oz + r[8] * reach]
        fx = fy = fz = mx = my = mz = 0.0
        if self._surface >= 0:
            for point in p.getContactPoints(self._body, self._surface, self._tool_index, -1,
                                            physicsClientId=c):
                # Force of the surface (B) on the tool (A): the normal on B points to A, the
                # friction directions are those of the friction on A (it opposes sliding).
                normal, n_dir = point[9], point[7]
                lat1, dir1, lat2, dir2 = point[10], point[11], point[12], point[13]
                gx = normal * n_dir[0] + lat1 * dir1[0] + lat2 * dir2[0]
                gy = normal * n_dir[1] + lat1 * dir1[1] + lat2 * dir2[1]
                gz = normal * n_dir[2] + lat1 * dir1[2] + lat2 * dir2[2]
                px, py, pz = point[5][0] - ox, point[5][1] - oy, point[5][2] - oz
                fx += gx
                fy += gy
                fz += gz
                mx += py * gz - pz * gy
                my += pz * gx - px * gz
                mz += px * gy - py * gx
        wrench = [r[0] * fx + r[3] * fy + r[6] * fz, r[1] * fx + r[4] * fy + r[7] * fz,
                  r[2] * fx + r[5] * fy + r[8] * fz, r[0] * mx + r[3] * my + r[6] * mz,
                  r[1] * mx + r[4] * my + r[7] * mz, r[2] * mx + r[5] * my + r[8] * mz]
        return wrench, tip, [-fx, -fy, -fz]

    def contact_force(self) -> np.ndarray:
        """Force (3,) the tool exerts on the environment, world frame (paper's F_e; pressing
        down reads a negative z)."""
        return self.tool_readings()[2]

    def wrench(self) -> np.ndarray:
        """F/T sensor reading (6,): force and moment of the environment on the tool about the
        sensor origin, in the sensor frame [fx, fy, fz, tx, ty, tz]."""
        return self.tool_readings()[0]

    def penetration(self) -> float:
        """Deepest penetration (m, >= 0) of the wheel into the surface."""
        if self._surface < 0:
            return 0.0
        points = p.getContactPoints(self._body, self._surface, self._tool_index, -1,
                                    physicsClientId=self._client)
        return max([0.0] + [-point[8] for point in points])

    def gravity_torques(self, q: ArrayLike | None = None) -> np.ndarray:
        """g(q) of eq. (1) (Nm, shape (n,)) by PyBullet's inverse dynamics; q defaults to now."""
        positions = np.zeros(self.n)
        positions[self._dof_order] = self.joint_state()[0] if q is None else np.asarray(q, float)
        zero = [0.0] * self.n
        torques = p.calculateInverseDynamics(self._body, positions.tolist(), zero, zero,
                                             physicsClientId=self._client)
        return np.asarray(torques)[self._dof_order]

    def close(self) -> None:
        """Disconnect the physics client (idempotent)."""
        if self._client >= 0:
            p.disconnect(self._client)
            self._client = -1
