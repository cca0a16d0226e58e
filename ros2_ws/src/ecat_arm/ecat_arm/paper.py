"""The paper's published numbers, to print next to the emulation's (never used as results).

Source: *Compliance Control for Robot Manipulation in Contact with a Varied Environment Based on
a New Joint Torque Controller*, §5.1 Table 1 (step response of joint 4, square wave, rigid
fixture = "high stiffness", foam = "low stiffness") and §5.2 Table 2 (impedance control,
polishing stroke on the foam). Keys and units are those of ``ecat-arm bench``'s JSON files:

- Table 1: ``rise_time_ms`` t_r [ms], ``overshoot_pct`` M_p [%], ``settling_time_ms`` t_s [ms]
  within the 2 % band (``math.inf`` where the paper prints ∞: the response never stays in the
  band), ``ess_nm`` e_ss [Nm];
- Table 2: maximum and mean absolute error of F_z [N], x [mm] and v_x [mm/s].

Where the extracted paper text is ambiguous the table is followed: PD-ADRC's elastic e_ss is
0.21 Nm in Table 1 (the text says 0.22), DLR's rigid e_ss 0.58 Nm. The paper has no PID
column; Fig. 11 (harmonic tracking) has no numbers, only the statements in
:data:`HARMONIC_STATEMENTS`.
"""
from __future__ import annotations

import math

#: The static friction of the paper's joint 4 actuator (§5.1: "about 22 Nm"), F_s [Nm].
STATIC_FRICTION_NM = 22.0

#: The paper's controllers, in Table 1's column order; bench keys (the ``controller`` names).
CONTROLLERS = ('tdc', 'dlr', 'adrc', 'pd_adrc')

#: Column titles as the paper prints them.
TITLES = {'tdc': 'TDC', 'dlr': 'DLR', 'adrc': 'ADRC', 'pd_adrc': 'PD-ADRC', 'pid': 'PID'}

#: Table 1: {controller: {"rigid" | "elastic": {metric: value}}}.
TABLE1: dict[str, dict[str, dict[str, float]]] = {
    'tdc': {
        'rigid': {'rise_time_ms': 346.0, 'overshoot_pct': 2.5, 'settling_time_ms': 617.0,
                  'ess_nm': 0.42},
        'elastic': {'rise_time_ms': 159.0, 'overshoot_pct': 6.0, 'settling_time_ms': math.inf,
                    'ess_nm': 2.42},
    },
    'dlr': {
        'rigid': {'rise_time_ms': 8.0, 'overshoot_pct': 5.3, 'settling_time_ms': 43.0,
                  'ess_nm': 0.58},
        'elastic': {'rise_time_ms': 42.0, 'overshoot_pct': 22.0, 'settling_time_ms': math.inf,
                    'ess_nm': 2.82},
    },
    'adrc': {
        'rigid': {'rise_time_ms': 30.0, 'overshoot_pct': 5.1, 'settling_time_ms': 78.0,
                  'ess_nm': 0.22},
        'elastic': {'rise_time_ms': 49.0, 'overshoot_pct': 26.0, 'settling_time_ms': 302.0,
                    'ess_nm': 0.69},
    },
    'pd_adrc': {
        'rigid': {'rise_time_ms': 142.0, 'overshoot_pct': 0.8, 'settling_time_ms': 203.0,
                  'ess_nm': 0.17},
        'elastic': {'rise_time_ms': 160.0, 'overshoot_pct': 6.0, 'settling_time_ms': 343.0,
                    'ess_nm': 0.21},
    },
}

#: Table 2: {controller: {metric: value}}.
TABLE2: dict[str, dict[str, float]] = {
    'tdc': {'fz_max_n': 37.10, 'x_max_mm': 4.97, 'vx_max_mms': 68.48,
            'fz_mean_n': 8.41, 'x_mean_mm': 1.48, 'vx_mean_mms': 14.47},
    'dlr': {'fz_max_n': 7.09, 'x_max_mm': 4.22, 'vx_max_mms': 6.80,
            'fz_mean_n': 1.30, 'x_mean_mm': 2.89, 'vx_mean_mms': 1.77},
    'adrc': {'fz_max_n': 8.71, 'x_max_mm': 1.04, 'vx_max_mms': 25.70,
             'fz_mean_n': 1.76, 'x_mean_mm': 0.40, 'vx_mean_mms': 5.46},
    'pd_adrc': {'fz_max_n': 2.18, 'x_max_mm': 1.39, 'vx_max_mms': 3.34,
                'fz_mean_n': 0.42, 'x_mean_mm': 0.92, 'vx_mean_mms': 0.70},
}

#: Fig. 11 (25 ± 20 Nm on the foam at 0.1 and 1 Hz): what the paper states, without numbers.
HARMONIC_STATEMENTS = (
    'DLR shows obvious tracking errors at both frequencies.',
    "TDC's lag approaches a quarter period (250 ms) at 1 Hz.",
    'ADRC and PD-ADRC track almost identically and much better than DLR and TDC.',
)
