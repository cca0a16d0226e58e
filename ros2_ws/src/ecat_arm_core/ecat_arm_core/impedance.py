"""Torque-based Cartesian impedance control (paper §4, eqs. 18-31), pure Python.

Control law (eqs. 25-26), restricted to the task axes S and the active joints A:

    tau_d[A] = J_S^T (K (X_r - X) + B (X_r' - X')) + tau_dyn + tau_ns,      tau_d[braked] = 0
    tau_dyn  = D_hat[A,A] q_ff'' + (C_hat q' + g_hat)[A]                      (eq. 26)

- J_S = rows S, columns A of the tool Jacobian (LOCAL_WORLD_ALIGNED, eq. 18). Braked joints do
  not move, so the active joints see only the block D[A,A] of the inertia and get all the work;
  the braked joints get no torque demand (their brakes carry their load).
- Pose error: translation p_r - p; orientation log3(R_r R^T), the rotation vector (world axes)
  that turns R into R_r; the rows S of the stacked 6-vector are used.
- q_ff'' = J_S^# (X_r''[S] - (J' q')[S]), J_S^# = D_AA^-1 J_S^T Lambda the dynamically consistent
  inverse and Lambda = (J_S D_AA^-1 J_S^T)^-1 the task inertia (so D_AA q_ff'' = J_S^T Lambda
  (X_r''[S] - (J' q')[S]), computed so, without forming J^#). The *reference* acceleration is
  used for q'' in eq. (26) rather than the measured one (no differentiation of noisy velocities,
  no algebraic loop); with an exact model the closed loop is then
  Lambda (X'' - X_r'') + B (X' - X_r') + K (X - X_r) = F_e on S, the target impedance of eq. (29)
  with the arm's own task inertia.
- B: either given (diagonal), or the factorisation design B = Lambda^1/2 Z K^1/2 +
  K^1/2 Z Lambda^1/2 with Z = diag(damping ratios), which is 2*zeta_i*sqrt(lambda_i*k_i) per axis
  when Lambda is diagonal, recomputed each cycle from the current Lambda.
- tau_ns = (I - J_S^T J_S^#T) (k_ns (q0 - q) - d_ns q')[A], the posture of the redundant joints
  projected into the dynamically consistent null space (it exerts no task force); d_ns =
  2 zeta_ns sqrt(k_ns D_ii). Present only when there are more active joints than task axes.
  With J^#T tau_0 = Lambda J_S D_AA^-1 tau_0 the whole law is one product with J_S^T:
  tau_d[A] = J_S^T (F + Lambda (X_r''[S] - (J' q')[S] - (D_AA^-1 J_S^T)^T tau_0)) + tau_0
             + (C_hat q' + g_hat)[A],      F = K (X_r - X) + B (X_r' - X')[S].

Task selection: with joints 2, 4, 6 of the iiwa (the paper's polishing setup) and 1, 3, 5, 7
braked at zero, all three active axes are parallel to world y: the arm is planar and only x, z
and the rotation about y are controllable. The task is then S = (x, z, ry) — three axes for
three joints, square J_S, no null space. Asking for more axes than active joints is refused (the
extra axes would be fought by the brakes), and so is a selection that is singular at the engage
posture.

Force through the reference (eqs. 30-31), along the surface normal z: the tool presses on a
surface at height z_e of stiffness k_e; the reference is placed below it at
z_r = z_e + f_zd / k_eff with k_eff = k_z k_e / (k_z + k_e): in equilibrium the robot spring
K_z and the surface spring k_e in series carry f_zd (the force the robot exerts on the surface,
negative = pressing down). This is the paper's law, open loop in the force: z_e, k_e are the
impedance's estimates (x_e, k_e of eq. 30). Statically eq. (28) is K_z (z_r - z) - F_e,z =
Delta g*_z and the surface gives F_e,z = k_e (z - z_e) (true z_e, k_e), so

    F_e,z = k_eff (z_r - z_e) - Delta g*_z k_e / (k_z + k_e),

off f_zd by whatever the estimates and the model miss (:mod:`ecat_arm_core.calibration` states
the defaults' errors).

Force correction (``force.correction.enabled``, off by default): the contact force is estimated
from the joint torque sensors — not from the F/T sensor, which stays a monitor as in the
paper — and slowly moves z_r until the estimate reaches f_zd:

    F_hat[S] = J_S^#T (tau_s - C_hat q' - g_hat)[A],  J_S^#T = Lambda J_S D_AA^-1   (eq. 1, q'' ~ 0)
    F_z      = low-pass(F_hat_z - F_tare),  time constant T_f
    dz'      = (f_zd - F_z) / (T_c k_eff),  |dz| <= dz_max,  from the end of the approach on
    z_r      = z_e + f_zd / k_eff + dz

J_S^#T is the dynamically consistent inverse of J_S^T (J_S^-T for a square J_S). At rest eq. (1)
gives tau_s = g + J^T F_e, so F_hat = F_e + Delta g* (the same model error as eq. 28);
F_tare, the mean of F_hat_z over the first ``tare_time`` after engaging (out of contact, where
F_e = 0), removes Delta g* at the engage posture and any sensor offset, as a force sensor is
tared. With F_e,z ~ F_0 + k_eff,true dz and T_f << T_c the loop is first order, F_z approaching
f_zd with the time constant T_c k_eff / k_eff,true; the integral starts once the approach has
brought the tool into contact (before, the missing force would wind it up) and is clamped at
+-dz_max. The offset moves slowly against the impedance's own dynamics, so it enters X_r only,
not X_r'.
"""
from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from scipy.linalg import lapack

from ecat_arm_core import calibration
from ecat_arm_core.arm_model import ArmModel, KinematicState
from ecat_arm_core.parameters import ParamSpec, Value, joint_names
from ecat_arm_core.signals import polishing_trajectory

AXES = ('x', 'y', 'z', 'rx', 'ry', 'rz')
_JOINTS = tuple(joint_names())
# Tikhonov term on J D^-1 J^T (relative to its trace) so a singular posture degrades smoothly.
_REGULARISATION = 1e-10


# LAPACK directly: numpy.linalg's wrappers cost several times more on these tiny matrices.
_posv = lapack.dposv
_syevd = lapack.dsyevd


@dataclass(frozen=True)
class ImpedanceGains:
    """K, damping ratios Z (or an explicit diagonal B) for the 6 axes, and the posture gains."""

    stiffness: tuple[float, ...] = (2000.0, 2000.0, 2000.0, 100.0, 100.0, 100.0)
    damping_ratio: tuple[float, ...] = (0.7,) * 6
    damping: tuple[float, ...] | None = None
    nullspace_stiffness: float = 10.0
    nullspace_damping_ratio: float = 0.7


class CartesianImpedance:
    """tau_d of eqs. (25-26) for the tool of ``model`` on task axes ``task_axes`` (names from
    AXES) with the joints ``active`` (indices into the model's joints) driving it."""

    def __init__(self, model: ArmModel, active: Sequence[int] | np.ndarray,
                 task_axes: Sequence[str],
                 gains: ImpedanceGains = ImpedanceGains()) -> None:
        self.model = model
        n = model.n
        active = list(active)
        if not active:
            raise ValueError('active joints: at least one joint must be active')
        if len(set(active)) != len(active) or any(not 0 <= i < n for i in active):
            raise ValueError(f'active joints must be distinct indices in 0..{n - 1}, '
                             f'got {active}')
        unknown = [a for a in task_axes if a not in AXES]
        if unknown or not task_axes or len(set(task_axes)) != len(task_axes):
            raise ValueError(f'task axes must be distinct names among {", ".join(AXES)}, '
                             f'got {list(task_axes)}')
        if len(task_axes) > len(active):
            raise ValueError(f'{len(task_axes)} task axes ({", ".join(task_axes)}) but only '
                             f'{len(active)} active joints: the extra axes cannot be controlled')
        self.active = np.array(sorted(active))
        self.axes = np.array([AXES.index(a) for a in task_axes])
        self.task_axes = tuple(task_axes)
        self._ix_sa = np.ix_(self.axes, self.active)
        self._ix_aa = np.ix_(self.active, self.active)
        self._all_joints = len(self.active) == n
        self._all_axes = len(self.axes) == len(AXES)
        self._redundant = len(self.active) > len(self.axes)
        # Eigenvalues are ascending: w_0 >= this * w_max guarantees w_0 >= the floor
        # _REGULARISATION * sum(w), so the clamp can be skipped.
        self._no_clamp_ratio = _REGULARISATION * len(self.axes)
        self.gains = gains
        self.set_gains(gains)
        self.posture = np.zeros(len(self.active))
        self.velocity_reference = np.zeros(len(self.active))
        self.contact_force = np.zeros(len(self.axes))

    def set_gains(self, gains: ImpedanceGains) -> None:
        """Validate and take new gains (applied from the next call of :meth:`torque`)."""
        k = np.asarray(gains.stiffness, dtype=float)
        z = np.asarray(gains.damping_ratio, dtype=float)
        if k.shape != (6,) or z.shape != (6,):
            raise ValueError('stiffness and damping_ratio need 6 values (x y z rx ry rz)')
        bad = [AXES[i] for i in self.axes if not k[i] > 0.0]
        if bad or not np.all(np.isfinite(k)):
            raise ValueError(f'stiffness K must be positive definite: non-positive on '
                             f'{", ".join(bad) or "a non-finite entry"}')
        if np.any(z[self.axes] < 0.0) or not np.all(np.isfinite(z)):
            raise ValueError('damping ratios must be finite and >= 0')
        if gains.damping is not None:
            d = np.asarray(gains.damping, dtype=float)
            if d.shape != (6,) or np.any(d[self.axes] < 0.0) or not np.all(np.isfinite(d)):
                raise ValueError('damping B needs 6 finite values >= 0 (or none, to use the '
                                 'damping ratios)')
            self._b_diag: np.ndarray | None = d[self.axes]
        else:
            self._b_diag = None
        if not (gains.nullspace_stiffness >= 0.0 and gains.nullspace_damping_ratio >= 0.0):
            raise ValueError('null-space stiffness and damping ratio must be >= 0')
        self.gains = gains
        self._k = k[self.axes]
        # B = Lambda^1/2 Z K^1/2 + K^1/2 Z Lambda^1/2 is Lambda^1/2 (elementwise) times
        # (zk_i + zk_j), zk = Z K^1/2 (diagonal).
        zk = z[self.axes] * np.sqrt(self._k)
        self._damping_weights = zk[:, None] + zk[None, :]
        k_ns = float(gains.nullspace_stiffness)
        self._nullspace = self._redundant and k_ns > 0.0
        # Per-joint arrays: numpy multiplies arrays faster than by a Python float.
        # d_ns = 2 zeta_ns sqrt(k_ns D_ii) = (2 zeta_ns sqrt(k_ns)) sqrt(D_ii).
        self._k_ns = np.full(len(self.active), k_ns)
        self._d_ns_gain = np.full(len(self.active),
                                  2.0 * float(gains.nullspace_damping_ratio) * np.sqrt(k_ns))

    def set_posture(self, q: np.ndarray) -> None:
        """The posture q0 the null-space term pulls the active joints towards."""
        self.posture = np.asarray(q, dtype=float)[self.active].copy()

    def task_jacobian(self, state: KinematicState) -> np.ndarray:
        return state.jacobian[self._ix_sa]

    def check_controllable(self, q: np.ndarray) -> None:
        """Refuse a task that the active joints cannot move at posture ``q``."""
        j = self.task_jacobian(self.model.state(q, np.zeros(self.model.n)))
        sv = np.linalg.svd(j, compute_uv=False)
        if sv[-1] < 1e-6 * max(sv[0], 1e-12):
            raise ValueError(f'task axes {", ".join(self.task_axes)} are not controllable by '
                             f'the active joints at this posture (singular task Jacobian)')

    def pose_error(self, state: KinematicState, position_ref: np.ndarray,
                   rotation_ref: np.ndarray) -> np.ndarray:
        """The 6-D error [p_r - p; log3(R_r R^T)] (world axes)."""
        return np.concatenate((position_ref - state.position,
                               pin.log3(rotation_ref @ state.rotation.T)))

    def torque(self, q: np.ndarray, v: np.ndarray, position_ref: np.ndarray,
               rotation_ref: np.ndarray, twist_ref: np.ndarray, accel_ref: np.ndarray,
               state: KinematicState | None = None,
               tau_sensed: np.ndarray | None = None) -> np.ndarray:
        """tau_d (all n joints, zero on braked ones) for the reference pose (p_r, R_r), twist
        X_r' and acceleration X_r'' (6-vectors, world axes); also sets
        ``velocity_reference`` = J_S^# X_r'[S] (active joints) and, given the sensed joint
        torques ``tau_sensed`` (n), ``contact_force`` = J_S^#T (tau_s - C_hat q' - g_hat)[A],
        the estimate of F_e on the task axes (module docstring)."""
        if state is None:
            state = self.model.state(q, v)
        # Rows S and columns A; the selections are skipped when they keep everything.
        j = state.jacobian if self._all_joints and self._all_axes else state.jacobian[self._ix_sa]
        if self._all_joints:
            d_aa, v_a, nonlinear_a = state.mass_matrix, v, state.nonlinear
        else:
            a = self.active
            d_aa = state.mass_matrix[self._ix_aa]
            v_a, nonlinear_a = v.take(a), state.nonlinear.take(a)
        error = np.concatenate((position_ref - state.position,
                                pin.log3(rotation_ref.dot(state.rotation.T))))
        if self._all_axes:
            twist_s, accel_s, jdv_s = twist_ref, accel_ref, state.jacobian_dot_v
        else:
            s = self.axes
            error = error.take(s)
            twist_s, accel_s, jdv_s = (twist_ref.take(s), accel_ref.take(s),
                                       state.jacobian_dot_v.take(s))
        j_t = j.T
        # D_AA^-1 J_S^T by Cholesky (D is symmetric positive definite).
        _, d_inv_jt, info = _posv(d_aa, j_t)
        if info != 0:
            raise ValueError('the model inertia matrix is not positive definite')
        # One eigendecomposition of Lambda^-1 = J D^-1 J^T = V W V^T gives Lambda = V W^-1 V^T
        # and Lambda^1/2 = V W^-1/2 V^T.
        w, vec, _ = _syevd(j.dot(d_inv_jt))
        if w[0] < self._no_clamp_ratio * w[-1]:
            w = np.maximum(w, _REGULARISATION * w.sum())
        vec_w = vec / np.sqrt(w)                           # V W^-1/2
        lam = vec_w.dot(vec_w.T)
        error_dot = twist_s - j.dot(v_a)
        if self._b_diag is not None:
            damping_force = self._b_diag * error_dot
        else:
            damping_force = (vec_w.dot(vec.T) * self._damping_weights).dot(error_dot)
        # D_AA q_ff'' = D_AA J^# (X_r'' - J'q') = J^T Lambda (X_r'' - J'q'): no J^# needed.
        task_accel = accel_s - jdv_s
        tau_a = nonlinear_a
        if self._nullspace:
            q_a = q if self._all_joints else q.take(self.active)
            tau_0 = (self._k_ns * (self.posture - q_a)
                     - self._d_ns_gain * np.sqrt(d_aa.diagonal()) * v_a)
            # (I - J^T J^#T) tau_0 with J^#T tau_0 = Lambda (D^-1 J^T)^T tau_0.
            task_accel = task_accel - d_inv_jt.T.dot(tau_0)
            tau_a = tau_a + tau_0
        tau_a = j_t.dot(self._k * error + damping_force + lam.dot(task_accel)) + tau_a
        # q_r' = J^# X_r' of the active joints: the velocity feed-forward v_ff of the servos.
        self.velocity_reference = d_inv_jt.dot(lam.dot(twist_s))
        if tau_sensed is not None:
            tau_s = tau_sensed if self._all_joints else tau_sensed.take(self.active)
            self.contact_force = lam.dot(d_inv_jt.T.dot(tau_s - nonlinear_a))
        if self._all_joints:
            return tau_a
        tau = np.zeros(self.model.n)
        tau[self.active] = tau_a
        return tau


def effective_stiffness(k: float, k_e: float) -> float:
    """k_eff = k k_e / (k + k_e) (eq. 31): robot impedance and surface in series."""
    if k <= 0.0 or k_e <= 0.0:
        raise ValueError(f'stiffnesses must be positive, got k={k}, k_e={k_e}')
    return k * k_e / (k + k_e)


def contact_reference_height(surface_height: float, surface_stiffness: float,
                             stiffness_z: float, force_z: float) -> float:
    """z_r = z_e + f_zd / k_eff (eq. 30)."""
    return surface_height + force_z / effective_stiffness(stiffness_z, surface_stiffness)


def _quintic_blend(tau: float, duration: float) -> tuple[float, float, float]:
    """s, s', s'' of the rest-to-rest blend 10u^3 - 15u^4 + 6u^5, u = tau/duration in [0, 1]."""
    if tau <= 0.0:
        return 0.0, 0.0, 0.0
    if tau >= duration:
        return 1.0, 0.0, 0.0
    u = tau / duration
    return (u ** 3 * (10.0 - 15.0 * u + 6.0 * u * u),
            30.0 * u * u * (1.0 - u) ** 2 / duration,
            60.0 * u * (1.0 - u) * (1.0 - 2.0 * u) / duration ** 2)


@dataclass(frozen=True)
class ForceCorrectionSettings:
    """The force correction of the module docstring: on or off, T_c (s), T_f (s), the tare
    window (s from engaging) and dz_max (m)."""

    enabled: bool = False
    time_constant: float = 0.5
    filter_time: float = 0.05
    tare_time: float = 0.2
    max_offset: float = 0.005


@dataclass(frozen=True)
class PolishingTask:
    """The reference of the polishing experiment, relative to the engage pose.

    From the engage time: z_r blends (quintic, ``approach_time``) from the engage height to the
    contact reference of eq. (30) (if ``force_enabled``), plus the force correction's offset;
    from ``start_delay`` the stroke of :func:`ecat_arm_core.signals.polishing_trajectory` runs
    along x (if ``trajectory_enabled``); y and the orientation hold their engage values.
    """

    surface_height: float = 0.0
    surface_stiffness: float = 5000.0
    force_z: float = -20.0
    force_enabled: bool = True
    approach_time: float = 2.0
    trajectory_enabled: bool = True
    amplitude: float = 0.1
    duration: float = 24.0
    ramp_time: float = 2.0
    start_delay: float = 3.0
    correction: ForceCorrectionSettings = ForceCorrectionSettings()

    def reference(self, t: float, origin: np.ndarray, stiffness_z: float,
                  z_offset: float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Position, twist and acceleration (6) of the reference at ``t`` s after engaging at
        tool position ``origin``; ``z_offset`` (m) is the force correction's dz."""
        position = np.array(origin, dtype=float)
        twist = np.zeros(6)
        accel = np.zeros(6)
        if self.force_enabled:
            z_r = contact_reference_height(self.surface_height, self.surface_stiffness,
                                           stiffness_z, self.force_z)
            s, ds, dds = _quintic_blend(t, self.approach_time)
            dz = z_r - origin[2]
            position[2] += s * dz + z_offset
            twist[2], accel[2] = ds * dz, dds * dz
        if self.trajectory_enabled:
            sx, dsx, ddsx = polishing_trajectory(t, self.amplitude, self.duration,
                                                 self.ramp_time, self.start_delay)
            position[0] += sx
            twist[0], accel[0] = dsx, ddsx
        return position, twist, accel

    def waypoints(self, origin: np.ndarray, stiffness_z: float, count: int = 12) -> np.ndarray:
        """Positions along the whole reference, with the force correction at both of its bounds
        when it is on (for the reachability check)."""
        t_end = max(self.approach_time, self.start_delay + self.duration) if \
            self.trajectory_enabled else self.approach_time
        times = np.linspace(0.0, t_end, count)
        bound = self.correction.max_offset
        offsets = (-bound, bound) if self.correction.enabled and self.force_enabled else (0.0,)
        return np.array([self.reference(float(t), origin, stiffness_z, dz)[0]
                         for dz in offsets for t in times])


class ForceCorrection:
    """The force correction's state, engaged at t = 0 (module docstring): ``offset`` dz (m),
    ``force`` the filtered, tared estimate F_z (N; nan during the tare) and ``tare`` F_tare."""

    def __init__(self) -> None:
        self.offset = 0.0
        self.force = math.nan
        self.tare = 0.0
        self._tare_sum = 0.0
        self._tare_count = 0
        self._t_last = 0.0

    def update(self, t: float, force_estimate: float, task: PolishingTask,
               stiffness_z: float) -> float:
        """Take the estimate F_hat_z (N) of the state at ``t`` s after engaging; returns dz."""
        settings = task.correction
        dt, self._t_last = t - self._t_last, t
        if t < settings.tare_time:
            self._tare_sum += force_estimate
            self._tare_count += 1
            return self.offset
        if math.isnan(self.force):
            self.tare = self._tare_sum / self._tare_count if self._tare_count else 0.0
            self.force = force_estimate - self.tare
        elif settings.filter_time > 0.0:
            alpha = 1.0 - math.exp(-dt / settings.filter_time)
            self.force += alpha * (force_estimate - self.tare - self.force)
        else:
            self.force = force_estimate - self.tare
        if t >= task.approach_time:
            k_eff = effective_stiffness(stiffness_z, task.surface_stiffness)
            offset = self.offset + dt * (task.force_z - self.force) / (
                settings.time_constant * k_eff)
            self.offset = min(max(offset, -settings.max_offset), settings.max_offset)
        return self.offset


def check_reachable(model: ArmModel, q0: np.ndarray, active: Sequence[int] | np.ndarray,
                    task_axes: Sequence[str], rotation: np.ndarray, positions: np.ndarray,
                    tolerance: float = 1e-4) -> None:
    """Refuse a reference the active joints cannot reach within their limits: damped
    least-squares inverse kinematics on the task axes along ``positions`` (warm-started from
    ``q0``, braked joints fixed, limits enforced); ValueError names the first point missed."""
    act = np.array(sorted(active))
    axes = np.array([AXES.index(a) for a in task_axes])
    q = np.asarray(q0, dtype=float).copy()
    lower, upper = model.lower[act], model.upper[act]
    for target in positions:
        residual = np.inf
        for _ in range(100):
            p, r = model.tool_pose(q)
            err = np.concatenate((target - p, pin.log3(rotation @ r.T)))[axes]
            residual = float(np.max(np.abs(err)))
            if residual < tolerance:
                break
            j = model.jacobian(q)[np.ix_(axes, act)]
            step = j.T @ np.linalg.solve(j @ j.T + 1e-6 * np.eye(len(axes)), err)
            q[act] = np.clip(q[act] + step, lower, upper)
        if residual >= tolerance:
            raise ValueError(
                f'reference point ({target[0]:.3f}, {target[1]:.3f}, {target[2]:.3f}) m is '
                f'outside the workspace of the active joints (closest reach '
                f'{residual * 1e3:.1f} mm/mrad away)')


_ERRORS = calibration.STATED_ERRORS
_KNOWLEDGE = calibration.impedance_knowledge(_ERRORS)
_EXACT = calibration.impedance_knowledge(calibration.EXACT)

IMPEDANCE_PARAMETERS: tuple[ParamSpec, ...] = (
    ParamSpec('urdf', '', 'arm URDF (empty: the KUKA iiwa of pybullet_data)', read_only=True),
    ParamSpec('active_joints', ['joint2', 'joint4', 'joint6'],
              'joints that carry the task; the others are braked and get no torque demand',
              choices=_JOINTS, item_type=str, read_only=True),
    ParamSpec('task_axes', ['x', 'z', 'ry'],
              'controlled Cartesian axes (world): at most one per active joint',
              choices=AXES, item_type=str, read_only=True),
    ParamSpec('stiffness', [2000.0, 2000.0, 2000.0, 100.0, 100.0, 100.0],
              'K diagonal: x y z (N/m), rx ry rz (Nm/rad)', low=0.0, high=1e5, item_type=float),
    ParamSpec('damping_ratio', [0.7] * 6,
              'damping ratios per axis, B from the task inertia (unless damping is given)',
              low=0.0, high=10.0, item_type=float),
    ParamSpec('damping', [], 'B diagonal x y z (Ns/m), rx ry rz (Nms/rad); empty: from '
              'damping_ratio', low=0.0, high=1e5, item_type=float),
    ParamSpec('nullspace.stiffness', 10.0, 'posture stiffness of the redundant joints (Nm/rad)',
              low=0.0, high=1e4),
    ParamSpec('nullspace.damping_ratio', 0.7, 'posture damping ratio', low=0.0, high=10.0),
    # The model and the environment estimates: the impedance's own, by default the hardware's
    # defaults with the calibration errors of ecat_arm_core.calibration.
    ParamSpec('link_mass_error', _KNOWLEDGE['link_mass_error'],
              'relative error of the mass and inertia of the links moved by joint1..joint7 in the '
              'model (model = (1 + e) x URDF; default +5 -5 +5 ... %, zeros: exact)',
              low=-0.5, high=0.5, item_type=float),
    ParamSpec('tool_offset', _KNOWLEDGE['tool_offset'],
              'tool point (wheel rim) in the flange frame (m; default: the hardware\'s tool)',
              low=-1.0, high=1.0, item_type=float, read_only=True),
    ParamSpec('tool_mass', _KNOWLEDGE['tool_mass'],
              f'mass of sensor and tool (kg; default: the hardware\'s '
              f'{_EXACT["tool_mass"]:g} kg + {100 * _ERRORS.tool_mass:g} %)',
              low=0.0, high=50.0, read_only=True),
    ParamSpec('tool_com', _KNOWLEDGE['tool_com'],
              'tool centre of mass in the flange frame (m; default: the hardware\'s tool)',
              low=-1.0, high=1.0, item_type=float, read_only=True),
    ParamSpec('tool_inertia', _KNOWLEDGE['tool_inertia'],
              f'tool principal inertia about its centre of mass, flange axes (kg m^2; default: '
              f'the hardware\'s + {100 * _ERRORS.tool_mass:g} %, as the mass)',
              low=0.0, high=10.0, item_type=float, read_only=True),
    ParamSpec('surface.height', _KNOWLEDGE['surface.height'],
              f'x_e: height of the contact surface, world z (m; default: the hardware\'s '
              f'elastic plate at {_EXACT["surface.height"]:.5f} m + '
              f'{1e3 * _ERRORS.surface_height:g} mm)', low=-2.0, high=3.0),
    ParamSpec('surface.stiffness', _KNOWLEDGE['surface.stiffness'],
              f'k_e: contact stiffness of the surface (N/m; default: the hardware\'s elastic '
              f'{_EXACT["surface.stiffness"]:g} N/m + {100 * _ERRORS.surface_stiffness:g} %)',
              low=1.0, high=1e8),
    ParamSpec('force.enabled', True, 'place z_r by eq. (30) to press with force.fz_desired'),
    ParamSpec('force.fz_desired', -20.0, 'f_zd: force on the surface along z (N, < 0 presses)',
              low=-500.0, high=0.0),
    ParamSpec('force.correction.enabled', False,
              'correct z_r slowly by the contact force estimated from the joint torque sensors '
              '(off: the paper\'s open-loop eq. 30)', read_only=True),
    ParamSpec('force.correction.time_constant', 0.5,
              'T_c: time constant of the correction\'s integral (s)', low=0.05, high=100.0,
              read_only=True),
    ParamSpec('force.correction.filter_time', 0.05,
              'T_f: low-pass time constant of the force estimate (s; 0: unfiltered)',
              low=0.0, high=10.0, read_only=True),
    ParamSpec('force.correction.tare_time', 0.2,
              'the estimate is tared over this long after engaging, before contact (s; 0: '
              'no tare)', low=0.0, high=60.0, read_only=True),
    ParamSpec('force.correction.max_offset', 0.005,
              'dz_max: largest correction of z_r either way (m)', low=0.0, high=0.1,
              read_only=True),
    ParamSpec('approach_time', 2.0, 'time to blend z_r from the engage pose to contact (s)',
              low=0.01, high=600.0),
    ParamSpec('trajectory.enabled', True, 'run the polishing stroke along x'),
    ParamSpec('trajectory.amplitude', 0.1, 'stroke length along x (m; sign = direction)',
              low=-1.0, high=1.0),
    ParamSpec('trajectory.duration', 24.0, 'forth and back duration (s)', low=0.1, high=3600.0),
    ParamSpec('trajectory.ramp_time', 2.0, 'velocity ramp of each leg (s, <= duration/4)',
              low=0.01, high=900.0),
    ParamSpec('trajectory.start_delay', 3.0, 'stroke start after engaging (s)',
              low=0.0, high=3600.0),
    ParamSpec('velocity_feedforward', True,
              'publish q_r\' = J^# X_r\' of the active joints as v_ff'),
)


def gains_from(values: Mapping[str, Value]) -> ImpedanceGains:
    damping = values['damping']
    return ImpedanceGains(
        stiffness=tuple(values['stiffness']),
        damping_ratio=tuple(values['damping_ratio']),
        damping=tuple(damping) if damping else None,
        nullspace_stiffness=float(values['nullspace.stiffness']),
        nullspace_damping_ratio=float(values['nullspace.damping_ratio']))


def task_from(values: Mapping[str, Value]) -> PolishingTask:
    if 4.0 * float(values['trajectory.ramp_time']) > float(values['trajectory.duration']):
        raise ValueError('trajectory.ramp_time must be at most a quarter of trajectory.duration')
    correction = ForceCorrectionSettings(
        enabled=bool(values['force.correction.enabled']),
        time_constant=float(values['force.correction.time_constant']),
        filter_time=float(values['force.correction.filter_time']),
        tare_time=float(values['force.correction.tare_time']),
        max_offset=float(values['force.correction.max_offset']))
    if correction.enabled:
        if not values['force.enabled']:
            raise ValueError('force.correction needs force.enabled (it corrects the contact '
                             'reference of eq. 30)')
        if correction.tare_time >= float(values['approach_time']):
            raise ValueError('force.correction.tare_time must end before approach_time: the '
                             'tare is taken out of contact')
    return PolishingTask(
        surface_height=float(values['surface.height']),
        surface_stiffness=float(values['surface.stiffness']),
        force_z=float(values['force.fz_desired']),
        force_enabled=bool(values['force.enabled']),
        approach_time=float(values['approach_time']),
        trajectory_enabled=bool(values['trajectory.enabled']),
        amplitude=float(values['trajectory.amplitude']),
        duration=float(values['trajectory.duration']),
        ramp_time=float(values['trajectory.ramp_time']),
        start_delay=float(values['trajectory.start_delay']),
        correction=correction)


def active_indices(names: Sequence[str], joints: Sequence[str] = _JOINTS) -> list[int]:
    """Indices of the active joint ``names`` among ``joints``; refuses empty/unknown/repeats."""
    if not names:
        raise ValueError('active_joints is empty: at least one joint must carry the task')
    unknown = [n for n in names if n not in joints]
    if unknown:
        raise ValueError(f'active_joints: unknown joint(s) {", ".join(unknown)} '
                         f'(joints are {", ".join(joints)})')
    if len(set(names)) != len(names):
        raise ValueError(f'active_joints lists a joint twice: {list(names)}')
    return [list(joints).index(n) for n in names]


def controller_from(values: Mapping[str, Value]) -> CartesianImpedance:
    """Model and impedance law from IMPEDANCE_PARAMETERS ``values`` (refusals as ValueError)."""
    active = active_indices(values['active_joints'])
    for name in ('tool_offset', 'tool_com', 'tool_inertia'):
        if len(values[name]) != 3:
            raise ValueError(f'{name} needs 3 values (x y z in the flange frame)')
    damping = values['damping']
    if damping and len(damping) != 6:
        raise ValueError('damping needs 6 values (x y z rx ry rz) or none')
    for name in ('stiffness', 'damping_ratio'):
        if len(values[name]) != 6:
            raise ValueError(f'{name} needs 6 values (x y z rx ry rz)')
    if len(values['link_mass_error']) != len(_JOINTS):
        raise ValueError(f'link_mass_error needs {len(_JOINTS)} values, one per link '
                         '(zeros: exact masses)')
    model = ArmModel(str(values['urdf']) or None, values['tool_offset'],
                     values['link_mass_error'],
                     tool_mass=float(values['tool_mass']),
                     tool_com=values['tool_com'],
                     tool_inertia=values['tool_inertia'])
    if model.n != len(_JOINTS):
        raise ValueError(f'the URDF has {model.n} joints, the graph drives {len(_JOINTS)}')
    if task_from(values).correction.enabled and 'z' not in values['task_axes']:
        raise ValueError('force.correction needs the task axis z (the force is estimated '
                         'and corrected along z)')
    return CartesianImpedance(model, active, values['task_axes'],
                              gains_from(values))
