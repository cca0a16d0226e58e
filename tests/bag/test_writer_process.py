"""WriterProcess: the bag writer in a child process gives the same bag as writing in line, and
neither a dead writer nor a dead producer loses what was handed over silently."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap

import pytest

from ecat_arm.bag.reader import BagReader
from ecat_arm.bag.writer import BagWriteError, Rosbag2McapWriter
from ecat_arm.bag.writer_process import WriterProcess
from ecat_arm.joint_state_codec import JointStateCodec

CODEC = JointStateCodec(['joint1', 'joint2'])


def _messages(n: int) -> list[tuple[str, bytes, int]]:
    out = []
    for k in range(n):
        data = CODEC.encode(0, k * 1000, position=(k * 0.1, -k * 0.1), velocity=(1.0, 2.0),
                            effort=(float(k), 0.5))
        out.append(('/a' if k % 3 else '/b', data, k * 1000))
    return out


def _write(writer, messages) -> None:
    channels = {t: writer.add_topic(t, 'sensor_msgs/msg/JointState') for t in ('/a', '/b')}
    writer.add_run_info(experiment='name: x\n', run_parameters='hardware: {}\n',
                        git_revision='abc')
    for topic, data, t_ns in messages:
        writer.write(channels[topic], data, t_ns, t_ns, exact=True)
    writer.close()


def test_the_child_writes_the_same_messages_in_the_same_order_as_the_writer_in_line(tmp_path):
    messages = _messages(1000)  # several batches and a partial one
    _write(Rosbag2McapWriter(tmp_path / 'inline'), messages)
    _write(WriterProcess(tmp_path / 'child', batch=64), messages)
    inline, child = BagReader(tmp_path / 'inline'), BagReader(tmp_path / 'child')
    assert child.message_count == inline.message_count == 1000
    for topic in ('/a', '/b'):
        t_i, _, data_i = inline.raw(topic)
        t_c, _, data_c = child.raw(topic)
        assert t_c.tolist() == t_i.tolist()
        assert data_c == data_i
    assert child.run_info().git_revision == 'abc'
    assert '  message_count: 1000\n' in (tmp_path / 'child' / 'metadata.yaml').read_text()


def test_a_non_empty_bag_directory_is_refused_with_the_writers_reason(tmp_path):
    (tmp_path / 'x').mkdir()
    (tmp_path / 'x' / 'f').write_text('')
    with pytest.raises(ValueError, match='not empty'):
        WriterProcess(tmp_path / 'x')


def test_a_killed_writer_is_a_bag_write_error_not_a_hang(tmp_path):
    writer = WriterProcess(tmp_path / 'b', batch=8)
    channel = writer.add_topic('/a', 'sensor_msgs/msg/JointState')
    os.kill(writer._process.pid, signal.SIGKILL)
    writer._process.wait()
    with pytest.raises(BagWriteError, match='died'):
        for _, data, t_ns in _messages(100):
            writer.write(channel, data, t_ns, t_ns)
        writer.close()


def test_when_the_producer_dies_the_child_finalises_what_it_was_sent(tmp_path):
    script = textwrap.dedent(f'''
        import os
        from ecat_arm.bag.writer_process import WriterProcess
        from ecat_arm.joint_state_codec import JointStateCodec
        codec = JointStateCodec(['joint1'], with_position=False, with_velocity=False)
        w = WriterProcess({str(tmp_path / 'b')!r}, batch=10)
        ch = w.add_topic('/a', 'sensor_msgs/msg/JointState')
        for k in range(105):
            w.write(ch, codec.encode(0, k, effort=(float(k),)), k, k)
        print(w._process.pid, flush=True)
        os._exit(0)  # no close(): the batch of 5 not yet sent is lost, the 100 sent are kept
    ''')
    out = subprocess.run([sys.executable, '-c', script], capture_output=True, text=True,
                         timeout=60, check=True)
    child = int(out.stdout.split()[0])
    for _ in range(200):  # the child finalises on end-of-file and exits
        try:
            os.kill(child, 0)
        except ProcessLookupError:
            break
        subprocess.run(['sleep', '0.05'], check=True)
    reader = BagReader(tmp_path / 'b')
    assert reader.message_count == 100
    assert (tmp_path / 'b' / 'metadata.yaml').exists()  # finalised, not just flushed


def test_a_stalled_child_never_blocks_the_producer_and_gets_everything_later(tmp_path):
    """The child stopped (SIGSTOP, a disk that hangs): write() and flush_if_due() go on without
    blocking, handed_over_ns stays at what the socket took, and once the child runs again the
    bag has every message in order. A write that blocked would hang this test."""
    payload = b'\x00\x01\x00\x00' + bytes(4096)
    n = 2000                                      # ~8 MB: far more than a socket buffer holds
    writer = WriterProcess(tmp_path / 'stalled', batch=16)
    channel = writer.add_topic('/big', 'std_msgs/msg/ByteMultiArray')
    os.kill(writer._process.pid, signal.SIGSTOP)
    try:
        for k in range(n):
            writer.write(channel, payload, k, k)
        writer.flush_if_due()
        assert 0 <= writer.handed_over_ns < n - 1  # the rest waits in memory, none lost
        writer.flush_if_due()                      # a retry while stalled: still no blocking
    finally:
        os.kill(writer._process.pid, signal.SIGCONT)
    assert writer.close() == n
    stamps, _, data = BagReader(tmp_path / 'stalled').raw('/big')
    assert stamps.tolist() == list(range(n)) and all(d == payload for d in data)


def test_past_max_unsent_the_producer_waits_for_the_child(tmp_path):
    """Backpressure as the last resort: the child stopped, at most 64 kB (and the block being
    queued) wait in memory; the write that goes past it waits until the child takes it (a
    watcher lets the child run again once it sees that much waiting)."""
    import threading
    limit = 64 * 1024
    writer = WriterProcess(tmp_path / 'bounded', batch=16, max_unsent=limit)
    channel = writer.add_topic('/big', 'std_msgs/msg/ByteMultiArray')
    payload = b'\x00\x01\x00\x00' + bytes(4096)
    block = 16 * (len(payload) + 24) + 8
    os.kill(writer._process.pid, signal.SIGSTOP)
    done = threading.Event()

    def resume_when_full() -> None:
        while not done.is_set():
            if len(writer._unsent) > limit:
                os.kill(writer._process.pid, signal.SIGCONT)
                return
            done.wait(0.001)

    watcher = threading.Thread(target=resume_when_full)
    watcher.start()
    try:
        for k in range(2000):
            writer.write(channel, payload, k, k)
            assert len(writer._unsent) <= limit + block
    finally:
        done.set()
        watcher.join()
        os.kill(writer._process.pid, signal.SIGCONT)
    assert writer.close() == 2000
