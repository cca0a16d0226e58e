"""The five joint torque control laws, one sample at a time (paper §3 and its baselines).

All laws see the same :class:`ServoInputs` (sensed torque, its tracking-differentiator estimates,
motor velocity, the reference, the torque actually applied over the last period and the last
command sent) and return the motor torque ``u`` *before* saturation.
:class:`~ecat_arm_core.control.servo.TorqueServo` saturates it. ``u_applied`` is the drive's
torque actual (0x6077, /motor_states effort): with an I/O delay of d cycles the command
answering sample k acts over [t_{k+d}, t_{k+d+1}], so the torque that acted over the last period
is the command of d cycles earlier, after the drive's limit and quantisation, not the servo's
last output. The observers (PD-ADRC, ADRC) predict with it; TDC pairs it with the acceleration
it caused (its docstring derives the delayed law).

Units: torques Nm, motor velocity ``v_m`` rad/s (link-referred), ``Dm`` kg m^2, ``Km`` Nm/rad.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple, Protocol, TypeVar

from ecat_arm_core.control.observers import ExtendedStateObserver


class ServoInputs(NamedTuple):
    """What a law may use at sample k (a tuple: made every sample, a frozen dataclass would
    cost several times more).

    ``tau`` sensed joint torque; ``tau_f``, ``dtau_f``, ``ddtau_f`` the tracking differentiator's
    filtered torque, derivative and acceleration (paper eq. 14: tau_bar, its rate, fh);
    ``v_m`` motor velocity; ``tau_d``, ``dtau_d``, ``ddtau_d`` the desired torque and its
    derivatives (0 unless the servo differentiates the reference); ``v_ff`` velocity
    feed-forward; ``u_applied`` the motor torque applied over the last period [t_{k-1}, t_k]
    (the drive's torque actual); ``u_prev`` the servo's last output u[k-1] (the last command
    sent; equal to ``u_applied`` only without I/O delay).
    """

    tau: float
    tau_f: float
    dtau_f: float
    ddtau_f: float
    v_m: float
    tau_d: float
    dtau_d: float
    ddtau_d: float
    v_ff: float
    u_applied: float
    u_prev: float


class Gains(Protocol):
    """A law's gains (a frozen dataclass). ``check`` raises ValueError naming the bad gain by
    its servo parameter name; the servo calls it before it builds or retunes the law."""

    def check(self) -> None: ...


G_contra = TypeVar('G_contra', bound=Gains, contravariant=True)


class TorqueController(Protocol[G_contra]):
    """One torque law, built as ``law(gains, h)`` (h: the cycle time, s); ``name`` is its
    ``controller`` value.

    ``update`` advances its states by one sample and returns ``u``. ``reset`` initialises the
    states for a start from ``inputs`` (at rest, holding ``inputs.u_applied``). ``set_gains``
    retunes it live, keeping its states; the new gains act from the next ``update``.
    ``transfer(delta)`` is the bumpless-transfer hook:
    ``delta`` is what must be added to the law's output to continue from the previous output;
    the law absorbs what its states can and returns the rest, which the servo blends out.
    """

    name: str

    def __init__(self, gains: G_contra, h: float) -> None: ...

    def set_gains(self, gains: G_contra) -> None: ...

    def reset(self, inputs: ServoInputs) -> None: ...

    def update(self, inputs: ServoInputs) -> float: ...

    def transfer(self, delta: float) -> float: ...


def _require(condition: bool, message: str) -> None:
    if not condition:
        raise ValueError(message)


def _finite(name: str, value: float, low: float = -math.inf) -> None:
    _require(math.isfinite(value) and value >= low,
             f'{name} must be finite and >= {low:g}, got {value}')


# ---------------------------------------------------------------------------------- PD-ADRC
@dataclass(frozen=True, slots=True)
class PdAdrcGains:
    """Outer PD ``kp`` (rad/s per Nm), ``kd`` (rad/s per Nm/s); inner ADRC ``w0`` (ESO
    bandwidth, rad/s), ``wc`` (velocity-loop bandwidth, rad/s); ``dm_hat`` the estimated rotor
    inertia Dm (b0 = 1/dm_hat); ``use_vff`` adds the velocity feed-forward (eq. 17)."""

    kp: float
    kd: float
    w0: float
    wc: float
    dm_hat: float
    use_vff: bool = True

    def check(self) -> None:
        _finite('pd_adrc.kp', self.kp, 0.0)
        _finite('pd_adrc.kd', self.kd, 0.0)
        _finite('pd_adrc.wc', self.wc, 0.0)
        _require(math.isfinite(self.w0) and self.w0 > 0.0,
                 f'pd_adrc.w0 must be > 0, got {self.w0}')
        _require(math.isfinite(self.dm_hat) and self.dm_hat > 0.0,
                 f'dm_hat must be > 0, got {self.dm_hat}')


class PdAdrc:
    """The paper's cascade: outer PD torque loop, inner linear ADRC on the motor velocity.

    Outer loop on the TD estimates (eqs. 16-17)::

        v_c = kp*(tau_d - tau_bar) + kd*(dtau_d - dtau_bar),   v_d = v_c + v_ff

    Inner loop (eqs. 7-13): ``v_m' = f + b0*u`` with ``b0 = 1/dm_hat``; the order-1 ESO of
    eqs. 9-10 estimates ``z1 ~ v_m``, ``z2 ~ f``, and::

        u = kap*(v_d - z1) - z2/b0,   kap = wc*dm_hat

    which leaves ``v_m' = b0*kap*(v_d - v_m) = wc*(v_d - v_m)``: the velocity pole at ``-wc``.
    (The paper writes ``kAP = wc``; that places the pole at ``-wc`` only if ``b0 = 1``, so the
    gain here is ``wc/b0``.)
    """

    name = 'pd_adrc'

    def __init__(self, gains: PdAdrcGains, h: float) -> None:
        gains.check()
        self.gains = gains
        self.eso = ExtendedStateObserver(1, gains.w0, 1.0 / gains.dm_hat, h)
        self._retune = False

    def set_gains(self, gains: PdAdrcGains) -> None:
        gains.check()
        self.gains = gains
        # The ESO retunes in update(): its b0 compensation needs the torque of that prediction.
        self._retune = True

    def reset(self, inputs: ServoInputs) -> None:
        # At rest v_m' = 0, so the disturbance is what the applied torque balances.
        self.eso.reset(inputs.v_m, -self.eso.b0 * inputs.u_applied)

    def update(self, inputs: ServoInputs) -> float:
        g = self.gains
        if self._retune:
            self.eso.set_gains(g.w0, 1.0 / g.dm_hat, inputs.u_applied)
            self._retune = False
        z1, z2 = self.eso.update(inputs.v_m, inputs.u_applied)
        v_d = g.kp * (inputs.tau_d - inputs.tau_f) + g.kd * (inputs.dtau_d - inputs.dtau_f)
        if g.use_vff:
            v_d += inputs.v_ff
        return g.wc * g.dm_hat * (v_d - z1) - z2 * g.dm_hat

    def transfer(self, delta: float) -> float:
        return delta


# ------------------------------------------------------------------------------------- ADRC
@dataclass(frozen=True, slots=True)
class AdrcGains:
    """Torque ADRC: ESO bandwidth ``w0`` and controller bandwidth ``wc`` (rad/s); ``dm_hat``,
    ``km_hat`` give b0 = km_hat/dm_hat."""

    w0: float
    wc: float
    dm_hat: float
    km_hat: float

    def check(self) -> None:
        _require(math.isfinite(self.w0) and self.w0 > 0.0, f'adrc.w0 must be > 0, got {self.w0}')
        _finite('adrc.wc', self.wc, 0.0)
        _require(math.isfinite(self.dm_hat) and self.dm_hat > 0.0,
                 f'dm_hat must be > 0, got {self.dm_hat}')
        _require(math.isfinite(self.km_hat) and self.km_hat > 0.0,
                 f'km_hat must be > 0, got {self.km_hat}')


class Adrc:
    """The authors' earlier torque ADRC: ``tau'' = f + b0*u``, ``b0 = Km/Dm_hat``.

    An order-2 ESO (3 states, poles at ``-w0``) on the sensed torque gives ``z1 ~ tau``,
    ``z2 ~ tau'``, ``z3 ~ f``, and::

        u = (wc**2*(tau_d - z1) + 2*wc*(dtau_d - z2) + ddtau_d - z3) / b0

    which leaves ``e'' + 2*wc*e' + wc**2*e = 0`` for ``e = tau_d - tau``: a double pole at
    ``-wc``. The reference's derivatives are 0 unless the servo differentiates it
    (``use_dtau_d``): the same tau_d path every law gets.
    """

    name = 'adrc'

    def __init__(self, gains: AdrcGains, h: float) -> None:
        gains.check()
        self.gains = gains
        self.eso = ExtendedStateObserver(2, gains.w0, gains.km_hat / gains.dm_hat, h)
        self._retune = False

    def set_gains(self, gains: AdrcGains) -> None:
        gains.check()
        self.gains = gains
        self._retune = True  # as PdAdrc: applied in update(), with that sample's torque

    def reset(self, inputs: ServoInputs) -> None:
        self.eso.reset(inputs.tau, inputs.dtau_f, -self.eso.b0 * inputs.u_applied)

    def update(self, inputs: ServoInputs) -> float:
        g = self.gains
        wc = g.wc
        if self._retune:
            self.eso.set_gains(g.w0, g.km_hat / g.dm_hat, inputs.u_applied)
            self._retune = False
        z1, z2, z3 = self.eso.update(inputs.tau, inputs.u_applied)
        return (wc * wc * (inputs.tau_d - z1) + 2.0 * wc * (inputs.dtau_d - z2)
                + inputs.ddtau_d - z3) / self.eso.b0

    def transfer(self, delta: float) -> float:
        return delta


# -------------------------------------------------------------------------------------- DLR
@dataclass(frozen=True, slots=True)
class DlrGains:
    """Torque gain ``k_t`` (dimensionless) and torque-derivative gain ``d_s`` (s)."""

    k_t: float
    d_s: float

    def check(self) -> None:
        _finite('dlr.k_t', self.k_t, 0.0)
        _finite('dlr.d_s', self.d_s, 0.0)


class Dlr:
    """Albu-Schaeffer & Hirzinger's joint torque state feedback::

        tau_m = tau_d + k_t*(tau_d - tau) + d_s*(tau_d' - tau')

    equivalently a scaling of the apparent motor inertia ``Dm/Dm_theta = 1 + k_t`` (the
    original's K_T, D_S). With the link fixed (``tau = Km*qm``) the loop is
    ``(Dm/Km) tau'' + (Bm/Km + d_s) tau' + (1 + k_t) tau = (1 + k_t) tau_d - tau_f``:
    natural frequency ``sqrt(Km*(1 + k_t)/Dm)``, friction reduced by ``1 + k_t``.
    ``tau`` is the sensed torque, ``tau'`` the TD derivative; ``tau_d'`` is 0 unless the servo
    differentiates the reference (``use_dtau_d``).
    """

    name = 'dlr'

    def __init__(self, gains: DlrGains, h: float) -> None:
        gains.check()
        self.gains = gains

    def set_gains(self, gains: DlrGains) -> None:
        gains.check()
        self.gains = gains

    def reset(self, inputs: ServoInputs) -> None:
        """Stateless."""

    def update(self, inputs: ServoInputs) -> float:
        g = self.gains
        return (inputs.tau_d + g.k_t * (inputs.tau_d - inputs.tau)
                + g.d_s * (inputs.dtau_d - inputs.dtau_f))

    def transfer(self, delta: float) -> float:
        return delta


# -------------------------------------------------------------------------------------- TDC
@dataclass(frozen=True, slots=True)
class TdcGains:
    """Time-delay control: ``m`` (s^2, the estimate of Dm/Km), error dynamics ``k_p`` (1/s^2)
    and ``k_d`` (1/s)."""

    m: float
    k_p: float
    k_d: float

    def check(self) -> None:
        _require(math.isfinite(self.m) and self.m > 0.0, f'tdc.m must be > 0, got {self.m}')
        _finite('tdc.k_p', self.k_p, 0.0)
        _finite('tdc.k_d', self.k_d, 0.0)


class Tdc:
    """Hur et al.'s time-delay torque control::

        tau_m[k] = tau_m[k-1] - m*tau''[k-1] + m*(tau_d'' + k_d*(tau_d' - tau') + k_p*(tau_d - tau))

    (the original's M, K_D, K_P). The rigid plant is ``(Dm/Km) tau'' + H = tau_m`` (H: spring,
    damping, friction). ``tau''[k-1]`` is the second difference of the sensed torque
    ``(tau[k] - 2 tau[k-1] + tau[k-2])/h**2``, as in the original; ``tau'`` is the TD derivative.

    Under an I/O delay of d cycles. The time-delay estimate pairs an acceleration with the
    torque that caused it: with a ZOH, ``tau''[k-1]`` is produced by the applied torques a[k]
    and a[k-1] (a[k]: the torque actual over [t_{k-1}, t_k], ``u_applied``), so
    ``H_hat = a[k] - m*tau''[k-1]``. The command u[k] acts after the commands still in flight,
    u[k-d] .. u[k-1], of which the plant has felt none; to the estimate that balances H it adds
    the increment already on its way, ``u[k-1] - a[k]``::

        u[k] = H_hat + (u[k-1] - a[k]) + m*v[k] = u[k-1] - m*tau''[k-1] + m*v[k]

    with v the desired acceleration of the bracket above. a[k] cancels: the increment is taken
    on the last command sent (``u_prev``), and the law needs neither d nor an anti-windup (u[k-1]
    is saturated). Without delay a[k] = u[k-1] and this is the original. The form without the
    in-flight term, ``u[k] = a[k] - m*tau''[k-1] + m*v[k]``, is not usable once d >= 1: with
    a[k] = u[k-1-d] and ``m*tau''[k-1] = g*(a[k] + a[k-1])`` its characteristic polynomial
    (d = 1: ``z**3 - (1 - g) z + g``) has a root at z = -1 for every m: the alternating command
    is invisible to the second difference and never corrected. With ``g = m*Km/(2*Dm)`` the law
    here is ``u[k] = u[k-1] - g*(u[k-1-d] + u[k-2-d]) + ...``, d = 0 stable exactly for
    ``0 < m < 2*Dm/Km`` (a filtered estimate adds lag and shrinks that bound; with the TD at
    h0 = 1.5 h to about 0.7 of it), d = 1 (``z**3 - z**2 + g*z + g``) for ``0 < g < sqrt(2) - 1``.
    """

    name = 'tdc'

    def __init__(self, gains: TdcGains, h: float) -> None:
        gains.check()
        self.gains = gains
        self.h = h
        self._tau1 = self._tau2 = 0.0  # sensed torque one and two samples back

    def set_gains(self, gains: TdcGains) -> None:
        gains.check()
        self.gains = gains

    def reset(self, inputs: ServoInputs) -> None:
        self._tau1 = self._tau2 = inputs.tau

    def update(self, inputs: ServoInputs) -> float:
        g = self.gains
        tau = inputs.tau
        accel_prev = (tau - 2.0 * self._tau1 + self._tau2) / (self.h * self.h)
        self._tau2, self._tau1 = self._tau1, tau
        desired_accel = (inputs.ddtau_d + g.k_d * (inputs.dtau_d - inputs.dtau_f)
                         + g.k_p * (inputs.tau_d - tau))
        return inputs.u_prev + g.m * (desired_accel - accel_prev)

    def transfer(self, delta: float) -> float:
        return 0.0  # incremental: it continues from the last command by construction


# -------------------------------------------------------------------------------------- PID
@dataclass(frozen=True, slots=True)
class PidGains:
    """``kp`` (-), ``ki`` (1/s), ``kd`` (s) on the torque error; ``tau_limit`` for anti-windup."""

    kp: float
    ki: float
    kd: float
    tau_limit: float

    def check(self) -> None:
        _finite('pid.kp', self.kp, 0.0)
        _finite('pid.ki', self.ki, 0.0)
        _finite('pid.kd', self.kd, 0.0)
        _require(math.isfinite(self.tau_limit) and self.tau_limit > 0.0,
                 f'tau_limit must be > 0, got {self.tau_limit}')


class Pid:
    """Torque PID with the desired torque fed forward (the motor must supply it at rest)::

        u = tau_d + kp*e + I + kd*(tau_d' - tau'),   I[k] = I[k-1] + ki*h*e[k],   e = tau_d - tau

    Derivative on the measurement (TD rate), so a reference step gives no kick; ``tau_d'`` is 0
    unless the servo differentiates the reference (``use_dtau_d``). The integral is
    stored as a torque, so a change of ``ki`` does not bump; it is frozen while the output is
    saturated in the direction the error pushes (conditional integration anti-windup).
    """

    name = 'pid'

    def __init__(self, gains: PidGains, h: float) -> None:
        gains.check()
        self.gains = gains
        self.h = h
        self.integral = 0.0

    def set_gains(self, gains: PidGains) -> None:
        gains.check()
        self.gains = gains

    def reset(self, inputs: ServoInputs) -> None:
        self.integral = 0.0

    def update(self, inputs: ServoInputs) -> float:
        g = self.gains
        e = inputs.tau_d - inputs.tau
        without_i = inputs.tau_d + g.kp * e + g.kd * (inputs.dtau_d - inputs.dtau_f)
        integral = self.integral + g.ki * self.h * e
        u = without_i + integral
        if abs(u) <= g.tau_limit or (u > 0.0) != (e > 0.0):
            self.integral = integral
        return without_i + self.integral

    def transfer(self, delta: float) -> float:
        if self.gains.ki > 0.0:
            self.integral += delta
            return 0.0
        return delta
