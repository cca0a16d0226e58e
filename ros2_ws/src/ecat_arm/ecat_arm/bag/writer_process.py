"""A :class:`~ecat_arm.bag.writer.Rosbag2McapWriter` in a child process, for a producer that
must not pay for the writing on its own core.

The in-process runner makes ~15 messages per simulated millisecond; writing each through the
mcap library costs ~12 µs of the loop. :class:`WriterProcess` takes the same calls, but
:meth:`write` only appends the message, framed, to a batch; every ``batch`` messages the batch
goes to the child as one block of bytes over a pipe (nothing pickled: the producer's cost is a
``bytes.join`` and a write that releases the GIL), and the child owns the writer. So the
writing runs on the other core, in the same order, giving the same file; a producer on a 1 kHz
thread needs no thread of its own for it.

- Never blocked by a slow child, never lossy: a block the socket does not take at once waits
  in memory and goes with the next write, flush or timer (the producer's thread never waits
  on the disk); :attr:`handed_over_ns` says how far the child has been handed the messages,
  which is what the recorder reports as its progress, so the lock-step hardware holds the bus
  while a slow disk catches up. Past ``max_unsent`` bytes waiting, ``write`` blocks:
  backpressure as the last resort.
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
the socket fills, what the producer has handed over stops advancing, so the recorder falls
behind and the lock-step hardware holds the bus (tests/bag/test_slow_writer.py). Unset or 0 in
normal use.
"""
from __future__ import annotations

import contextlib
import multiprocessing
import os
import pickle
import signal
import socket
import struct
import subprocess
import sys
import threading
import time
from collections import deque
from collections.abc import Iterable, Iterator, Mapping
from multiprocessing.connection import Connection
from pathlib import Path
from typing import Any

from ecat_arm.bag.writer import BagWriteError, Rosbag2McapWriter

BATCH = 256
MAX_UNSENT = 64 << 20  # bytes: ~25 s of the full graph's messages
_CLOSE_TIMEOUT = 60.0
_LENGTH = struct.Struct('!i')  # multiprocessing.Connection's framing of send_bytes
#: One framed message: channel id, payload length, log time, publish time; then the payload.
_FRAME = struct.Struct('<IIqq')
_MESSAGES, _REQUEST = b'M', b'R'  # first byte of what the producer sends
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
def sigint_deferred() -> Iterator[list[int]]:
    """On the main thread: a SIGINT during the block is handed to the handler it would have
    reached (KeyboardInterrupt by default) when the block ends; a second one at once. Yields the
    list of SIGINTs held (empty until one came): a loop can end the block at a point of its
    choosing."""
    caught: list[int] = []
    if threading.current_thread() is not threading.main_thread():
        yield caught  # signals are delivered to the main thread only
        return
    previous = signal.getsignal(signal.SIGINT)

    def defer(signum: int, frame: Any) -> None:
        if caught:
            raise KeyboardInterrupt
        caught.append(signum)

    signal.signal(signal.SIGINT, defer)
    try:
        yield caught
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
            block = conn.recv_bytes()
        except EOFError:  # the producer died: finalise what we have, tell nobody
            with contextlib.suppress(BagWriteError):
                writer.close()
            return
        if block[:1] == _MESSAGES:
            if not failed:
                try:
                    _write_block(writer, block, delay)
                except BagWriteError as exc:
                    failed = True
                    conn.send(('error', str(exc)))
            continue
        request = pickle.loads(block[1:])
        kind = request[0]
        if kind == 'close':
            break
        if failed:
            continue  # the error has been reported; drain until close
        try:
            if kind == 'topic':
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


def _write_block(writer: Rosbag2McapWriter, block: bytes, delay: float) -> None:
    """Write every framed message of a block (see ``_FRAME``), in order."""
    view = memoryview(block)
    unpack = _FRAME.unpack_from
    size = _FRAME.size
    offset = 1
    messages = []
    while offset < len(block):
        channel, length, log_ns, publish_ns = unpack(block, offset)
        offset += size
        messages.append((channel, bytes(view[offset:offset + length]), log_ns, publish_ns))
        offset += length
    if delay:
        time.sleep(delay * len(messages))
    write = writer.write
    for channel, data, log_ns, publish_ns in messages:
        write(channel, data, log_ns, publish_ns, exact=True)


class WriterProcess:
    """:class:`Rosbag2McapWriter`'s producer calls, served by a child process (see module
    docstring). Not thread-safe: one producer."""

    def __init__(self, bag_dir: Path | str, *, flush_period: float = 1.0,
                 batch: int = BATCH, max_unsent: int = MAX_UNSENT) -> None:
        # A fresh interpreter, not a fork of one holding PyBullet and BLAS threads, nor
        # multiprocessing's spawn, which re-imports the caller's main script.
        self._conn, child = multiprocessing.Pipe()
        self._process = subprocess.Popen(
            [sys.executable, '-m', 'ecat_arm.bag.writer_process', str(child.fileno()),
             str(bag_dir), repr(float(flush_period))], pass_fds=(child.fileno(),),
            start_new_session=True)  # no Ctrl-C of the terminal reaches it
        child.close()
        # The same socket, for sends that must not block (the Connection's own do).
        self._socket = socket.socket(fileno=os.dup(self._conn.fileno()))
        self.bag_dir = Path(bag_dir)
        self._batch_size = batch
        self._batch: list[bytes] = [_MESSAGES]
        self._batch_mark = -1
        self._pack = _FRAME.pack
        self._max_unsent = max_unsent
        self._unsent = bytearray()   # framed blocks the socket has not taken yet
        self._sent = self._queued = 0                # bytes, in total
        self._marks: deque[tuple[int, int]] = deque()  # (end in bytes queued, its mark)
        #: min(publish, log time) of the last message the child has been handed (-1: none).
        self.handed_over_ns = -1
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
        """Send a request after every message written before it (and with ``reply`` wait
        for the answer), as one uninterrupted step."""
        self._flush_batch(wait=True)
        block = _REQUEST + pickle.dumps(request)
        with sigint_deferred():
            if self._conn.poll():  # only errors arrive unasked
                self._reply()
            try:
                self._conn.send_bytes(block)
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
        batch = self._batch
        batch.append(self._pack(channel_id, len(data), log_time_ns, publish_time_ns))
        batch.append(data)
        self._batch_mark = min(publish_time_ns, log_time_ns)
        self.message_count += 1
        if len(batch) > 2 * self._batch_size:
            self._flush_batch()

    def _flush_batch(self, *, wait: bool = False) -> None:
        """Queue the batch as one block and send what the socket takes; ``wait``: all of it."""
        if self._error is not None:
            raise self._error
        if self._conn.poll():  # only errors arrive unasked: a write error of the child
            self._reply()
        if len(self._batch) > 1:
            block = b''.join(self._batch)
            self._batch = [_MESSAGES]
            self._unsent += _LENGTH.pack(len(block))
            self._unsent += block
            self._queued += _LENGTH.size + len(block)
            self._marks.append((self._queued, self._batch_mark))
        if self._unsent:
            with sigint_deferred():  # half a block would leave the stream unreadable
                self._push(wait or len(self._unsent) > self._max_unsent)

    def _push(self, wait: bool) -> None:
        unsent = self._unsent
        while unsent:
            try:
                n = self._socket.send(unsent, 0 if wait else socket.MSG_DONTWAIT)
            except BlockingIOError:
                break
            except (BrokenPipeError, ConnectionResetError):
                self._error = BagWriteError('the bag writer process died')
                raise self._error from None
            del unsent[:n]
            self._sent += n
        marks = self._marks
        while marks and marks[0][0] <= self._sent:
            self.handed_over_ns = marks.popleft()[1]

    def flush_if_due(self) -> None:
        """Send the partial batch and what waits (call when idle and on a timer; the child
        flushes the file on its own period)."""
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
                self._socket.close()
                self._conn.close()
                try:
                    self._process.wait(timeout=5.0)
                except subprocess.TimeoutExpired:
                    self._process.kill()
                    self._process.wait()


if __name__ == '__main__':
    _serve(Connection(int(sys.argv[1])), sys.argv[2], float(sys.argv[3]))
