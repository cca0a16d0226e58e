"""Why the emulation differs from the paper: the explanation paragraphs of report.md.

Each paragraph explains a disagreement from the physics, with numbers computed from the runs'
metrics, from the parameters each run recorded (friction, noise, gains, the reference), from
the link stiffness fitted from its bag, or taken from a constant of the code: the tuning rule
(:mod:`ecat_arm_core.control.tuning`), the analysis (:mod:`ecat_arm_core.metrics`), the
paper's published values (:mod:`ecat_arm.analysis.bench.paper`). The loop physics they use:

- series stiffness of the actuator spring and the environment the link sees:
  ``K_s = Km·K_env/(Km + K_env)``;
- a pole pair ``(s − p1)(s − p2) = s² + 2ζω_n s + ω_n²``: ``ω_n = √(p1·p2)``,
  ``ζ = −(p1 + p2)/(2ω_n)``;
- the lag of ``ω_n²/(s² + 2ζω_n s + ω_n²)`` at frequency ``f``: its phase over ``2πf``,
  a quarter period exactly at ``2πf = ω_n`` whatever ``ζ``.
"""
from __future__ import annotations

import math
from collections.abc import Sequence

from ecat_arm.analysis.bench import paper
from ecat_arm.analysis.bench.documents import ByKeyDocument, Table2Document
from ecat_arm.analysis.bench.results import BENCHES, BenchResult, BenchRun
from ecat_arm_core import metrics
from ecat_arm_core.control import tuning

#: The environments of Table 1, by their key in table1.json.
ENVIRONMENTS = tuple(key for _, key in BENCHES['table1'])
#: What the hardware's ``environment.type`` is, in the text.
SURFACES = {'rigid': 'the rigid fixture', 'elastic': 'the foam', 'free': 'free space'}


# -- words --------------------------------------------------------------------------------------


def title(controller: str) -> str:
    """The controller's column title."""
    return paper.TITLES.get(controller, controller)


def titles(controllers: Sequence[str]) -> str:
    """Column titles separated by commas."""
    return ', '.join(title(c) for c in controllers)


def joint_label(name: str | None) -> str:
    """``joint4`` → ``joint 4``, as the paper writes it."""
    if not name:
        return 'the joint'
    return f'joint {name[5:]}' if name.startswith('joint') and name[5:].isdigit() else name


def minus(value: float) -> str:
    """``value`` with a typographic minus sign."""
    return f'{value:g}'.replace('-', '−')


def surface_label(run: BenchRun | None) -> str:
    """What the run's tool touches, in words (:data:`SURFACES`)."""
    kind = None if run is None else run.params.get('hardware', {}).get('environment.type')
    return SURFACES.get(str(kind), 'its surface')


def joint_number(run: BenchRun | None, name: str) -> float | None:
    """The experiment joint's hardware parameter ``name`` (``static_friction`` ...)."""
    if run is None or not run.joint:
        return None
    return run.number('hardware', f'{run.joint}.{name}')


def servo_number(run: BenchRun | None, name: str) -> float | None:
    """Parameter ``name`` of the experiment joint's torque servo."""
    return None if run is None or not run.joint else run.number(run.servo_node, name)


# -- loop physics -------------------------------------------------------------------------------


def series_stiffness(km: float, k_env: float) -> float:
    """``Km·K_env/(Km + K_env)`` [Nm/rad]: actuator spring and environment in series."""
    return km * k_env / (km + k_env)


def natural_frequency_and_damping(poles: tuple[complex, complex]) -> tuple[float, float]:
    """``(ω_n, ζ)`` of ``(s − p1)(s − p2) = s² + 2ζω_n s + ω_n²``."""
    p1, p2 = poles
    wn = math.sqrt((p1 * p2).real)
    return wn, -(p1 + p2).real / (2.0 * wn)


def second_order_lag(wn: float, zeta: float, frequency: float) -> float:
    """Time lag [s] of ``wn^2/(s^2 + 2 zeta wn s + wn^2)`` at ``frequency`` [Hz]."""
    w = 2.0 * math.pi * frequency
    return math.atan2(2.0 * zeta * wn * w, wn * wn - w * w) / w


def second_order_rise_time(wn: float, zeta: float) -> float:
    """10–90 % rise time [s] of ``wn^2/(s^2 + 2 zeta wn s + wn^2)``, by python-control's
    ``step_info`` (the convention of Table 1)."""
    import control
    loop = control.tf([wn * wn], [1.0, 2.0 * zeta * wn, wn * wn])
    return float(control.step_info(loop)['RiseTime'])


# -- Table 1 ------------------------------------------------------------------------------------


def table1_explanations(result: BenchResult, doc: ByKeyDocument,
                         flagged: set[str]) -> list[str]:
    """One paragraph per metric with a disagreement, the physics behind it, with numbers from
    the runs' own parameters and bags."""
    rigid = result.run('table1', 'rigid', 'pd_adrc') or result.run('table1')
    sigma = joint_number(rigid, 'sensor_noise')
    out: list[str] = []
    if 'ess_nm' in flagged:
        out.append(_ess_paragraph(result, doc, sigma))
    if 'rise_time_ms' in flagged or 'settling_time_ms' in flagged:
        out.append(_speed_paragraph(result, doc, sigma))
    if 'overshoot_pct' in flagged:
        out.append(_overshoot_paragraph(result, doc, rigid))
    return out


def _ess_paragraph(result: BenchResult, doc: ByKeyDocument, sigma: float | None) -> str:
    text = ('- **e_ss.** The emulated friction is a clean Coulomb + Stribeck model with a '
            'Karnopp stick band, the same at every motor angle: none of the real harmonic '
            'drive\'s position-dependent ripple, cogging or temperature drift, which no '
            'observer can learn faster than it changes. A law with integral action (the '
            'ESOs of PD-ADRC and ADRC, PID\'s integrator) removes a constant friction '
            'completely, so what is left on the sensed torque is mostly sensor noise')
    if sigma:
        floor = sigma * math.sqrt(2.0 / math.pi)
        text += (f': white noise of σ = {sigma:g} Nm alone has a mean |error| of '
                 f'σ·√(2/π) = {floor:.3f} Nm')
        shares = {env: ess / floor for env, v in doc.get('pd_adrc', {}).items()
                  if (ess := v.get('ess_nm')) is not None}
        if shares:
            text += ', and PD-ADRC\'s e_ss is ' + ', '.join(
                f'{share:.2f}× that floor ({env})' for env, share in shares.items())
    text += '.'
    dlr = result.run('table1', 'rigid', 'dlr') or result.run('table1', 'elastic', 'dlr')
    k_t, f_s = servo_number(dlr, 'dlr.k_t'), joint_number(dlr, 'static_friction')
    if dlr is not None and k_t is not None and f_s:
        dm, km = servo_number(dlr, 'dm_hat'), servo_number(dlr, 'km_hat')
        h = dlr.number('hardware', 'cycle_time')
        # the tuning rule's K_T = wn²·Dm/Km − 1, read back as a bandwidth in units of 1/h
        bandwidth = '' if not (dm and km and h) else \
            f' (natural frequency {math.sqrt((1.0 + k_t) * km / dm) * h:.2g}/h)'
        ess_paper = paper.TABLE1['dlr']['elastic']['ess_nm']
        text += (' DLR has no integral action: stiction holds the motor wherever the net '
                 f'torque (1 + K_T)·e stays below F_s, i.e. for |e| ≤ F_s/(1 + K_T) = '
                 f'{f_s / (1.0 + k_t):.2f} Nm with this tuning\'s K_T = {k_t:.1f}{bandwidth}; '
                 'where in that band the motor sticks depends on how it arrives (here '
                 + ', '.join(f'{v["ess_nm"]:.3f} Nm {env}' for env, v in
                             doc.get('dlr', {}).items() if v.get('ess_nm') is not None)
                 + f'). The paper\'s {ess_paper:g} Nm on the foam is outside that band for any '
                 f'K_T above F_s/{ess_paper:g} − 1 = '
                 f'{paper.STATIC_FRICTION_NM / ess_paper - 1.0:.1f}: its DLR gains were much '
                 'softer.')
    tdc = result.run('table1', 'elastic', 'tdc') or result.run('table1', 'rigid', 'tdc')
    m = servo_number(tdc, 'tdc.m')
    dm, km = joint_number(tdc, 'rotor_inertia'), joint_number(tdc, 'stiffness')
    if m and dm and km:
        text += (' TDC compensates with an estimate one cycle old (M·τ̈[k−1]) and its '
                 f'M = {m * km / dm:.2f}·Dm/Km is kept small because M/h² amplifies the '
                 'torque noise; in stiction the delayed estimate over- and under-compensates '
                 'in turn, a stick-slip limit cycle (the paper\'s saw-teeth) whose mean error '
                 'stays large.')
    return text


def _speed_paragraph(result: BenchResult, doc: ByKeyDocument, sigma: float | None) -> str:
    text = ('- **t_r, t_s.** Every law\'s gains here come from one tuning rule '
            '(docs/controllers.md): a few dimensionless knobs per law (a bandwidth in units of '
            '1/h, a damping or a ratio) chosen on these two experiments for the smallest '
            'weighted sum of settling time, steady-state error and overshoot in both '
            'environments with the same gains, not the paper\'s hand tuning; so the speeds '
            'differ from the paper\'s')
    faster: list[str] = []
    slower: list[str] = []
    for c in paper.CONTROLLERS:
        ours = doc.get(c, {}).get('rigid', {}).get('rise_time_ms')
        theirs = paper.table1_value(c, 'rigid', 'rise_time_ms')
        if ours is not None and theirs is not None:
            (faster if ours < theirs else slower).append(
                f'{title(c)} {ours:.0f} vs {theirs:.0f} ms')
    ways = ([f'more cautious (faster here, rigid t_r: {", ".join(faster)})'] if faster else []) \
        + ([f'more aggressive (slower here: {", ".join(slower)})'] if slower else [])
    if ways:
        text += ' wherever its gains were ' + ' or '.join(ways)
    text += '.'
    planned = result.planned('table1')
    low = None if planned is None else planned.number('reference', 'low')
    high = None if planned is None else planned.number('reference', 'high')
    percent = 100 * metrics.SETTLING_THRESHOLD
    text += f' The {percent:g} % band'
    if low is not None and high is not None:
        band = metrics.SETTLING_THRESHOLD * abs(high - low)
        text += f' of a {abs(high - low):g} Nm step is ±{band:g} Nm'
        if sigma:
            text += f', {band / sigma:.1f} σ of the sensor noise'
    never = [f'{title(c)} {env}' for c in result.controllers for env in ENVIRONMENTS
             if env in doc.get(c, {}) and doc[c][env].get('settling_time_ms') is None]
    text += (': a law whose error keeps cycling in stiction (the paper\'s TDC saw-teeth) or '
             'rings at a slow mode leaves it long after the step, which turns into a long or '
             'infinite t_s' + (f' (never settled here: {", ".join(never)})' if never else '')
             + '.')
    return text


def _overshoot_paragraph(result: BenchResult, doc: ByKeyDocument,
                         rigid: BenchRun | None) -> str:
    f_s, f_c, km = (joint_number(rigid, name) for name in
                    ('static_friction', 'coulomb_friction', 'stiffness'))
    k_env = {env: r.link_stiffness for env in ENVIRONMENTS
             for r in [result.run('table1', env, 'pd_adrc') or result.run('table1', env)]
             if r is not None and r.link_stiffness is not None}
    if not (km and f_c and f_s and k_env):
        return ('- **M_p.** In the arm the link moves against a finite environment stiffness '
                'that no law models.')
    percent = 100 * metrics.SETTLING_THRESHOLD
    overshooting, damped = [], []
    for c in result.controllers:
        rows = doc.get(c, {}).values()
        peaks = [v for row in rows if (v := row.get('overshoot_pct')) is not None]
        errors = [v for row in rows if (v := row.get('ess_nm')) is not None]
        if c == 'pd_adrc' or not peaks:
            continue
        if max(peaks) > percent:
            overshooting.append(f'{title(c)} {max(peaks):.1f} %')
        elif errors:
            damped.append(f'{title(c)} {max(errors):.2f} Nm')
    joint = joint_label(rigid.joint if rigid else None)
    text = (f'- **M_p.** In the arm, {joint} sees its environment through the tool, the '
            'contact and the braked joints: the slope of sensed torque over link angle in the '
            'bags is ' + ', '.join(
                f'{k:.0f} Nm/rad {env} ({k / km:.2f}·Km)' for env, k in k_env.items()) +
            ', so even the "rigid" fixture lets the link move and its inertia joins the '
            'motor\'s as a second mass, and the motor stops (its friction switching from '
            f'sliding {f_c:g} Nm to stiction up to {f_s:g} Nm) right at the torque peak.')
    if overshooting or damped:
        ways = ([f'keep an overshoot beyond the {percent:g} % band '
                 f'({", ".join(overshooting)})'] if overshooting else []) + (
            ['were slowed until they have none, at the cost of their steady-state error '
             f'({", ".join(damped)})'] if damped else [])
        text += (' The tuning rule prices overshoot: the laws that cannot be damped at both '
                 'stiffnesses with one set of gains ' + ' or '.join(ways) + '.')
    return text


# -- Fig. 11 ------------------------------------------------------------------------------------


def _tracking(doc: ByKeyDocument, controller: str, key: str, metric: str) -> float | None:
    return doc.get(controller, {}).get(key, {}).get(metric)


def harmonic_explanation(result: BenchResult, doc: ByKeyDocument) -> list[str]:
    """Where PD-ADRC does not track best: its torque loop on the foam, the lag that loop alone
    gives, and why DLR and TDC track as they do; nothing where PD-ADRC is best."""
    pd = result.run('harmonic', '1hz', 'pd_adrc') or result.run('harmonic', '0.1hz', 'pd_adrc')
    if pd is None or pd.link_stiffness is None:
        return []
    key = pd.case.key
    km, frequency = joint_number(pd, 'stiffness'), pd.number('reference', 'frequency')
    kp, kd, wc = (servo_number(pd, f'pd_adrc.{name}') for name in ('kp', 'kd', 'wc'))
    if not km or not frequency or kp is None or kd is None or wc is None:
        return []
    if paper.lowest({c: _tracking(doc, c, key, 'rms_nm') for c in doc}) == ['pd_adrc']:
        return []
    ks = series_stiffness(km, pd.link_stiffness)
    wn, zeta = natural_frequency_and_damping(tuning.pd_adrc_loop_poles(kp, kd, wc, ks))
    lag_ms = 1e3 * second_order_lag(wn, zeta, frequency)
    measured = _tracking(doc, 'pd_adrc', key, 'lag_ms')
    ks_hat = pd.number('reference', 'series_stiffness')
    text = ('Why PD-ADRC is not the best tracker here: on '
            f'{surface_label(pd)} {joint_label(pd.joint)} sees {pd.link_stiffness:.0f} Nm/rad '
            '(fitted from the bag), in series with '
            f'Km = {km:.0f} Nm/rad: K_s = {ks / km:.3f}·Km. With the velocity loop closed, '
            'PD-ADRC\'s torque loop is then s² + wc(1 + K_s·kd)s + K_s·wc·kp: '
            f'ω_n = {wn:.1f} rad/s, ζ = {zeta:.2f} (the tuning rule puts '
            f'ζ = {tuning.PD_ADRC_DAMPING:g} at both ends of its design range K_s = '
            f'{tuning.ALPHA_ELASTIC:g}…{tuning.ALPHA_RIGID:g}·Km, trading speed for no '
            f'overshoot), which without feed-forward lags a {frequency:g} Hz sine by '
            f'{lag_ms:.0f} ms'
            + (f'; with v_ff = τ̇_d/K̂_s (K̂_s = {ks_hat:g} Nm/rad) it measured '
               f'{measured:.0f} ms' if measured is not None and ks_hat else
               f' (measured: {measured:.0f} ms)' if measured is not None else '') + '.')
    lags = {c: lag for c in ('dlr', 'pid')
            if (lag := _tracking(doc, c, key, 'lag_ms')) is not None
            and measured is not None and lag < measured}
    if lags:
        text += (f' {" and ".join(title(c) for c in lags)} feed the desired torque straight '
                 'through (u = τ_d + …), so they lag less ('
                 + ', '.join(f'{title(c)} {lag:.0f} ms' for c, lag in lags.items()) + ').')
    rise_ms = 1e3 * second_order_rise_time(wn, zeta)
    rise_paper = paper.TABLE1['pd_adrc']['elastic']['rise_time_ms']
    if rise_paper >= rise_ms:
        text += (f' The paper\'s PD-ADRC rose in {rise_paper:g} ms on its foam, no faster than '
                 f'this loop (its rise time: {rise_ms:.0f} ms); a loop that slow lags a '
                 f'{frequency:g} Hz sine about as much, so its "almost the same as ADRC" at '
                 f'{frequency:g} Hz is not what this loop shape gives.')
    lines = ['', text]
    dlr = result.run('harmonic', key, 'dlr')
    k_t, f_c = servo_number(dlr, 'dlr.k_t'), joint_number(dlr, 'coulomb_friction')
    if k_t is not None and f_c:
        lines += ['', f'DLR tracks well here because the tuning rule gives it K_T = {k_t:.1f}: '
                  f'while the motor slides its friction error is F_c/(1 + K_T) = '
                  f'{f_c / (1.0 + k_t):.2f} Nm, where the paper\'s softer DLR showed "obvious '
                  'tracking errors".']
    lines += _tdc_lag_paragraph(result, doc, key)
    return lines


def _tdc_lag_paragraph(result: BenchResult, doc: ByKeyDocument, key: str) -> list[str]:
    tdc = result.run('harmonic', key, 'tdc')
    k_p, k_d = servo_number(tdc, 'tdc.k_p'), servo_number(tdc, 'tdc.k_d')
    frequency = None if tdc is None else tdc.number('reference', 'frequency')
    h = None if tdc is None else tdc.number('hardware', 'cycle_time')
    if not (k_p and k_d is not None and frequency and h):
        return []
    wn = math.sqrt(k_p)
    zeta = k_d / (2.0 * wn)
    measured = _tracking(doc, 'tdc', key, 'lag_ms')
    quarter = 2.0 * math.pi * frequency
    return ['', f'TDC\'s error dynamics have ω_n = √K_P = {wn:.0f} rad/s ({wn * h:.2g}/h) and '
            f'ζ = K_D/(2ω_n) = {zeta:.2f}, which alone lags a {frequency:g} Hz sine by '
            f'{1e3 * second_order_lag(wn, zeta, frequency):.0f} ms; the delayed friction '
            'estimate adds the rest'
            + (f' (measured: {measured:.0f} ms)' if measured is not None else '') +
            '. From the error dynamics alone, a quarter period '
            f'({1e3 / (4.0 * frequency):g} ms) takes ω_n = 2π·{frequency:g} Hz = '
            f'{quarter:.1f} rad/s, {quarter / wn:.2f} of this one.']


# -- Table 2 ------------------------------------------------------------------------------------


#: The laws whose model is the torque of a motor on its spring against a held link,
#: ``tau'' = (Km/Dm) u + f`` (ADRC's ESO, TDC's time-delay estimate).
TORQUE_MODEL_LAWS = ('tdc', 'adrc')


def table2_explanation(result: BenchResult, doc: Table2Document) -> str:
    """What the emulated polishing stroke leaves out of the paper's, and why the laws that
    lost the contact lost it."""
    run = result.run('table2', 'polishing', 'pd_adrc') or result.run('table2')
    stuck = paper.DLR_STUCK_JOINT
    f_s = None if run is None else run.number('hardware', f'{stuck}.static_friction')
    fzd = None if run is None else run.number('impedance', 'force.fz_desired')
    lost = [c for c in result.controllers if fzd is not None
            and (fz := doc.get(c, {}).get('fz_max_n')) is not None and fz > abs(fzd)]
    times = ' s and '.join(f'{t:g}' for t in paper.DLR_FORCE_DEVIATIONS_S)
    text = ('Why they differ: the emulated foam is a linear spring-damper ('
            + _contact_stiffness(run) + ') with a flat surface, and the impedance node knows '
            'the arm, the tool and the surface (x_e, k_e of eqs. 30–31) with the calibration '
            'errors of its defaults (docs/design.md §5); the real foam is nonlinear, hysteretic '
            'and uneven. The friction at the joints is the clean model of Table 1: the '
            f'paper\'s DLR force deviations around {times} s, {joint_label(stuck)} sticking for '
            f'{paper.DLR_STUCK_S:g} s at its reversal, need a stiction that DLR\'s '
            'proportional action cannot overcome'
            + (f' ({joint_label(stuck)} here: F_s = {f_s:g} Nm)' if f_s else '')
            + '; and the F/T sensor here has only white noise and a wheel modelled as a '
            'low-friction sphere, the paper\'s ATI sensor measured through a rubber wheel that '
            'rolls and bounces on the foam. Rankings follow from the same torque loop '
            'properties as in Table 1; a law whose F_z error exceeds |f_zd| itself did not '
            'hold the contact' + (f' (here: {titles(lost)})' if lost else '') + '.')
    held = [c for c in lost if c in TORQUE_MODEL_LAWS]
    others = [c for c in lost if c not in TORQUE_MODEL_LAWS]
    if held:
        text += ' ' + _held_link_model(run, held)
    if others:
        text += (f' {titles(others)}: with the gains the rule chose on {_other_actuators(run)}'
                 ' (other Dm, Km and a far softer environment through the arm) drift or '
                 'saturate — see the curves in the figure.')
    return text


def _held_link_model(run: BenchRun | None, laws: Sequence[str]) -> str:
    """Why a law modelling the torque against a held link loses a soft contact: the spring
    modes of the active joints with the link free, against the model's."""
    from ecat_arm_core.actuator import spring_mode
    from ecat_arm_core.calibration import link_inertias
    names = ' and '.join(title(c) for c in laws)
    text = (f'{names} model{"s" if len(laws) == 1 else ""} the torque of a motor on its '
            'spring against a held link, '
            'τ\'\' = (Km/Dm)·u + f, whose mode is √(Km/Dm); on the foam the links are all but '
            'free, and a free link of inertia J_l moves the spring mode to '
            '√(Km(1/Dm + 1/J_l))')
    modes = []
    if run is not None:
        start = run.params.get('hardware', {}).get('initial_positions')
        inertia = link_inertias(start)
        for joint in run.params.get('impedance', {}).get('active_joints') or []:
            dm = run.number('hardware', f'{joint}.rotor_inertia')
            km = run.number('hardware', f'{joint}.stiffness')
            if dm and km:
                jl = float(inertia[int(str(joint)[-1]) - 1])
                modes.append(f'{joint_label(str(joint))} {spring_mode(km, dm, jl):.0f} rad/s '
                             f'against {spring_mode(km, dm):.0f}')
    if modes:
        text += (': ' + ', '.join(modes) + ' (J_l from the arm\'s mass matrix at the start '
                 'pose, tool included)')
    return (text + '. The difference lands in f and changes faster than an estimate one cycle '
            'old follows (ADRC\'s ESO, TDC\'s second difference), so cancelling it feeds the '
            'spring\'s own restoring torque back with a lag (docs/controllers.md, "Polishing: '
            'the diagnosis").')


def _contact_stiffness(run: BenchRun | None) -> str:
    """``k_e`` as the hardware used it: its parameter, or for 0 the nominal of its type."""
    from ecat_arm_core import arm_world
    if run is None:
        return 'its nominal stiffness'
    k_e = run.number('hardware', 'environment.stiffness')
    if k_e:
        return f'k_e = {k_e:g} N/m'
    kind = run.params.get('hardware', {}).get('environment.type')
    nominal = arm_world.ENVIRONMENTS.get(str(kind))
    return 'its nominal stiffness' if nominal is None else \
        f'k_e = {nominal[0]:g} N/m, the nominal of its type'


def _other_actuators(run: BenchRun | None) -> str:
    """``<joint>'s steps, its loops on <joints>``: the impedance node's active joints whose
    actuator (Dm, Km) differs from the one of the torque-step experiments' joint."""
    from ecat_arm_core.config import load_experiment
    step_joint = load_experiment(BENCHES['table1'][0][0]).joint
    if run is None or not step_joint:
        return 'the torque steps, its loops on the other joints'

    def actuator(joint: str) -> tuple[float | None, float | None]:
        return (run.number('hardware', f'{joint}.rotor_inertia'),
                run.number('hardware', f'{joint}.stiffness'))
    active = run.params.get('impedance', {}).get('active_joints') or []
    others = [j for j in active if actuator(str(j)) != actuator(step_joint)]
    return (f'{joint_label(step_joint)}\'s steps, its loops on '
            + (' and '.join(joint_label(str(j)) for j in others) or 'the other joints'))
