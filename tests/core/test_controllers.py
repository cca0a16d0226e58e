"""The five torque laws: their equations on given inputs, and their closed loops on the rig."""
from __future__ import annotations

import math

import numpy as np
import pytest

from ecat_arm_core.actuator import ACTUATORS
from ecat_arm_core.control.controllers import (
    Adrc,
    AdrcGains,
    Dlr,
    DlrGains,
    PdAdrc,
    PdAdrcGains,
    Pid,
    PidGains,
    ServoInputs,
    Tdc,
    TdcGains,
)
from ecat_arm_core.control.servo import TorqueServo
from ecat_arm_core.control.tuning import (
    ALPHA_ELASTIC,
    ALPHA_RIGID,
    PD_ADRC_BANDWIDTH,
    PD_ADRC_DAMPING,
    PlantKnowledge,
    default_gains,
    pd_adrc_gains,
    pd_adrc_loop_poles,
)
from ecat_arm_core.single_joint import SingleJointRig

H = 1e-3
J4 = ACTUATORS['joint4']
PLANT = PlantKnowledge(J4.rotor_inertia, J4.stiffness, J4.tau_max, H)


def inputs(**kw: float) -> ServoInputs:
    base = dict(tau=10.0, tau_f=9.5, dtau_f=20.0, ddtau_f=300.0, v_m=0.1, tau_d=12.0,
                dtau_d=0.0, ddtau_d=0.0, v_ff=0.0, u_applied=11.0, u_prev=11.0)
    base.update(kw)
    return ServoInputs(**base)


# ------------------------------------------------------------------------------ the equations
def test_dlr_law():
    law = Dlr(DlrGains(k_t=4.0, d_s=0.01), H)
    # tau_d + k_t (tau_d - tau) - d_s tau' = 12 + 4*2 - 0.2
    assert law.update(inputs()) == pytest.approx(19.8, rel=1e-12)


def test_tdc_law_is_incremental_on_the_last_command_and_uses_the_second_difference():
    law = Tdc(TdcGains(m=1e-4, k_p=900.0, k_d=60.0), H)
    law.reset(inputs(tau=10.0))
    law.update(inputs(tau=10.0, u_applied=11.0))
    # Under delay the torque actual (9) lags the last command (11): the in-flight increment
    # cancels a[k], the law continues from u[k-1].
    u = law.update(inputs(tau=10.002, u_applied=9.0, u_prev=11.0))
    accel_prev = (10.002 - 2 * 10.0 + 10.0) / H ** 2  # 2000 Nm/s^2
    desired = 60.0 * (0.0 - 20.0) + 900.0 * (12.0 - 10.002)
    assert u == pytest.approx(11.0 + 1e-4 * (desired - accel_prev), rel=1e-12)


def test_pd_adrc_inner_loop_places_velocity_pole_at_wc():
    """Ideal plant v' = f + u/Dm with an unknown constant f: v follows v_d with pole -wc."""
    dm, wc, f = 1.8, 40.0, -25.0
    law = PdAdrc(PdAdrcGains(kp=0.0, kd=0.0, w0=800.0, wc=wc, dm_hat=dm, use_vff=True), H)
    law.reset(inputs(v_m=0.0, u_applied=0.0))
    v, u = 0.0, 0.0
    velocity = []
    for _ in range(400):
        u = law.update(inputs(v_m=v, v_ff=1.0, u_applied=u, tau_d=0.0, tau_f=0.0, dtau_f=0.0))
        v += H * (f + u / dm)
        velocity.append(v)
    velocity = np.array(velocity)
    assert velocity[-1] == pytest.approx(1.0, abs=1e-6)  # disturbance rejected
    t63 = (np.argmax(velocity > 1 - math.exp(-1)) + 1) * H
    assert t63 == pytest.approx(1.0 / wc, rel=0.1)  # kAP = wc*Dm puts the pole at -wc


def test_adrc_gives_a_double_pole_at_wc_on_a_double_integrator():
    """tau'' = f + b0 u: step response 1 - (1 + wc t) exp(-wc t)."""
    dm, km, wc = 1.8, 1.2e4, 50.0
    law = Adrc(AdrcGains(w0=10 * wc, wc=wc, dm_hat=dm, km_hat=km), H)
    law.reset(inputs(tau=0.0, dtau_f=0.0, u_applied=0.0))
    b0 = km / dm
    tau = dtau = u = 0.0
    response = []
    for _ in range(300):
        u = law.update(inputs(tau=tau, tau_d=1.0, u_applied=u))
        acc = 30.0 + b0 * u  # with a constant disturbance
        tau += H * dtau + 0.5 * H * H * acc
        dtau += H * acc
        response.append(tau)
    t = (np.arange(300) + 1) * H
    ideal = 1 - (1 + wc * t) * np.exp(-wc * t)
    assert np.max(np.abs(np.array(response) - ideal)) < 0.05
    assert response[-1] == pytest.approx(1.0, abs=1e-3)


def test_pid_integrates_and_freezes_when_saturated():
    law = Pid(PidGains(kp=2.0, ki=100.0, kd=0.0, tau_limit=50.0), H)
    law.reset(inputs())
    u1 = law.update(inputs(tau=10.0, tau_d=12.0))
    assert u1 == pytest.approx(12.0 + 2 * 2.0 + 100.0 * H * 2.0, rel=1e-12)
    frozen = law.integral
    for _ in range(1000):  # 40 + 2*40 > 50: saturated in the direction of the error
        assert law.update(inputs(tau=0.0, tau_d=40.0)) > 50.0
    assert law.integral == frozen  # unfrozen it would have grown by 1000*0.1*40
    # Bumpless transfer goes into the integrator.
    assert law.transfer(3.0) == 0.0
    assert law.integral == pytest.approx(frozen + 3.0)
    # Error reversed: integration resumes.
    law.update(inputs(tau=60.0, tau_d=40.0))
    assert law.integral == pytest.approx(frozen + 3.0 - 100.0 * H * 20.0)


# -------------------------------------------------------------------------- closed loops
def closed_loop(controller, overrides=None, *, braked=True, friction=True, noise=None,
                levels=(5.0, 25.0), period=None, step_at=0.05, duration=1.0, seed=0):
    rig = SingleJointRig(J4, braked=braked, friction=friction, sensor_noise=noise, seed=seed)
    params = default_gains(PLANT)
    params['controller'] = controller
    params.update(overrides or {})
    servo = TorqueServo(params, H)
    lo, hi = levels
    rig.reset(lo)
    servo.reset(lo, 0.0, lo)
    if period is None:
        def reference(t):
            return hi if t >= step_at else lo
    else:
        def reference(t):
            return lo if t < step_at or ((t - step_at) % period) >= period / 2 else hi
    return rig.run(lambda tau, vm, tau_d: servo.step(tau, vm, tau_d), reference, duration)


def test_dlr_braked_natural_frequency_is_sqrt_km_one_plus_kt_over_dm():
    k_t = 3.0
    out = closed_loop('dlr', {'dlr.k_t': k_t, 'dlr.d_s': 0.0}, friction=False, noise=0.0,
                      levels=(5.0, 6.0), duration=0.4)
    y, t = out['tau'] - 6.0, out['t']
    peaks = [k for k in range(60, len(y) - 1) if y[k] > y[k - 1] and y[k] >= y[k + 1] and y[k] > 0]
    w_d = 2 * math.pi / np.mean(np.diff(t[peaks[:6]]))
    decrement = math.log(y[peaks[0]] / y[peaks[5]]) / 5
    zeta = decrement / math.hypot(2 * math.pi, decrement)
    w_n = w_d / math.sqrt(1 - zeta ** 2)
    assert w_n == pytest.approx(math.sqrt(J4.stiffness * (1 + k_t) / J4.rotor_inertia), rel=0.05)


@pytest.mark.parametrize('fraction, stable', [(0.8, True), (1.2, False)])
def test_tdc_is_stable_only_below_twice_dm_over_km(fraction, stable):
    bound = 2 * J4.rotor_inertia / J4.stiffness
    out = closed_loop('tdc', {'tdc.m': fraction * bound}, friction=False, noise=0.0,
                      levels=(5.0, 6.0), duration=1.0)
    tail_error = np.max(np.abs(out['tau'][-200:] - 6.0))
    if stable:
        assert tail_error < 1e-3
    else:
        assert tail_error > 1.0 and np.max(np.abs(out['u'])) == pytest.approx(J4.tau_max)


def _loop_poles(g: dict, series_stiffness: float) -> tuple[complex, complex]:
    return pd_adrc_loop_poles(g['pd_adrc.kp'], g['pd_adrc.kd'], g['pd_adrc.wc'],
                              series_stiffness)


def _natural_frequency_and_damping(poles: tuple[complex, complex]) -> tuple[float, float]:
    wn = math.sqrt(abs(poles[0] * poles[1]))
    return wn, -(poles[0] + poles[1]).real / (2.0 * wn)


def test_pd_adrc_rule_gives_the_same_damping_at_both_ends_of_the_stiffness_range():
    g = pd_adrc_gains(PLANT)
    wn_r, zeta_r = _natural_frequency_and_damping(
        _loop_poles(g, ALPHA_RIGID * PLANT.km))
    wn_e, zeta_e = _natural_frequency_and_damping(
        _loop_poles(g, ALPHA_ELASTIC * PLANT.km))
    assert wn_r == pytest.approx(PD_ADRC_BANDWIDTH / H, rel=1e-9)
    assert zeta_r == pytest.approx(PD_ADRC_DAMPING, rel=1e-9)
    assert zeta_e == pytest.approx(PD_ADRC_DAMPING, rel=1e-9)
    assert wn_e == pytest.approx(wn_r * math.sqrt(ALPHA_ELASTIC / ALPHA_RIGID), rel=1e-9)
    # In between the damping dips, to 0.773 zeta over the range [0.05, 1] (at its geometric
    # middle), whatever the knobs.
    for alpha in np.geomspace(ALPHA_ELASTIC, ALPHA_RIGID, 40):
        _, zeta = _natural_frequency_and_damping(
            _loop_poles(g, alpha * PLANT.km))
        assert zeta > 0.77 * PD_ADRC_DAMPING
    with pytest.raises(ValueError, match='alpha_e < alpha_r'):
        pd_adrc_gains(PLANT, alpha_r=0.05, alpha_e=0.1)


def _rise_time(t: np.ndarray, y: np.ndarray, y0: float, y1: float) -> float:
    return float(t[np.argmax(y > y0 + 0.9 * (y1 - y0))] - t[np.argmax(y > y0 + 0.1 * (y1 - y0))])


@pytest.mark.parametrize('alpha', [0.37, 0.057], ids=['rigid', 'elastic'])
def test_pd_adrc_rise_time_on_the_rig_matches_the_quasi_static_design(alpha):
    """The rig's link on a spring of K_e = alpha/(1 - alpha) Km (series stiffness alpha*Km:
    the arm's fixture and its foam, inside the design range), frictionless and noise-free:
    the 10-90 % rise time is the continuous design's, lengthened by less than 60 % by the
    sampled loop's delays (ZOH, TD, ESO: about 2.5 h)."""
    g = pd_adrc_gains(PLANT)
    k_e = alpha / (1.0 - alpha) * PLANT.km
    rig = SingleJointRig(J4, braked=False, friction=False, sensor_noise=0.0,
                         link_inertia=0.05, env_stiffness=k_e, env_damping=0.0)
    servo = TorqueServo({**default_gains(PLANT), 'controller': 'pd_adrc'}, H)
    rig.reset(5.0)
    servo.reset(5.0, 0.0, 5.0)
    out = rig.run(lambda tau, vm, tau_d: servo.step(tau, vm, tau_d), lambda t: 25.0, 0.5)
    measured = _rise_time(out['t'], out['tau'], 5.0, 25.0)
    p1, p2 = _loop_poles(g, alpha * PLANT.km)
    t = np.arange(0.0, 0.5, 1e-5)
    # Step response of the two-pole loop (real or complex pair).
    ideal = (1.0 - (p2 * np.exp(p1 * t) - p1 * np.exp(p2 * t)) / (p2 - p1)).real
    design = _rise_time(t, ideal, 0.0, 1.0)
    assert design < measured < 1.6 * design
    # Overshoot no more than the design's (zeta dips to 0.77 zeta inside the range) + 3 %.
    assert np.max(out['tau']) < 5.0 + 20.0 * (np.max(ideal) + 0.03)


def _tail_errors(out, step_at, period, steps):
    """Mean |tau - tau_d| over the last 30 % of each half period (the settled tail)."""
    t = out['t']
    errors = []
    for i in range(steps):
        start = step_at + i * period / 2
        tail = (t >= start + 0.7 * period / 2) & (t < start + period / 2)
        errors.append(np.mean(np.abs(out['tau'][tail] - out['tau_d'][tail])))
    return errors


@pytest.mark.parametrize('braked', [True, False], ids=['braked', 'elastic'])
def test_pd_adrc_steady_error_with_22nm_stiction_below_one_percent(braked):
    period = 1.0
    out = closed_loop('pd_adrc', braked=braked, period=period, step_at=0.05, duration=2.05)
    errors = _tail_errors(out, 0.05, period, 4)
    assert max(errors) < 0.01 * J4.static_friction  # 0.22 Nm
    # ...with the friction really there: open loop (u = tau_d) the motor sticks far off.
    rig = SingleJointRig(J4, braked=braked, sensor_noise=0.0)
    rig.reset(5.0)
    open_loop = rig.run(lambda tau, vm, tau_d: tau_d, lambda t: 25.0, 0.5)
    assert abs(open_loop['tau'][-1] - 25.0) > 5.0


# ---------------------------------------------------- every term of every law, on one sample
def test_pd_adrc_output_term_by_term():
    from ecat_arm_core.control.observers import ExtendedStateObserver
    g = PdAdrcGains(kp=0.05, kd=0.002, w0=300.0, wc=40.0, dm_hat=1.8, use_vff=True)
    law = PdAdrc(g, H)
    law.reset(inputs(v_m=0.2, u_applied=7.0))
    twin = ExtendedStateObserver(1, 300.0, 1.0 / 1.8, H)
    twin.reset(0.2, -7.0 / 1.8)
    assert law.eso.z == pytest.approx(twin.z, rel=1e-15)
    x = inputs(v_m=0.25, tau_d=12.0, tau_f=9.5, dtau_d=30.0, dtau_f=20.0, v_ff=0.3,
               u_applied=8.0)
    z1, z2 = twin.update(0.25, 8.0)
    v_d = 0.05 * (12.0 - 9.5) + 0.002 * (30.0 - 20.0) + 0.3
    assert law.update(x) == pytest.approx(40.0 * 1.8 * (v_d - z1) - z2 * 1.8, rel=1e-12)
    no_vff = PdAdrc(PdAdrcGains(0.05, 0.002, 300.0, 40.0, 1.8, use_vff=False), H)
    no_vff.reset(inputs(v_m=0.2, u_applied=7.0))
    assert no_vff.update(x) == pytest.approx(40.0 * 1.8 * (v_d - 0.3 - z1) - z2 * 1.8,
                                             rel=1e-12)
    assert law.transfer(2.5) == 2.5 and law.name == 'pd_adrc'


def test_pd_adrc_and_adrc_retune_their_observer_at_the_next_update_with_its_torque():
    from ecat_arm_core.control.observers import ExtendedStateObserver
    for law, order, b0_new in (
            (PdAdrc(PdAdrcGains(0.05, 0.0, 300.0, 40.0, 1.8), H), 1, 1.0 / 3.6),
            (Adrc(AdrcGains(w0=400.0, wc=50.0, dm_hat=1.8, km_hat=1.2e4), H), 2,
             1.2e4 / 3.6)):
        law.reset(inputs(u_applied=5.0))
        law.update(inputs(u_applied=5.0))
        twin = ExtendedStateObserver(order, law.eso.w0, law.eso.b0, H)
        twin.z = list(law.eso.z)
        if order == 1:
            law.set_gains(PdAdrcGains(0.05, 0.0, 500.0, 40.0, 3.6))
        else:
            law.set_gains(AdrcGains(w0=500.0, wc=50.0, dm_hat=3.6, km_hat=1.2e4))
        assert law.eso.w0 != 500.0  # not before the next update
        twin.set_gains(500.0, b0_new, 6.0)
        twin.update(inputs().v_m if order == 1 else inputs().tau, 6.0)
        law.update(inputs(u_applied=6.0))
        assert law.eso.z == pytest.approx(twin.z, rel=1e-12)
        assert (law.eso.w0, law.eso.b0) == (500.0, pytest.approx(b0_new, rel=1e-15))
        law.update(inputs(u_applied=6.0))  # retuned once only
        assert law.eso.b0 == pytest.approx(b0_new, rel=1e-15)


def test_adrc_output_term_by_term():
    from ecat_arm_core.control.observers import ExtendedStateObserver
    law = Adrc(AdrcGains(w0=400.0, wc=50.0, dm_hat=1.8, km_hat=1.2e4), H)
    b0 = 1.2e4 / 1.8
    law.reset(inputs(tau=10.0, dtau_f=20.0, u_applied=11.0))
    twin = ExtendedStateObserver(2, 400.0, b0, H)
    twin.reset(10.0, 20.0, -b0 * 11.0)
    assert law.eso.z == pytest.approx(twin.z, rel=1e-15)
    x = inputs(tau=10.1, tau_d=12.0, dtau_d=5.0, ddtau_d=70.0, u_applied=12.0)
    z1, z2, z3 = twin.update(10.1, 12.0)
    expected = (2500.0 * (12.0 - z1) + 100.0 * (5.0 - z2) + 70.0 - z3) / b0
    assert law.update(x) == pytest.approx(expected, rel=1e-12)
    assert law.transfer(-1.5) == -1.5 and law.name == 'adrc'


def test_dlr_tdc_and_pid_use_the_reference_derivatives():
    x = inputs(tau=10.0, tau_d=12.0, dtau_d=30.0, ddtau_d=400.0, dtau_f=20.0, u_prev=11.0)
    dlr = Dlr(DlrGains(k_t=4.0, d_s=0.01), H)
    assert dlr.update(x) == pytest.approx(12.0 + 4.0 * 2.0 + 0.01 * (30.0 - 20.0), rel=1e-12)
    dlr.set_gains(DlrGains(k_t=1.0, d_s=0.0))
    assert dlr.update(x) == pytest.approx(14.0, rel=1e-12) and dlr.transfer(0.7) == 0.7
    tdc = Tdc(TdcGains(m=1e-4, k_p=900.0, k_d=60.0), H)
    tdc.reset(inputs(tau=10.0))
    desired = 400.0 + 60.0 * (30.0 - 20.0) + 900.0 * (12.0 - 10.0)
    assert tdc.update(x) == pytest.approx(11.0 + 1e-4 * desired, rel=1e-12)
    tdc.set_gains(TdcGains(m=2e-4, k_p=0.0, k_d=0.0))
    # tau two samples back is still 10 (reset), one back 10: second difference 0.
    assert tdc.update(x) == pytest.approx(11.0 + 2e-4 * 400.0, rel=1e-12)
    assert tdc.transfer(5.0) == 0.0 and tdc.name == 'tdc'
    pid = Pid(PidGains(kp=2.0, ki=0.0, kd=0.01, tau_limit=100.0), H)
    pid.reset(x)
    assert pid.update(x) == pytest.approx(12.0 + 2.0 * 2.0 + 0.01 * (30.0 - 20.0), rel=1e-12)
    assert pid.transfer(3.0) == 3.0  # no integrator to absorb it (ki = 0)
    pid.set_gains(PidGains(kp=2.0, ki=50.0, kd=0.0, tau_limit=100.0))
    assert pid.update(x) == pytest.approx(12.0 + 4.0 + 50.0 * H * 2.0, rel=1e-12)
    pid.reset(x)
    assert pid.integral == 0.0


def test_pid_integrates_at_the_limit_and_when_the_error_pulls_back():
    pid = Pid(PidGains(kp=0.0, ki=1000.0, kd=0.0, tau_limit=13.0), H)
    pid.reset(inputs())
    # u = tau_d + I = 12 + 1 = 13: exactly at the limit, still integrating.
    assert pid.update(inputs(tau=11.0, tau_d=12.0)) == pytest.approx(13.0)
    assert pid.integral == pytest.approx(1.0)
    assert pid.update(inputs(tau=11.0, tau_d=12.0)) == pytest.approx(13.0)  # frozen beyond
    assert pid.integral == pytest.approx(1.0)
    # Negative error while saturated high: integration resumes (it pulls the output back).
    pid2 = Pid(PidGains(kp=0.0, ki=1000.0, kd=0.0, tau_limit=5.0), H)
    pid2.reset(inputs())
    assert pid2.update(inputs(tau=13.0, tau_d=12.0)) == pytest.approx(11.0)
    assert pid2.integral == pytest.approx(-1.0)
    # Saturated low with a negative error: frozen.
    pid3 = Pid(PidGains(kp=0.0, ki=1000.0, kd=0.0, tau_limit=5.0), H)
    pid3.reset(inputs())
    assert pid3.update(inputs(tau=-9.0, tau_d=-10.0)) == pytest.approx(-10.0)
    assert pid3.integral == 0.0


@pytest.mark.parametrize('make, message', [
    (lambda: PdAdrc(PdAdrcGains(-0.1, 0.0, 300.0, 40.0, 1.8), H),
     r'^pd_adrc\.kp must be finite and >= 0, got -0\.1$'),
    (lambda: PdAdrc(PdAdrcGains(0.1, math.nan, 300.0, 40.0, 1.8), H),
     r'^pd_adrc\.kd must be finite and >= 0, got nan$'),
    (lambda: PdAdrc(PdAdrcGains(0.1, 0.0, 300.0, -1.0, 1.8), H),
     r'^pd_adrc\.wc must be finite and >= 0, got -1\.0$'),
    (lambda: PdAdrc(PdAdrcGains(0.1, 0.0, 0.0, 40.0, 1.8), H), r'^pd_adrc\.w0 must be > 0, '
                                                               r'got 0\.0$'),
    (lambda: PdAdrc(PdAdrcGains(0.1, 0.0, 300.0, 40.0, 0.0), H), r'^dm_hat must be > 0, '
                                                                 r'got 0\.0$'),
    (lambda: Adrc(AdrcGains(0.0, 50.0, 1.8, 1.2e4), H), r'^adrc\.w0 must be > 0, got 0\.0$'),
    (lambda: Adrc(AdrcGains(400.0, -50.0, 1.8, 1.2e4), H), r'^adrc\.wc must be finite and '
                                                           r'>= 0, got -50\.0$'),
    (lambda: Adrc(AdrcGains(400.0, 50.0, math.inf, 1.2e4), H), r'^dm_hat must be > 0, got inf$'),
    (lambda: Adrc(AdrcGains(400.0, 50.0, 1.8, 0.0), H), r'^km_hat must be > 0, got 0\.0$'),
    (lambda: Dlr(DlrGains(-1.0, 0.0), H), r'^dlr\.k_t must be finite and >= 0, got -1\.0$'),
    (lambda: Dlr(DlrGains(1.0, math.inf), H), r'^dlr\.d_s must be finite and >= 0, got inf$'),
    (lambda: Tdc(TdcGains(0.0, 1.0, 1.0), H), r'^tdc\.m must be > 0, got 0\.0$'),
    (lambda: Tdc(TdcGains(1e-4, -1.0, 1.0), H), r'^tdc\.k_p must be finite and >= 0, got -1\.0$'),
    (lambda: Tdc(TdcGains(1e-4, 1.0, -1.0), H), r'^tdc\.k_d must be finite and >= 0, got -1\.0$'),
    (lambda: Pid(PidGains(-1.0, 0.0, 0.0, 10.0), H), r'^pid\.kp must be finite and >= 0, '
                                                     r'got -1\.0$'),
    (lambda: Pid(PidGains(1.0, -1.0, 0.0, 10.0), H), r'^pid\.ki must be finite and >= 0, '
                                                     r'got -1\.0$'),
    (lambda: Pid(PidGains(1.0, 0.0, -1.0, 10.0), H), r'^pid\.kd must be finite and >= 0, '
                                                     r'got -1\.0$'),
    (lambda: Pid(PidGains(1.0, 0.0, 0.0, 0.0), H), r'^tau_limit must be > 0, got 0\.0$'),
])
def test_bad_gains_are_refused_with_the_exact_reason(make, message):
    with pytest.raises(ValueError, match=message):
        make()


def test_zero_gains_are_allowed_and_set_gains_checks_too():
    PdAdrc(PdAdrcGains(0.0, 0.0, 1.0, 0.0, 1.0), H)
    Adrc(AdrcGains(1.0, 0.0, 1.0, 1.0), H)
    Tdc(TdcGains(1e-6, 0.0, 0.0), H)
    pid = Pid(PidGains(0.0, 0.0, 0.0, 1e-3), H)
    for law, bad in ((pid, PidGains(-1.0, 0.0, 0.0, 1.0)), (Dlr(DlrGains(0.0, 0.0), H),
                                                           DlrGains(-1.0, 0.0)),
                     (Tdc(TdcGains(1e-4, 0.0, 0.0), H), TdcGains(-1.0, 0.0, 0.0))):
        before = law.gains
        with pytest.raises(ValueError, match='must be'):
            law.set_gains(bad)
        assert law.gains == before


def test_laws_used_without_a_reset_start_from_zero_states():
    pid = Pid(PidGains(kp=0.0, ki=100.0, kd=0.0, tau_limit=100.0), H)
    assert pid.integral == 0.0
    assert pid.update(inputs(tau=10.0, tau_d=12.0)) == pytest.approx(12.0 + 100.0 * H * 2.0)
    tdc = Tdc(TdcGains(m=1e-6, k_p=0.0, k_d=0.0), H)
    # tau one and two samples back start at 0: second difference tau / h^2.
    assert tdc.update(inputs(tau=1e-3, u_prev=5.0)) == pytest.approx(5.0 - 1e-6 * 1e-3 / H ** 2)


def test_pid_small_integral_gain_absorbs_the_transfer_and_freezes_beyond_a_small_limit():
    pid = Pid(PidGains(kp=0.0, ki=0.5, kd=0.0, tau_limit=100.0), H)
    assert pid.transfer(2.0) == 0.0 and pid.integral == 2.0
    # A limit below 1 Nm: u = 0.8 > 0.5 with a positive error is saturated: frozen.
    low = Pid(PidGains(kp=0.0, ki=100.0, kd=0.0, tau_limit=0.5), H)
    low.reset(inputs())
    assert low.update(inputs(tau=0.0, tau_d=0.6)) == pytest.approx(0.6)
    assert low.integral == 0.0


def test_adrc_refuses_a_zero_inertia_estimate_before_building_its_observer():
    with pytest.raises(ValueError, match=r'^dm_hat must be > 0, got 0\.0$'):
        Adrc(AdrcGains(400.0, 50.0, 0.0, 1.2e4), H)
