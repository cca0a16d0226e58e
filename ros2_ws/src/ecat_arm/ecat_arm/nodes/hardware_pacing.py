"""How the hardware node paces the bus: lock-step, real time, and the recorder hold.

Free of ROS: the node feeds these objects wall-clock times and command arrivals and asks them
what to do (docs/design.md §2).

- :class:`LockstepPacer`: cycle k advances once a command stamped t_k has come from every drive
  it waits for. A drive whose command has not come within ``lockstep_timeout`` (wall clock)
  loses that frame (it keeps its previous target, as a real drive does on a working-counter
  error); after ``lockstep_max_misses`` consecutive losses it is no longer waited for (its
  watchdog then trips in simulated time) until it sends again.
- :class:`RealtimePacer`: the cycle runs on a wall-clock period with the newest commands;
  counts deadline misses and the state-to-command latency, as an EtherCAT master does.
- :class:`RecorderHold`: lock-step with the recorder in the graph holds the bus while the
  recorder has written less than t_k minus ``recorder_max_lag`` (a recorder that falls behind
  makes the run slower, never lossy).
"""
from __future__ import annotations

from collections import deque

import numpy as np


class LockstepPacer:
    """Which drives' commands the current cycle waits for, and the frames they lose."""

    def __init__(self, expected: np.ndarray) -> None:
        n = len(expected)
        self.expected = np.asarray(expected, dtype=bool).copy()
        self.gone = np.zeros(n, dtype=bool)       # no longer waited for
        self.misses = np.zeros(n, dtype=np.int64)  # consecutive lost frames
        self.received = np.zeros(n, dtype=bool)
        self.timeouts = 0                          # cycles that lost a frame
        self.started_at = 0.0
        # The drives this cycle waits for, as plain bools and a count: each command then costs
        # a decrement, not array operations.
        self._waited: list[bool] = [False] * n
        self._outstanding = 0

    def begin(self, now: float) -> None:
        """A new cycle's state has been published at wall time ``now``."""
        self.received[:] = False
        self._waited = (self.expected & ~self.gone).tolist()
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
        self.gone[i] = False
        return self._outstanding <= 0

    @property
    def idle(self) -> bool:
        """No drive is waited for (all braked, faulted or given up on): the bus free-runs."""
        return not np.any(self.expected & ~self.gone)

    def overdue(self, now: float, timeout: float) -> bool:
        return now - self.started_at >= timeout

    def lose_frame(self, max_misses: int) -> list[int]:
        """The drives still missing lose this cycle's frame; returns those now given up on."""
        late = self.expected & ~self.gone & ~self.received
        self.timeouts += 1
        self.misses[late] += 1
        given_up = late & (self.misses >= max_misses)
        self.gone |= given_up
        return np.flatnonzero(given_up).tolist()


class RealtimePacer:
    """A cycle every ``period`` s of wall clock: deadline misses and command latencies."""

    def __init__(self, period: float, n: int) -> None:
        self.period = period
        self.received = np.zeros(n, dtype=bool)
        self.deadline_misses = 0
        self.latencies_us: deque[float] = deque(maxlen=1_000_000)
        self._next_tick = 0.0
        self._published_at = 0.0

    def start(self, now: float) -> None:
        self._next_tick = now + self.period

    def tick(self, now: float) -> None:
        """The timer fired at ``now``: counts the whole periods it is late by."""
        late = now - self._next_tick
        if late > self.period:
            missed = int(late / self.period)
            self.deadline_misses += missed
            self._next_tick += missed * self.period
        self._next_tick += self.period

    def begin(self, now: float) -> None:
        self.received[:] = False
        self._published_at = now

    def take(self, i: int, now: float) -> None:
        if not self.received[i]:
            self.latencies_us.append((now - self._published_at) * 1e6)
        self.received[i] = True

    def latency_summary(self) -> dict[str, float | None]:
        """Percentiles of state publish → command arrival (µs)."""
        lat = np.asarray(self.latencies_us)
        if lat.size == 0:
            return {'p50_us': None, 'p99_us': None}
        return {'p50_us': float(np.percentile(lat, 50)), 'p99_us': float(np.percentile(lat, 99))}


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
