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
    with pytest.raises(ValueError):
        pacer.expected[0] = True             # read-only: set as a whole, so idle is recomputed
    pacer.expected = np.array([True, False, False])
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


def test_realtime_pacer_keeps_absolute_deadlines_and_counts_whole_missed_periods() -> None:
    pacer = RealtimePacer(0.001, 2)
    expected = np.array([True, True])
    pacer.start(now=0.0)
    for k in range(1, 101):                  # every tick 0.9 periods late: lateness never adds up
        pacer.tick(k * 0.001 + 0.0009, expected)
    assert pacer.deadline_misses == 0 and pacer.cycles == 100
    assert pacer.wakeup.percentile(50) == pytest.approx(900.0)
    pacer.tick(0.1035, expected)             # due at 101 ms, 2.5 periods late: 2 missed
    assert pacer.deadline_misses == 2
    pacer.tick(0.1041, expected)             # due at 104 ms: on time again
    assert pacer.deadline_misses == 2 and pacer.cycles == 102


def test_realtime_pacer_counts_the_commands_each_drive_missed_and_late_latencies() -> None:
    pacer = RealtimePacer(0.001, 3)
    expected = np.array([True, True, False])  # drive 2 has no servo: never counted
    pacer.start(now=0.0)
    pacer.begin(0, now=0.0)
    pacer.take(0, 0, now=0.0002)
    pacer.take(0, 0, now=0.0004)             # a second command for the state: one latency
    assert pacer.received.tolist() == [True, False, False]
    pacer.tick(0.001, expected)              # drive 1 sent nothing for t_0
    assert pacer.missed_commands.tolist() == [0, 1, 0]
    pacer.begin(1_000_000, now=0.001)
    pacer.take(1, 0, now=0.0012)             # drive 1 answers t_0 now: late, measured, applied
    assert pacer.received.tolist() == [False, True, False]
    pacer.take(0, 1_000_000, now=0.0015)
    pacer.tick(0.002, expected)
    assert pacer.missed_commands.tolist() == [0, 2, 0]
    summary = pacer.summary()
    # 200 µs and 500 µs on time, 1200 µs late (from t_0's publication)
    assert pacer.latency.count == 3 and summary['max_us'] == pytest.approx(1200.0)
    assert summary['p50_us'] == pytest.approx(510.0)  # the upper edge of [500, 510)
    hist = summary['latency_histogram_us']
    assert hist['<200'] == 0 and hist['<300'] == 1  # 200 µs: [200, 300)
    assert hist['<500'] == 0 and hist['<750'] == 1 and hist['<2000'] == 1
    assert sum(summary['latency_histogram_us'].values()) == 3
    assert summary['frames'] == 2 and summary['deadline_misses'] == 0


def test_latency_histogram_percentiles_bins_and_the_overflow() -> None:
    from ecat_arm.nodes.hardware_pacing import LatencyHistogram
    hist = LatencyHistogram()
    assert hist.percentile(50) is None
    for us in (5.0, 15.0, 15.0, 95.0, 12_345.0):
        hist.add(us)
    assert hist.percentile(20) == 10.0       # 5 µs: bin [0, 10)
    assert hist.percentile(50) == 20.0       # 15 µs: bin [10, 20)
    assert hist.percentile(80) == 100.0
    assert hist.percentile(100) == 12_345.0  # past 10 ms: the longest itself
    report = hist.report()
    assert report['<100'] == 4 and report['>=5000'] == 1 and sum(report.values()) == 5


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
