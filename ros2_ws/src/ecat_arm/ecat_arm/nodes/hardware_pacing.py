"""How the hardware node paces the bus: lock-step, real time, and the recorder hold.

Free of ROS: the node feeds these objects wall-clock times and command arrivals and asks them
what to do (docs/design.md §2).

- :class:`LockstepPacer`: cycle k advances once a command stamped t_k has come from every drive
  it waits for. A drive whose command has not come within ``lockstep_timeout`` (wall clock)
  loses that frame (it keeps its previous target, as a real drive does on a working-counter
  error); after ``lockstep_max_misses`` consecutive losses it is no longer waited for (its
  watchdog then trips in simulated time) until it sends again.
- :class:`RealtimePacer`: the cycle runs on absolute wall-clock deadlines with the newest
  commands; counts deadline misses, the commands each drive missed and the state-to-command
  latency (:class:`LatencyHistogram`), as an EtherCAT master does.
- :class:`RecorderHold`: lock-step with the recorder in the graph holds the bus while the
  recorder has written less than t_k minus ``recorder_max_lag`` (a recorder that falls behind
  makes the run slower, never lossy).
"""
from __future__ import annotations

import numpy as np


class LockstepPacer:
    """Which drives' commands the current cycle waits for, and the frames they lose."""

    def __init__(self, expected: np.ndarray) -> None:
        n = len(expected)
        self._expected = self._frozen(expected)
        self.gone = np.zeros(n, dtype=bool)       # no longer waited for
        self._idle: bool | None = None            # cached: asked every millisecond
        self.misses = np.zeros(n, dtype=np.int64)  # consecutive lost frames
        self.received = np.zeros(n, dtype=bool)
        self.timeouts = 0                          # cycles that lost a frame
        self.started_at = 0.0
        # The drives this cycle waits for, as plain bools and a count: each command then costs
        # a decrement, not array operations.
        self._waited: list[bool] = [False] * n
        self._outstanding = 0

    @property
    def expected(self) -> np.ndarray:
        """The drives whose commands a cycle waits for (those not given up on)."""
        return self._expected

    @expected.setter
    def expected(self, value: np.ndarray) -> None:
        self._expected = self._frozen(value)
        self._idle = None

    @staticmethod
    def _frozen(value: np.ndarray) -> np.ndarray:
        """A read-only copy: a change must go through the setter (it clears the cache)."""
        out = np.array(value, dtype=bool)
        out.flags.writeable = False
        return out

    def begin(self, now: float) -> None:
        """A new cycle's state has been published at wall time ``now``."""
        self.received[:] = False
        self._waited = (self._expected & ~self.gone).tolist()
        self._outstanding = sum(self._waited)
        self.started_at = now

    def take(self, i: int) -> bool:
        """Drive ``i``'s command for this cycle has come; True once the cycle has every command
        it waits for."""
        if not self.received[i]:
            self.received[i] = True
            if self._waited[i]:
                self._outstanding -= 1
        self.misses[i] = 0
        if self.gone[i]:
            self.gone[i] = False
            self._idle = None
        return self._outstanding <= 0

    @property
    def idle(self) -> bool:
        """No drive is waited for (all braked, faulted or given up on): the bus free-runs."""
        if self._idle is None:
            self._idle = not bool(np.any(self._expected & ~self.gone))
        return self._idle

    def overdue(self, now: float, timeout: float) -> bool:
        return now - self.started_at >= timeout

    def lose_frame(self, max_misses: int) -> list[int]:
        """The drives still missing lose this cycle's frame; returns those now given up on."""
        late = self._expected & ~self.gone & ~self.received
        self.timeouts += 1
        self.misses[late] += 1
        given_up = late & (self.misses >= max_misses)
        self.gone |= given_up
        self._idle = None
        return np.flatnonzero(given_up).tolist()


class LatencyHistogram:
    """Latencies in 10 µs bins [0, 10), [10, 20), ... up to 10 ms, and one bin for longer:
    constant memory for a run of any length, percentiles to 10 µs (a bin's upper edge)."""

    BIN_US = 10.0
    BINS = 1000
    #: Upper edges (µs) of the coarse histogram that ``/diagnostics`` and ``perf`` report.
    REPORT_EDGES_US = (100, 200, 300, 400, 500, 750, 1000, 2000, 5000)

    def __init__(self) -> None:
        self.counts = np.zeros(self.BINS + 1, dtype=np.int64)
        self.count = 0
        self.max_us = 0.0

    def add(self, us: float) -> None:
        index = int(us / self.BIN_US)
        self.counts[index if index < self.BINS else self.BINS] += 1
        self.count += 1
        if us > self.max_us:
            self.max_us = us

    def percentile(self, q: float) -> float | None:
        """The upper edge (µs) of the bin holding the q-th percentile; None when empty; the
        longest latency when it lies beyond 10 ms."""
        if self.count == 0:
            return None
        index = int(np.searchsorted(np.cumsum(self.counts), q / 100.0 * self.count))
        return self.max_us if index >= self.BINS else (index + 1) * self.BIN_US

    def report(self) -> dict[str, int]:
        """Counts per coarse bin, keyed by its range ('<100', '<200', ..., '>=5000' µs)."""
        out: dict[str, int] = {}
        low = 0
        for edge in self.REPORT_EDGES_US:
            high = int(edge / self.BIN_US)
            out[f'<{edge}'] = int(self.counts[low:high].sum())
            low = high
        out[f'>={self.REPORT_EDGES_US[-1]}'] = int(self.counts[low:].sum())
        return out


class RealtimePacer:
    """The cyclic task of an EtherCAT master: a frame every ``period`` s of wall clock.

    Deadlines are absolute, t_0 + k x period, so lateness never accumulates into drift. Counts

    - deadline misses: the whole periods a tick came late by (cycles that never ran);
    - missed commands: per drive, the cycles whose frame went without that drive's command for
      the state just published (stamped t_k), so the drive applied an older one;
    - latencies: state t_k published → drive's command stamped t_k (µs), late ones included
      (up to ``KEPT_STATES`` cycles late), and how late each tick woke up (µs).
    """

    KEPT_STATES = 16  # a command answering an older state is too late to be measured

    def __init__(self, period: float, n: int) -> None:
        self.period = period
        self.received = np.zeros(n, dtype=bool)   # a command came since the last frame
        self.deadline_misses = 0
        self.cycles = 0                           # frames sent (ticks)
        self.missed_commands = np.zeros(n, dtype=np.int64)
        self.latency = LatencyHistogram()
        self.wakeup = LatencyHistogram()
        self._on_time = [False] * n
        self._next_tick = 0.0
        self._t_ns = -1
        # Publish times of the last states by stamp: a late command's latency is measured too.
        self._published: dict[int, float] = {}
        self._answered: set[tuple[int, int]] = set()

    def start(self, now: float) -> None:
        self._next_tick = now + self.period

    def tick(self, now: float, expected: np.ndarray) -> None:
        """The timer fired at ``now`` to send the frame; ``expected``: the drives whose
        servos answer (their missing commands count)."""
        late = now - self._next_tick
        self.wakeup.add(max(late, 0.0) * 1e6)
        if late >= self.period:
            missed = int(late / self.period)
            self.deadline_misses += missed
            self._next_tick += missed * self.period
        self._next_tick += self.period
        self.cycles += 1
        self.missed_commands += expected & ~np.array(self._on_time)

    def begin(self, t_ns: int, now: float) -> None:
        """The state stamped ``t_ns`` has been published at ``now``."""
        self.received[:] = False
        self._on_time = [False] * len(self._on_time)
        self._t_ns = t_ns
        published = self._published
        published[t_ns] = now
        if len(published) > self.KEPT_STATES:
            oldest = min(published)
            del published[oldest]
            self._answered = {a for a in self._answered if a[1] != oldest}

    def take(self, i: int, stamp_ns: int, now: float) -> None:
        """Drive ``i``'s command stamped ``stamp_ns`` came at ``now``."""
        self.received[i] = True
        if stamp_ns == self._t_ns:
            self._on_time[i] = True
        published = self._published.get(stamp_ns)
        if published is not None and (i, stamp_ns) not in self._answered:
            self._answered.add((i, stamp_ns))
            self.latency.add((now - published) * 1e6)

    def summary(self) -> dict[str, object]:
        """What the run's statistics and ``/diagnostics`` report."""
        return {'frames': self.cycles, 'deadline_misses': self.deadline_misses,
                'missed_commands': self.missed_commands.tolist(),
                'p50_us': self.latency.percentile(50), 'p99_us': self.latency.percentile(99),
                'max_us': self.latency.max_us if self.latency.count else None,
                'latency_histogram_us': self.latency.report(),
                'wakeup_p99_us': self.wakeup.percentile(99),
                'wakeup_max_us': self.wakeup.max_us if self.wakeup.count else None}


class RecorderHold:
    """Holds the lock-step bus while the recorder lags more than ``max_lag_ns`` behind."""

    def __init__(self, max_lag_ns: int) -> None:
        self.max_lag_ns = max_lag_ns
        self.active = True
        self.written_t = -1          # stamp the recorder has written up to (-1: nothing yet)
        self.held_since: float | None = None
        self.holds = 0               # times the bus was held
        self.held_s = 0.0            # wall time it was held, in total
        self.reported = False        # the current hold has been logged

    def behind(self, t_ns: int) -> bool:
        return self.active and t_ns - self.written_t > self.max_lag_ns

    def hold(self, now: float) -> None:
        if self.held_since is None:
            self.held_since = now
            self.reported = False
            self.holds += 1

    def progress(self, written_t: int, t_ns: int, now: float) -> bool:
        """The recorder has written up to ``written_t``; True when a held bus may resume."""
        self.written_t = written_t
        if self.held_since is None or self.behind(t_ns):
            return False
        self.held_s += now - self.held_since
        self.held_since = None
        return True

    def abandon(self) -> None:
        """Stop waiting for a recorder that reports nothing (its bag may miss messages)."""
        self.active = False
        self.held_since = None
