"""A :class:`~ecat_arm.bag.writer.Rosbag2McapWriter` in a child process, for a producer that
must not pay for the writing on its own core.

The in-process runner makes ~15 messages per simulated millisecond; writing each through the
mcap library costs ~12 µs of the loop. :class:`WriterProcess` takes the same calls, but
:meth:`write` only appends to a batch; every ``batch`` messages the batch goes to the child as
one pickled list over a pipe, and the child owns the writer. So the writing runs on the other
core, in the same order, giving the same file.

- Backpressure, not loss: when the child falls behind, the pipe fills and ``send`` blocks.
- A write error in the child (disk full) is raised here as
  :class:`~ecat_arm.bag.writer.BagWriteError` at the next batch or at :meth:`close`.
- If the producer dies, the child reads end-of-file and finalises the bag. The batch not yet
  sent is lost, so at most ``batch`` messages go.
- Ctrl-C: the child runs in a session of its own, so a Ctrl-C to the terminal's process group
  never reaches it (it ends on 'close' or end-of-file, after finalising the bag). A Ctrl-C to a
  producer on the main thread (the in-process runner) waits while a message crosses the pipe
  or the bag is being finalised, and is raised once that is done: half a message would leave
  the pipe unreadable and the bag unfinished. A second Ctrl-C is raised at once.

Test hook: ``ECAT_ARM_WRITER_DELAY`` (seconds per message, read by the child when it starts)
makes the child sleep that long per message before writing each batch, a slow disk on demand:
the producer then blocks on the full pipe, so the recorder falls behind and the lock-step
hardware holds the bus (tests/bag/test_slow_writer.py). Unset or 0 in normal use.
"""
from __future__ import annotations

import contextlib
import multiprocessing
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterable, Iterator, Mapping
from multiprocessing.connection import Connection
from pathlib import Path
from typing import Any

from ecat_arm.bag.writer import BagWriteError, Rosbag2McapWriter

BATCH = 256
_CLOSE_TIMEOUT = 60.0
DELAY_ENV = 'ECAT_ARM_WRITER_DELAY'  # test hook: seconds slept per message (module docstring)


def writer_delay() -> float:
    """The per-message delay of the test hook (0 when unset); ValueError for a bad value."""
    text = os.environ.get(DELAY_ENV, '').strip()
    if not text:
        return 0.0
    try:
        delay = float(text)
    except ValueError:
        delay = -1.0
    if not 0.0 <= delay <= 1.0:
        raise ValueError(f'{DELAY_ENV}={text}: expected 0 to 1 seconds per message')
    return delay


@contextlib.contextmanager
def sigint_deferred() -> Iterator[None]:
    """On the main thread: a SIGINT during the block is handed to the handler it would have
    reached (KeyboardInterrupt by default) when the block ends; a second one at once."""
    if threading.current_thread() is not threading.main_thread():
        yield  # signals are delivered to the main thread only
        return
    caught: list[int] = []
    previous = signal.getsignal(signal.SIGINT)

    def defer(signum: int, frame: Any) -> None:
        if caught:
            raise KeyboardInterrupt
        caught.append(signum)

    signal.signal(signal.SIGINT, defer)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
        if caught:
            if callable(previous):
                previous(signal.SIGINT, None)
            elif previous == signal.SIG_DFL:
                raise KeyboardInterrupt


def _serve(conn: Connection, bag_dir: str, flush_period: float) -> None:
    """The child: apply the parent's calls to one writer until 'close' or end-of-file.

    SIGINT and SIGTERM are ignored besides (the child is in a session of its own): it must
    outlive its producer's shutdown to finalise the bag (it ends on 'close' or EOF)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    try:
        delay = writer_delay()
        writer = Rosbag2McapWriter(bag_dir, flush_period=flush_period)
    except ValueError as exc:
        conn.send(('invalid', str(exc)))
        return
    except OSError as exc:
        conn.send(('error', f'bag {bag_dir}: {exc}'))
        return
    conn.send(('ok', None))
    failed = False
    while True:
        if not conn.poll(flush_period):
            if not failed:
                try:
                    writer.flush_if_due()  # the producer is stalled: keep the file current
                except BagWriteError as exc:  # told as a write error is: unasked, once
                    failed = True
                    conn.send(('error', str(exc)))
            continue
        try:
            request = conn.recv()
        except EOFError:  # the producer died: finalise what we have, tell nobody
            with contextlib.suppress(BagWriteError):
                writer.close()
            return
        kind = request[0]
        if kind == 'close':
            break
        if failed:
            continue  # the error has been reported; drain until close
        try:
            if kind == 'messages':
                if delay:
                    time.sleep(delay * len(request[1]))
                write = writer.write
                for channel, data, log_ns, publish_ns in request[1]:
                    write(channel, data, log_ns, publish_ns, exact=True)
            elif kind == 'topic':
                conn.send(('ok', writer.add_topic(*request[1])))
            elif kind == 'call':
                getattr(writer, request[1])(**request[2])
                conn.send(('ok', None))
        except BagWriteError as exc:
            failed = True
            conn.send(('error', str(exc)))
        except ValueError as exc:
            conn.send(('invalid', str(exc)))
    try:
        writer.close()
    except BagWriteError as exc:
        if not failed:
            conn.send(('error', str(exc)))
            failed = True
    if not failed:
        conn.send(('ok', writer.topic_counts))


class WriterProcess:
    """:class:`Rosbag2McapWriter`'s producer calls, served by a child process (see module
    docstring). Not thread-safe: one producer."""

    def __init__(self, bag_dir: Path | str, *, flush_period: float = 1.0,
                 batch: int = BATCH) -> None:
        # A fresh interpreter, not a fork of one holding PyBullet and BLAS threads, nor
        # multiprocessing's spawn, which re-imports the caller's main script.
        self._conn, child = multiprocessing.Pipe()
        self._process = subprocess.Popen(
            [sys.executable, '-m', 'ecat_arm.bag.writer_process', str(child.fileno()),
             str(bag_dir), repr(float(flush_period))], pass_fds=(child.fileno(),),
            start_new_session=True)  # no Ctrl-C of the terminal reaches it
        child.close()
        self.bag_dir = Path(bag_dir)
        self._batch_size = batch
        self._batch: list[tuple[int, bytes, int, int]] = []
        self._error: BagWriteError | None = None
        self._closed = False
        self.topic_counts: dict[str, int] = {}  # known after close()
        self.message_count = 0  # messages handed over by write()
        with sigint_deferred():
            self._reply()

    @property
    def error(self) -> BagWriteError | None:
        """The write error that stopped the writing, if any (raised once already)."""
        return self._error

    def _reply(self) -> Any:
        try:
            kind, value = self._conn.recv()
        except EOFError:
            self._error = BagWriteError('the bag writer process died')
            raise self._error from None
        if kind == 'invalid':  # the writer refused the call (ValueError): it goes on
            raise ValueError(value)
        if kind == 'error':
            self._error = BagWriteError(value)
            raise self._error
        return value

    def _send(self, request: tuple, *, reply: bool = False) -> Any:
        """Send a request (and with ``reply`` wait for its answer) as one uninterrupted step."""
        if self._error is not None:
            raise self._error
        with sigint_deferred():
            if self._conn.poll():  # only errors arrive unasked
                self._reply()
            try:
                self._conn.send(request)
            except (BrokenPipeError, ConnectionResetError):
                self._error = BagWriteError('the bag writer process died')
                raise self._error from None
            return self._reply() if reply else None

    def add_topic(self, topic: str, type_name: str,
                  qos: Mapping[str, object] | Iterable[Mapping[str, object]] | None = None) -> int:
        """As :meth:`Rosbag2McapWriter.add_topic` (waits for the channel id)."""
        self._flush_batch()
        qos_arg = None if qos is None else (dict(qos) if isinstance(qos, Mapping)
                                             else [dict(p) for p in qos])
        return int(self._send(('topic', (topic, type_name, qos_arg)), reply=True))

    def add_run_info(self, **texts: str) -> None:
        """As :meth:`Rosbag2McapWriter.add_run_info` (waits: a bad text is refused here)."""
        self._flush_batch()
        self._send(('call', 'add_run_info', texts), reply=True)

    def write(self, channel_id: int, data: bytes, log_time_ns: int, publish_time_ns: int,
              *, exact: bool = True) -> None:
        """Queue one exact CDR message (see :meth:`Rosbag2McapWriter.write`; the bytes must be
        exact, as the codecs' and DDS's are)."""
        self._batch.append((channel_id, data, log_time_ns, publish_time_ns))
        self.message_count += 1
        if len(self._batch) >= self._batch_size:
            self._flush_batch()

    def _flush_batch(self) -> None:
        if self._batch:
            batch, self._batch = self._batch, []
            self._send(('messages', batch))

    def flush_if_due(self) -> None:
        """Send the partial batch (call when idle; the child flushes the file on its own
        period)."""
        self._flush_batch()

    def close(self) -> int:
        """Send what is queued, finalise the bag, wait for the child; returns the message
        count (per topic in :attr:`topic_counts`). Raises BagWriteError if the writing failed
        at any point."""
        if self._closed:
            return sum(self.topic_counts.values())
        self._closed = True
        with sigint_deferred():  # a Ctrl-C now must not cut the bag short
            try:
                self._flush_batch()
                self._send(('close',))
                if not self._conn.poll(_CLOSE_TIMEOUT):
                    raise BagWriteError('the bag writer process did not finish')
                self.topic_counts = dict(self._reply())
                return sum(self.topic_counts.values())
            finally:
                self._conn.close()
                try:
                    self._process.wait(timeout=5.0)
                except subprocess.TimeoutExpired:
                    self._process.kill()
                    self._process.wait()


if __name__ == '__main__':
    _serve(Connection(int(sys.argv[1])), sys.argv[2], float(sys.argv[3]))
