"""The cycle objects the nodes and the in-process runner share (docs/design.md §2): the servo's
timing rule, and the hardware node's pacing, without a graph."""
from __future__ import annotations

import numpy as np
import pytest

from ecat_arm.joint_state_codec import JointStateCodec
from ecat_arm.nodes.hardware_pacing import LockstepPacer, RealtimePacer, RecorderHold
from ecat_arm.nodes.torque_servo import ServoCycle
from ecat_arm_core.control.servo import TorqueServo

H = 0.001
MS = 1_000_000
TM = 2.5  # torque actual of every state: the servo must use it, not its own output
_COMMAND = JointStateCodec(['joint4'], with_position=False, with_velocity=False)


def _command(data: bytes) -> tuple[int, float]:
    sec, nsec, _q, _v, effort = _COMMAND.decode_joint(data, 0)
    return sec * 1_000_000_000 + nsec, effort


def _twin() -> tuple[ServoCycle, TorqueServo]:
    """A servo cycle and a bare TorqueServo with the same parameters, to replay by hand."""
    params = {'joint': 'joint4'}
    return ServoCycle(params, H), TorqueServo(params, H)


def test_a_command_uses_the_desired_torque_of_the_previous_stamp_and_holds_before_it() -> None:
    cycle, servo = _twin()
    tau = [3.0, 3.5, 4.0, 4.5]
    # Cycle 0: no desired torque yet, the sensed torque is held.
    t0, u0 = _command(cycle.answer(0, tau[0], 0.0, TM))
    assert (t0, u0) == (0, servo.step(tau[0], 0.0, tau[0], tau_applied=TM))
    cycle.receive_desired(0, 10.0, 0.0)
    cycle.receive_desired(1 * MS, 20.0, 0.0)  # stamped t_1: for the command of cycle 2
    _t, u1 = _command(cycle.answer(1 * MS, tau[1], 0.0, TM))
    assert u1 == servo.step(tau[1], 0.0, 10.0, tau_applied=TM)
    _t, u2 = _command(cycle.answer(2 * MS, tau[2], 0.0, TM))
    assert u2 == servo.step(tau[2], 0.0, 20.0, tau_applied=TM)


def test_a_desired_message_that_does_not_name_the_joint_holds_the_last_one() -> None:
    cycle, servo = _twin()
    cycle.answer(0, 2.0, 0.0, TM)
    servo.step(2.0, 0.0, 2.0, tau_applied=TM)
    cycle.receive_desired(0, 7.0, 0.5)
    cycle.answer(1 * MS, 2.0, 0.0, TM)
    servo.step(2.0, 0.0, 7.0, 0.5, tau_applied=TM)
    cycle.receive_desired(1 * MS, None, 0.0)
    _t, u = _command(cycle.answer(2 * MS, 2.0, 0.0, TM))
    assert u == servo.step(2.0, 0.0, 7.0, 0.5, tau_applied=TM)


def test_lockstep_waits_for_the_previous_stamp_but_not_for_one_that_can_no_longer_come() -> None:
    cycle, _ = _twin()
    assert not cycle.desired_pending()  # cycle 0 never waits
    cycle.answer(0, 1.0, 0.0, TM)
    assert cycle.desired_pending()      # tau_d stamped t_0 not here
    cycle.receive_desired(0, 5.0, 0.0)
    assert not cycle.desired_pending()
    cycle.answer(1 * MS, 1.0, 0.0, TM)
    # Joined late: t_1's message was missed, t_2's came; nothing is waited for then.
    cycle.receive_desired(2 * MS, 6.0, 0.0)
    assert not cycle.desired_pending()


def test_real_time_uses_the_newest_desired_torque() -> None:
    cycle, servo = _twin()
    cycle.answer(0, 1.0, 0.0, TM, lockstep=False)
    servo.step(1.0, 0.0, 1.0, tau_applied=TM)
    cycle.receive_desired(0, 4.0, 0.0)
    cycle.receive_desired(1 * MS, 9.0, 0.0)
    _t, u = _command(cycle.answer(1 * MS, 1.0, 0.0, TM, lockstep=False))
    assert u == servo.step(1.0, 0.0, 9.0, tau_applied=TM)


def test_lockstep_pacer_counts_lost_frames_and_gives_up_after_max_misses() -> None:
    pacer = LockstepPacer(np.array([False, True, True]))
    pacer.begin(now=10.0)
    assert not pacer.take(1)
    assert not pacer.overdue(10.2, timeout=0.25) and pacer.overdue(10.25, timeout=0.25)
    assert pacer.lose_frame(max_misses=2) == []      # drive 2 missed once
    pacer.begin(now=11.0)
    pacer.take(1)
    assert pacer.lose_frame(max_misses=2) == [2]     # twice in a row: given up
    assert pacer.timeouts == 2 and pacer.misses.tolist() == [0, 0, 2]
    pacer.begin(now=12.0)
    assert pacer.take(1)                             # drive 2 is not waited for any more
    assert pacer.take(2) and not pacer.gone[2]       # until it sends again
    pacer.begin(now=13.0)
    assert not pacer.take(1) and pacer.take(2)


def test_lockstep_pacer_with_nothing_to_wait_for_is_idle() -> None:
    pacer = LockstepPacer(np.zeros(3, dtype=bool))
    assert pacer.idle
    pacer.expected[0] = True
    assert not pacer.idle


def test_recorder_hold_releases_once_the_lag_is_back_within_bounds() -> None:
    hold = RecorderHold(max_lag_ns=500 * MS)
    assert hold.behind(500 * MS)             # nothing written yet (-1)
    assert not hold.progress(0, 0, now=1.0)  # nothing was held
    assert not hold.behind(500 * MS) and hold.behind(501 * MS)
    hold.hold(now=2.0)
    hold.hold(now=2.5)                       # the same hold
    assert not hold.progress(0, 501 * MS, now=3.0)
    assert hold.progress(1 * MS, 501 * MS, now=3.5)
    assert hold.holds == 1 and hold.held_s == pytest.approx(1.5)
    hold.abandon()
    assert not hold.behind(10_000 * MS)


def test_realtime_pacer_counts_whole_missed_periods_and_latencies() -> None:
    pacer = RealtimePacer(0.001, 2)
    pacer.start(now=0.0)
    pacer.tick(0.0012)                       # 0.2 ms late: on time
    assert pacer.deadline_misses == 0
    pacer.tick(0.0055)                       # due at 2 ms, 3.5 periods late: 3 missed
    assert pacer.deadline_misses == 3
    pacer.begin(now=1.0)
    pacer.take(0, 1.0002)
    pacer.take(0, 1.0009)                    # a second command of the cycle: not a latency
    assert pacer.received.tolist() == [True, False]
    assert pacer.latency_summary()['p50_us'] == pytest.approx(200.0)


def test_the_reference_publishes_v_ff_as_the_rate_over_the_series_stiffness() -> None:
    from ecat_arm.nodes.reference import ReferenceCycle
    codec = JointStateCodec(['joint4'], with_position=False)
    values = {'joint': 'joint4', 'waveform': 'sine', 'offset': 25.0, 'amplitude': 20.0,
              'frequency': 1.0, 'series_stiffness': 600.0}
    data, demand = ReferenceCycle(values).step(250 * MS)  # the crest: no rate
    assert demand['joint4'][1] == pytest.approx(0.0, abs=1e-12)
    data, demand = ReferenceCycle(values).step(500 * MS)  # falling zero crossing
    _s, _n, _q, v_ff, tau_d = codec.decode_joint(data, 0)
    assert tau_d == pytest.approx(25.0) and v_ff == demand['joint4'][1]
    assert v_ff == pytest.approx(-40.0 * np.pi / 600.0, rel=1e-12)
    # Without K_s_hat the velocity stays empty, as before.
    _data, demand = ReferenceCycle({**values, 'series_stiffness': 0.0}).step(500 * MS)
    assert demand['joint4'][1] == 0.0
