"""What the impedance knows of the plant: the hardware's true values with stated calibration errors.

The impedance's dynamic model (D_hat, C_hat, g_hat of eq. 26) and its environment estimates
(x_e, k_e of eqs. 30-31) are parameters of its own (:mod:`ecat_arm_core.impedance`); nothing
copies them from the hardware's configuration. Their defaults are computed here from the
hardware's own defaults (``HARDWARE_PARAMETERS``, the URDF it loads, the tool it builds) times
``1 + error``, so each stated error stays true when a plant default changes:

=======================  =========================================  =========================
model quantity           true value (hardware default)              stated error
=======================  =========================================  =========================
link i mass, inertia     URDF link i                                e_i = +5, -5, +5, -5,
                                                                    +5, -5, +5 % (links 1-7)
tool mass, inertia       ``tool.mass``, the tool body of arm_world  +10 %
tool point, tool CoM     ``tool.*`` geometry                        exact
x_e (surface height)     the plate ``environment.gap`` below the    +0.2 mm (above the plate)
                         tool point at ``initial_positions``
k_e (contact stiffness)  the nominal of ``elastic`` (polishing)     +10 %
=======================  =========================================  =========================

Signs: the environment and tool errors each make the open-loop reference of eqs. (30-31) press
less than f_zd (x_e too high and k_e too stiff put z_r too shallow; a heavier tool in g_hat lifts
it), so they add instead of cancelling. The link errors alternate (a per-link identification
error, not the uniform scale that D and g would share). At the polishing posture the parts give
static F_z biases (eqs. 28, 30-31; the gravity errors Delta g*_z attenuated by k_e / (k_z + k_e))
of about -0.3 N (links), +0.2 N (tool), +0.3 N (x_e) and +0.5 N (k_e), positive meaning less
pressure: the open loop presses ~0.7 N too little.
"""
from __future__ import annotations

import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ecat_arm_core.arm_model import ArmModel
from ecat_arm_core.arm_world import (
    ENVIRONMENTS,
    SENSOR_JOINT,
    TOOL_LINK,
    ToolSpec,
    default_urdf,
    urdf_with_tool,
)
from ecat_arm_core.hardware import HARDWARE_PARAMETERS
from ecat_arm_core.parameters import Value, defaults

#: The environment the impedance's k_e and x_e describe: the polishing experiment's.
ENVIRONMENT = 'elastic'


@dataclass(frozen=True)
class CalibrationErrors:
    """Relative errors of the link masses/inertias (one per link) and of the tool mass/inertia,
    the height error of x_e (m) and the relative error of k_e."""

    link_mass: tuple[float, ...]
    tool_mass: float
    surface_height: float
    surface_stiffness: float


#: The defaults' errors (module docstring).
STATED_ERRORS = CalibrationErrors(link_mass=(0.05, -0.05, 0.05, -0.05, 0.05, -0.05, 0.05),
                                  tool_mass=0.10, surface_height=0.2e-3, surface_stiffness=0.10)
#: Perfect knowledge.
EXACT = CalibrationErrors(link_mass=(0.0,) * 7, tool_mass=0.0, surface_height=0.0,
                          surface_stiffness=0.0)


def _hardware() -> dict[str, Value]:
    return defaults(HARDWARE_PARAMETERS)


def hardware_tool() -> ToolSpec:
    """The hardware's default tool."""
    hw = _hardware()
    return ToolSpec(*(float(hw[f'tool.{name}'])
                      for name in ('flange_offset', 'length', 'wheel_radius', 'mass', 'friction')))


def _xyz(element: ET.Element | None) -> np.ndarray:
    assert element is not None
    return np.array([float(x) for x in element.get('xyz', '0 0 0').split()])


def tool_body(tool: ToolSpec) -> tuple[float, list[float], list[float]]:
    """Mass (kg), centre of mass (m, flange frame) and principal inertia (kg m^2, about the
    centre of mass) of the tool body exactly as arm_world builds it into the plant's URDF."""
    root = ET.fromstring(urdf_with_tool(str(_hardware()['urdf']) or default_urdf(), tool)[0])
    joint = next(e for e in root.iter('joint') if e.get('name') == SENSOR_JOINT)
    inertial = next(e for e in root.iter('link') if e.get('name') == TOOL_LINK).find('inertial')
    assert inertial is not None
    mass, inertia = inertial.find('mass'), inertial.find('inertia')
    assert mass is not None and inertia is not None
    # The sensor joint is a pure translation along the flange z (rpy 0), so the tool link's
    # axes are the flange's.
    com = _xyz(joint.find('origin')) + _xyz(inertial.find('origin'))
    return (float(mass.get('value', 'nan')), com.tolist(),
            [float(inertia.get(a, 'nan')) for a in ('ixx', 'iyy', 'izz')])


def surface_height() -> float:
    """True height (m, world z) of the plate's top: ``environment.gap`` below the tool point at
    the hardware's ``initial_positions`` (forward kinematics of the same URDF)."""
    hw = _hardware()
    model = ArmModel(str(hw['urdf']) or None, (0.0, 0.0, hardware_tool().tip_offset))
    tip, _ = model.tool_pose(np.array(hw['initial_positions'], dtype=float))
    return float(tip[2]) - float(hw['environment.gap'])


def surface_stiffness() -> float:
    """True contact stiffness (N/m) of the polishing environment."""
    configured = float(_hardware()['environment.stiffness'])
    nominal = ENVIRONMENTS[ENVIRONMENT]
    assert nominal is not None
    return configured or nominal[0]


def link_inertias(q: Sequence[float] | None = None) -> np.ndarray:
    """Per joint, the inertia (kg m^2) its link side moves with every other joint held: the
    diagonal of the plant's joint-space mass matrix (the URDF and the hardware's tool body,
    exact) at ``q`` (default: the hardware's ``initial_positions``)."""
    hw = _hardware()
    mass, com, inertia = tool_body(hardware_tool())
    model = ArmModel(str(hw['urdf']) or None, tool_mass=mass, tool_com=com, tool_inertia=inertia)
    position = np.asarray(hw['initial_positions'] if q is None else q, dtype=float)
    return np.diag(model.mass_matrix(position)).copy()


def impedance_knowledge(errors: CalibrationErrors = STATED_ERRORS) -> dict[str, Value]:
    """The impedance parameters that describe the plant (names of IMPEDANCE_PARAMETERS): the
    hardware's defaults carrying ``errors`` (``EXACT``: perfect knowledge)."""
    tool = hardware_tool()
    mass, com, inertia = tool_body(tool)
    scale = 1.0 + errors.tool_mass
    return {
        'link_mass_error': list(errors.link_mass),
        'tool_offset': [0.0, 0.0, tool.tip_offset],
        'tool_mass': mass * scale,
        'tool_com': com,
        'tool_inertia': [i * scale for i in inertia],
        'surface.height': surface_height() + errors.surface_height,
        'surface.stiffness': surface_stiffness() * (1.0 + errors.surface_stiffness),
    }
