"""Rigid-body model of the arm (Pinocchio) for the impedance law: kinematics of the tool frame,
Jacobians and the joint-space dynamics of the paper's eq. (1),

    D(q) q'' + C(q, q') q' + g(q) = tau - tau_e,

on the same URDF the emulated hardware loads in PyBullet. ``link_mass_error`` scales each link's
mass and rotational inertia by its own factor (the centres of mass stay put) to emulate an
imperfect identification, so that D_hat, C_hat, g_hat of eq. (26) differ from the plant's D, C, g
(the Delta D, Delta C, Delta g of eq. 28).

Conventions: joint order is the URDF's actuated joint order (graph joint ``jointN`` is the N-th);
twists, Jacobians and accelerations are 6-vectors [linear; angular] in the LOCAL_WORLD_ALIGNED
frame (origin at the tool point, axes of the world), so ``X' = J(q) q'`` (eq. 18) gives the
world-frame velocity of the tool point and ``X'' = J q'' + J' q'`` (eq. 20).
"""
from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
FLANGE_LINK = 'lbr_iiwa_link_7'
TOOL_FRAME = 'tool'


def default_urdf() -> str:
    """The KUKA iiwa URDF shipped with pybullet_data (the hardware's default arm)."""
    import pybullet_data

    return os.path.join(pybullet_data.getDataPath(), 'kuka_iiwa', 'model.urdf')


@dataclass
class KinematicState:
    """Everything the impedance law needs at one (q, q'): tool pose, J, J'q', D, C q' + g.

    ``mass_matrix`` is D(q) (symmetric), ``nonlinear`` is C(q, q') q' + g(q).
    """

    position: np.ndarray
    rotation: np.ndarray
    jacobian: np.ndarray
    jacobian_dot_v: np.ndarray
    mass_matrix: np.ndarray
    nonlinear: np.ndarray


class ArmModel:
    """Pinocchio model of a serial arm with a tool frame ``tool_offset`` (m, flange frame) from
    the flange link ``flange``.

    ``link_mass_error`` (one e_i per moving link, in joint order; empty = exact) gives the model
    link i the mass (1 + e_i) m_i and rotational inertia (1 + e_i) I_i of the URDF's. A tool body
    of ``tool_mass`` (kg) with its centre of mass at ``tool_com`` (m, flange frame) and principal
    inertia ``tool_inertia`` (kg m^2, about the centre of mass, flange axes) is then added to the
    last link, as the hardware's tool behind the F/T sensor (its values are taken as given: the
    link errors do not scale it).
    """

    def __init__(self, urdf: str | None = None, tool_offset: Sequence[float] = (0.0, 0.0, 0.0),
                 link_mass_error: Sequence[float] = (), flange: str = FLANGE_LINK,
                 tool_mass: float = 0.0, tool_com: Sequence[float] = (0.0, 0.0, 0.0),
                 tool_inertia: Sequence[float] = (0.0, 0.0, 0.0)) -> None:
        path = urdf or default_urdf()
        if not os.path.isfile(path):
            raise ValueError(f'URDF not found: {path}')
        offset = np.asarray(tool_offset, dtype=float)
        if offset.shape != (3,) or not np.all(np.isfinite(offset)):
            raise ValueError(f'tool_offset must be 3 finite numbers, got {list(tool_offset)}')
        com = np.asarray(tool_com, dtype=float)
        inertia_diag = np.asarray(tool_inertia, dtype=float)
        if not (np.isfinite(tool_mass) and tool_mass >= 0.0) or com.shape != (3,) or \
                inertia_diag.shape != (3,) or np.any(inertia_diag < 0.0):
            raise ValueError('tool_mass must be >= 0, tool_com 3 numbers, tool_inertia 3 '
                             'numbers >= 0')
        model = pin.buildModelFromUrdf(path)
        if not model.existFrame(flange):
            raise ValueError(f'{path} has no link {flange!r} to attach the tool to')
        errors = np.asarray(link_mass_error, dtype=float) if len(link_mass_error) else \
            np.zeros(model.njoints - 1)
        if errors.shape != (model.njoints - 1,) or not np.all(np.isfinite(errors)) or \
                np.any(errors <= -1.0):
            raise ValueError(f'link_mass_error needs {model.njoints - 1} finite errors > -1 '
                             f'(one per link), got {list(link_mass_error)}')
        flange_id = model.getFrameId(flange)
        parent = model.frames[flange_id]
        for i, error in enumerate(errors.tolist(), start=1):
            inertia = model.inertias[i]
            model.inertias[i] = pin.Inertia(inertia.mass * (1.0 + error), inertia.lever,
                                            inertia.inertia * (1.0 + error))
        if tool_mass > 0.0:
            model.appendBodyToJoint(parent.parentJoint,
                                    pin.Inertia(tool_mass, com, np.diag(inertia_diag)),
                                    parent.placement)
        model.addFrame(pin.Frame(TOOL_FRAME, parent.parentJoint, flange_id,
                                 parent.placement * pin.SE3(np.eye(3), offset),
                                 pin.FrameType.OP_FRAME))
        self.urdf = path
        self.link_mass_error = tuple(errors.tolist())
        self.tool_offset = offset
        self.model = model
        self.data = model.createData()
        self.n = model.nv
        self.tool_id = model.getFrameId(TOOL_FRAME)
        self.joint_names = tuple(model.names[1:])
        self.lower = model.lowerPositionLimit.copy()
        self.upper = model.upperPositionLimit.copy()
        self._shape = (self.n,)
        if model.nq != model.nv:
            raise ValueError(f'{path}: only revolute/prismatic joints are supported')

    def _check(self, q: np.ndarray) -> np.ndarray:
        if type(q) is np.ndarray and q.dtype == np.float64 and q.shape == self._shape:
            return q  # the common case, checked cheaply
        q = np.asarray(q, dtype=float)
        if q.shape != (self.n,):
            raise ValueError(f'expected {self.n} joint values, got shape {q.shape}')
        return q

    # -- kinematics --------------------------------------------------------------------------
    def tool_pose(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Tool point position (m, world) and orientation matrix R (tool axes in world)."""
        q = self._check(q)
        pin.framesForwardKinematics(self.model, self.data, q)
        pose = self.data.oMf[self.tool_id]
        return pose.translation.copy(), pose.rotation.copy()

    def jacobian(self, q: np.ndarray) -> np.ndarray:
        """6 x n geometric Jacobian of the tool point, LOCAL_WORLD_ALIGNED (eq. 18)."""
        q = self._check(q)
        return pin.computeFrameJacobian(self.model, self.data, q, self.tool_id, LWA).copy()

    def jacobian_dot_v(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """J'(q, q') q': the tool's classical acceleration at q'' = 0 (the bias term of eq. 20)."""
        q, v = self._check(q), self._check(v)
        pin.forwardKinematics(self.model, self.data, q, v, np.zeros(self.n))
        return pin.getFrameClassicalAcceleration(self.model, self.data, self.tool_id,
                                                 LWA).vector.copy()

    # -- dynamics ----------------------------------------------------------------------------
    def inverse_dynamics(self, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
        """RNEA: D(q) a + C(q, v) v + g(q)."""
        return pin.rnea(self.model, self.data, self._check(q), self._check(v),
                        self._check(a)).copy()

    def gravity(self, q: np.ndarray) -> np.ndarray:
        """g(q)."""
        return pin.computeGeneralizedGravity(self.model, self.data, self._check(q)).copy()

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """D(q), symmetric (the C++ CRBA fills only the upper triangle; the Python binding
        mirrors it into the lower one)."""
        return pin.crba(self.model, self.data, self._check(q)).copy()

    def coriolis(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """The Coriolis/centrifugal matrix C(q, v) (Pinocchio's, with D' - 2C skew)."""
        return pin.computeCoriolisMatrix(self.model, self.data, self._check(q),
                                         self._check(v)).copy()

    def state(self, q: np.ndarray, v: np.ndarray) -> KinematicState:
        """Pose, J, J'q', D and C q' + g at (q, v) from one pass of Pinocchio's algorithms.

        Every array is the caller's own, so a kept state survives the next call."""
        q, v = self._check(q), self._check(v)
        model, data, tool = self.model, self.data, self.tool_id
        # Kinematics with q'' = 0, J, D (the binding fills both triangles), C q' + g.
        pin.computeAllTerms(model, data, q, v)
        # updateFramePlacement returns the placement by value; its 4x4 matrix is a fresh array.
        pose = pin.updateFramePlacement(model, data, tool).homogeneous
        return KinematicState(  # positional: cheaper than keywords, in field order
            pose[:3, 3],
            pose[:3, :3],
            pin.getFrameJacobian(model, data, tool, LWA),  # returned by value
            pin.getFrameClassicalAcceleration(model, data, tool, LWA).vector.copy(),
            data.M.copy(),
            data.nle.copy())

