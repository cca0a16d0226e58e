"""What `ecat-arm run` shows and keeps, without a graph: the progress line (simulated time, real-
time factor over a window, ETA), the node log beside the bag (warnings and errors echoed, the
rest kept, moved into the bag directory once the bag exists, its tail on failure)."""
from __future__ import annotations

import io
import os

import pytest

from ecat_arm.commands.run import ProgressLine
from ecat_arm.runtime.launcher import LOG_NAME, NodeLog


class FakeClock:
    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


def _last_frame(text: str) -> str:
    """What the terminal shows on the progress line's row: the text after the last redraw."""
    return text.rsplit('\r\x1b[K', 1)[-1]


def test_progress_line_reports_time_rate_and_eta_over_a_window() -> None:
    clock, out = FakeClock(), io.StringIO()
    line = ProgressLine(29.0, out, clock=clock)
    line.update(0.0)  # the graph is starting
    assert _last_frame(out.getvalue()) == '  0.0 / 29.0 s simulated, starting'
    clock.now += 3.0  # start-up costs wall time but is no part of the rate
    line.update(0.0)
    clock.now += 2.0
    line.update(1.0)  # 1 s simulated in 2 s: 0.5x, 28 s left → 56 s
    assert _last_frame(out.getvalue()) == '  1.0 / 29.0 s simulated, 0.50x real time, ETA 0:56'
    t = 1.0
    for _ in range(10):  # now twice real time: the window forgets the slow start
        clock.now += 1.0
        t += 2.0
        line.update(t)
    assert _last_frame(out.getvalue()) == '  21.0 / 29.0 s simulated, 2.00x real time, ETA 0:04'


def test_progress_line_freezes_at_the_duration_and_ends_with_a_newline() -> None:
    clock, out = FakeClock(), io.StringIO()
    line = ProgressLine(2.0, out, clock=clock)
    line.update(0.0)
    clock.now += 1.0
    line.update(2.0)
    shown = _last_frame(out.getvalue())
    assert shown == '  2.0 / 2.0 s simulated, 2.00x real time, ETA 0:00'
    clock.now += 10.0  # teardown: the rate must not decay on screen
    line.update(2.0)
    line.finish(2.0)
    assert out.getvalue().endswith(shown + '\n')


def test_progress_line_logs_above_itself_and_without_duration_shows_no_eta() -> None:
    clock, out = FakeClock(), io.StringIO()
    line = ProgressLine(0.0, out, clock=clock)
    line.update(0.0)
    clock.now += 4.0
    line.update(1.0)
    line.log('[ERROR] [1.0] [hardware]: something')
    assert out.getvalue().endswith('\r\x1b[K[ERROR] [1.0] [hardware]: something\n'
                                   '\r\x1b[K  1.0 s simulated, 0.25x real time')
    line.finish()
    assert out.getvalue().endswith('\n')


def _write(log: NodeLog, text: str) -> None:
    os.write(log.fd, text.encode())


def test_node_log_echoes_warnings_and_errors_and_moves_into_the_bag(tmp_path) -> None:
    bag = tmp_path / 'bags' / 'run'
    echoed: list[str] = []
    log = NodeLog(bag, echoed.append, verbose=False)
    _write(log, '[INFO] [1.0] [recorder]: recording 18 topics\n[WARN] [1.1] [hardware]: late\n'
                'error: hardware: bad parameter\n[ERROR] [1.2] [joint4_torque_servo]: no sta')
    log.poll()
    assert echoed == ['[WARN] [1.1] [hardware]: late', 'error: hardware: bad parameter']
    assert not bag.exists()  # the bag writer refuses a directory that is not empty
    bag.mkdir(parents=True)
    (bag / 'run_0.mcap').write_bytes(b'x')  # the recorder has opened its bag
    _write(log, 'te\n[INFO] [2.0] [hardware]: done\n')
    log.poll()
    assert echoed[-1] == '[ERROR] [1.2] [joint4_torque_servo]: no state'  # a line split in two
    assert (bag / LOG_NAME).is_file()
    assert not [p for p in bag.parent.iterdir() if p.name != 'run']  # nothing left beside it
    _write(log, 'Traceback (most recent call last):\n')  # still the same file
    log.close(failed=True)
    text = (bag / LOG_NAME).read_text()
    assert text.startswith('[INFO] [1.0] [recorder]')
    assert text.endswith('Traceback (most recent call last):\n')
    assert echoed[-4:] == [f'ecat-arm run: the last lines of {bag / LOG_NAME}:',
                           '  [INFO] [1.0] [recorder]: recording 18 topics',
                           '  [INFO] [2.0] [hardware]: done',
                           '  Traceback (most recent call last):']


@pytest.mark.parametrize('written, kept', [('', False), ('error: no bag made\n', True)])
def test_node_log_of_a_run_without_bag(tmp_path, written, kept) -> None:
    bag = tmp_path / 'run'
    echoed: list[str] = []
    log = NodeLog(bag, echoed.append, verbose=True)
    _write(log, written)
    log.close(failed=True)
    assert (bag / LOG_NAME).is_file() == kept
    assert sorted(p.name for p in tmp_path.iterdir()) == (['run'] if kept else [])
    if kept:
        assert echoed == ['error: no bag made', f'ecat-arm run: node logs in {bag / LOG_NAME}']


def test_node_log_verbose_echoes_every_line(tmp_path) -> None:
    echoed: list[str] = []
    log = NodeLog(tmp_path / 'run', echoed.append, verbose=True)
    _write(log, '[INFO] [1.0] [hardware]: lock-step\n\nplain print\n')
    log.close(failed=False)
    assert echoed == ['[INFO] [1.0] [hardware]: lock-step', 'plain print']
