"""The controller registry, and the README's how-to for adding a controller followed literally.

The toy law is not written here: the two Python blocks of README.md "Adding your own controller"
are executed as the how-to says, the first into ``controllers.py``, the second into
``registry.py`` (importing the first's classes). Change the README and this test runs the new
text.
"""
from __future__ import annotations

import math
import re
import textwrap
from pathlib import Path

import pytest

from ecat_arm_core.control import controllers, registry
from ecat_arm_core.control.registry import CONTROLLERS, ControllerEntry, register
from ecat_arm_core.control.servo import TorqueServo, servo_parameters
from ecat_arm_core.parameters import ParamSpec

README = Path(__file__).resolve().parents[2] / 'README.md'
H = 1e-3


def _howto_blocks() -> list[str]:
    text = README.read_text()
    section = text[text.index('**A controller.**'):text.index('**A plant.**')]
    return [textwrap.dedent(block) for block in
            re.findall(r'^ *```python\n(.*?)^ *```$', section, re.DOTALL | re.MULTILINE)]


@pytest.fixture(scope='module')
def toy():
    """The README's law, added by its two blocks; unregistered afterwards."""
    law_block, registration_block = _howto_blocks()
    in_controllers = dict(vars(controllers))
    exec(law_block, in_controllers)
    in_registry = dict(vars(registry))
    in_registry.update(P=in_controllers['P'], PGains=in_controllers['PGains'])
    exec(registration_block, in_registry)
    yield in_controllers
    del CONTROLLERS['p']


def _servo(**params):
    return TorqueServo({'joint': 'joint4', 'controller': 'p', **params}, H)


def test_the_readme_has_the_two_blocks_of_the_howto():
    law, registration = _howto_blocks()
    assert 'class P:' in law and 'def set_gains' in law and 'def check' in law
    assert 'register(ControllerEntry(' in registration


def test_the_registered_law_is_a_controller_choice_with_its_parameters(toy):
    specs = {s.name: s for s in servo_parameters()}
    assert specs['controller'].choices == ('pd_adrc', 'adrc', 'dlr', 'tdc', 'pid', 'p')
    assert specs['p.kp'].default == 5.0 and (specs['p.kp'].low, specs['p.kp'].high) == (0, 100)
    with pytest.raises(ValueError, match='p.kp must be finite and >= 0'):
        toy['PGains'](-1.0).check()


def test_the_toy_law_runs_and_blends_in_from_the_sensed_torque(toy):
    servo = _servo()
    decay = math.exp(-H / 0.02)  # blend_time 20 ms
    # First step: continue from the sensed torque 10; the law says 12 + 5*(12 - 10) = 22.
    outputs = [servo.step(10.0, 0.0, 12.0) for _ in range(30)]
    assert outputs[0] == 10.0
    for n, u in enumerate(outputs):
        assert u == pytest.approx(22.0 - 12.0 * decay ** n, rel=1e-12)


def test_a_live_gain_change_retunes_the_same_law_without_a_bump(toy):
    servo = _servo()
    for _ in range(200):
        before = servo.step(10.0, 0.0, 12.0)
    law = servo.controller
    with pytest.raises(ValueError, match='below its range'):
        servo.set_params({'p.kp': -1.0})
    servo.set_params({'p.kp': 8.0})
    decay = math.exp(-H / 0.02)
    assert before == pytest.approx(22.0 - 12.0 * decay ** 199, rel=1e-12)
    # The applying step outputs the old law's command now: the start-up blend goes on.
    now = servo.step(10.0, 0.0, 12.0)
    assert now == pytest.approx(22.0 - 12.0 * decay ** 200, rel=1e-12)
    assert servo.controller is law and servo.controller.gains.kp == 8.0  # set_gains, kept
    after = [servo.step(10.0, 0.0, 12.0) for _ in range(100)]
    for n, u in enumerate(after, start=1):
        assert u == pytest.approx(28.0 + (now - 28.0) * decay ** n, rel=1e-12)


def test_switching_to_and_from_the_toy_law_is_bumpless(toy):
    servo = TorqueServo({'joint': 'joint4', 'controller': 'pd_adrc'}, H)
    twin = TorqueServo({'joint': 'joint4', 'controller': 'pd_adrc'}, H)
    for _ in range(100):
        servo.step(10.0, 0.0, 10.0)
        twin.step(10.0, 0.0, 10.0)
    servo.set_params({'controller': 'p', 'p.kp': 2.0})
    assert servo.step(10.0, 0.0, 12.0) == twin.step(10.0, 0.0, 12.0)  # PD-ADRC's output now
    assert servo.controller.name == 'p'
    for _ in range(500):
        u = servo.step(10.0, 0.0, 12.0)
    assert u == pytest.approx(12.0 + 2.0 * 2.0, abs=1e-6)  # the blend is over
    servo.set_params({'controller': 'pd_adrc'})
    assert servo.step(10.0, 0.0, 12.0) == pytest.approx(u, rel=1e-12)  # P's output now
    assert servo.controller.name == 'pd_adrc'
    servo.set_params({'controller': 'p'})
    servo.step(10.0, 0.0, 12.0)
    assert servo.controller.name == 'p' and servo.controller.gains.kp == 2.0


def test_register_refuses_a_taken_name_and_parameters_not_named_after_the_law(toy):
    entry = CONTROLLERS['p']
    with pytest.raises(ValueError, match="'p' is registered already"):
        register(entry)

    class Q(toy['P']):
        name = 'q'

    for bad in ('kq', 'p.kq', 'q.Kq', 'q.'):
        with pytest.raises(ValueError, match='must be named q.<gain>'):
            register(ControllerEntry(Q, entry.gains, (ParamSpec(bad, 1.0, 'x', 0.0, 2.0),)))

    class Upper(toy['P']):
        name = 'Q'

    with pytest.raises(ValueError, match='lower_snake_case'):
        register(ControllerEntry(Upper, entry.gains, ()))
    assert 'q' not in CONTROLLERS and 'Q' not in CONTROLLERS
