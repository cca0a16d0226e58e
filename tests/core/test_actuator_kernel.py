"""The compiled motor-side loop (ecat_arm_core.actuator_kernel) gives bit-identical results to
the pure-Python loop of FlexibleJointActuator.advance_lists: rotors sliding, sticking,
breaking away, reversing inside the stick band, braked; one step at a time and over a driven
run of the whole plant."""
from __future__ import annotations

import numpy as np
import pytest

from ecat_arm_core import actuator_kernel
from ecat_arm_core.hardware import ArmHardware, actuator_from_parameters, resolve_parameters


@pytest.fixture(scope='module')
def kernel():
    """The compiled loop (numba loaded only when these tests run, not at collection)."""
    pytest.importorskip('numba')
    return actuator_kernel.compiled()


def _pair():
    values = resolve_parameters({})
    return actuator_from_parameters(values), actuator_from_parameters(values)


def _state(actuator):
    return [list(x) for x in actuator.state_lists()]


def test_one_step_from_random_states_is_the_same_to_the_last_bit(kernel):
    compiled, python = _pair()
    compiled.kernel, python.kernel = kernel, None
    rng = np.random.default_rng(7)
    n = compiled.n
    cases = {'moving': 0, 'resting': 0, 'braked': 0}
    for trial in range(3000):
        qm = rng.normal(0.0, 0.01, n)
        # a third of the rotors at rest exactly (the stiction paths), some barely moving
        vm = np.where(rng.random(n) < 0.33, 0.0, rng.normal(0.0, 0.05, n) * rng.choice(
            [1e-4, 1.0], n))
        q = qm + rng.normal(0.0, 2e-4, n)
        dq = rng.normal(0.0, 0.05, n)
        tau = rng.normal(0.0, 3.0, n) * rng.choice([0.01, 1.0, 10.0], n)
        brakes = (rng.random(n) < 0.1).tolist()
        dt = rng.choice([5e-4, 1e-3, 2.5e-4])
        for a in (compiled, python):
            a._qm, a._vm = qm.tolist(), vm.tolist()
        out_c = compiled.advance_lists(tau.tolist(), q.tolist(), dq.tolist(), dt, brakes)
        out_p = python.advance_lists(tau.tolist(), q.tolist(), dq.tolist(), dt, brakes)
        assert out_c == out_p, trial  # exact: the same operations in the same order
        assert _state(compiled) == _state(python), trial
        cases['braked'] += sum(brakes)
        cases['resting'] += int(np.sum((vm == 0.0) & ~np.array(brakes)))
        cases['moving'] += int(np.sum(vm != 0.0))
    assert min(cases.values()) > 1000  # every path was taken many times


def test_the_plant_driven_for_a_second_is_the_same_either_way(kernel):
    def run(loop) -> list[list[float]]:
        hardware = ArmHardware({'seed': 3})
        hardware.actuator.kernel = loop
        hardware.enable()
        rng = np.random.default_rng(11)
        rows = []
        for k in range(1000):
            command = 2.0 * np.sin(0.02 * k + np.arange(hardware.n)) + rng.normal(0, 0.2, 7)
            hardware.step(command, np.ones(hardware.n, dtype=bool))
            s = hardware.state()
            rows.append(np.concatenate((s.q, s.dq, s.tau, s.qm, s.vm, s.friction)).tolist())
        return rows

    assert run(kernel) == run(None)


@pytest.mark.slow
def test_an_in_process_run_writes_the_same_bag_compiled_or_not(kernel, tmp_path):
    import os
    import subprocess
    import sys

    from ecat_arm.bag.reader import BagReader
    bags = {}
    for flag in ('1', '0'):
        bag = tmp_path / f'compiled_{flag}'
        subprocess.run([sys.executable, '-m', 'ecat_arm.cli', 'run', 'torque_step_rigid',
                        '--inprocess', '--duration', '0.6', '--bag', str(bag)],
                       env={**os.environ, actuator_kernel.ENV: flag}, check=True,
                       capture_output=True, timeout=300)
        bags[flag] = BagReader(bag)
    for topic in ('/joint_states', '/motor_states', '/hardware/true_friction'):
        assert bags['1'].raw(topic)[2] == bags['0'].raw(topic)[2], topic
    assert len(bags['1'].raw('/joint_states')[2]) == 601
