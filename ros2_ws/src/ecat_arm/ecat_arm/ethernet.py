"""The Ethernet wire of the emulated EtherCAT segment: a network namespace with a veth pair,
raw sockets for ethertype 0x88A4, and the server that answers a master's frames.

A master (SOEM through pysoem) opens one end of a veth pair, the :class:`SegmentServer`
serves a :class:`~ecat_arm_core.esc.Segment` on the other; both ends live in a network
namespace of their own, so no host interface is touched: a named one (:func:`veth_namespace`,
``ip netns``, removed on exit), or the unnamed one the slaves' process makes for itself
(:func:`own_veth_pair`, gone with the last process or socket in it, so nothing outlives a
killed run). A thread enters a namespace with :func:`entered_namespace` (``setns(2)`` for the
calling thread only); a socket opened there stays in it after the thread leaves.

Frames (ETG.1000.4 5.1): the master sends from 01:01:01:01:01:01 to ff:ff:ff:ff:ff:ff with
ethertype 0x88A4; the segment returns the processed frame with the destination unchanged and
the source address with the locally administered bit (bit 1 of the first octet) set, as the
first ESC's port 0 does (SOEM's ``nicdrv.c`` reads that word for redundancy), padded to the
60-byte Ethernet minimum.

Needs CAP_NET_ADMIN and CAP_SYS_ADMIN (root) for the namespace and CAP_NET_RAW for the
sockets (:func:`check_wire_permissions`).
"""
from __future__ import annotations

import contextlib
import ctypes
import itertools
import os
import select
import socket
import subprocess
import threading
import time
from collections.abc import Callable, Iterator
from typing import Final

from ecat_arm_core.esc import MalformedFrame, Segment

ETHERTYPE_ECAT: Final = 0x88A4
_CLONE_NEWNET: Final = 0x40000000
_ETH_HEADER: Final = 14
_ETH_MIN_FRAME: Final = 60
_names = itertools.count()


class WireError(RuntimeError):
    """The EtherCAT wire could not be set up or brought up (one line: what failed)."""


def _ip(*args: str) -> None:
    try:
        result = subprocess.run(['ip', *args], capture_output=True, text=True, timeout=10)
    except FileNotFoundError:
        raise WireError('the EtherCAT wire needs the ip command (iproute2)') from None
    if result.returncode != 0:
        message = (result.stderr.strip().splitlines() or ['failed'])[-1]
        raise WireError(f'ip {" ".join(args)}: {message}')


#: The capabilities the wire needs (linux/capability.h): namespaces and links, raw sockets,
#: and setns/unshare of a network namespace.
_CAPABILITIES: Final = {'CAP_NET_ADMIN': 12, 'CAP_NET_RAW': 13, 'CAP_SYS_ADMIN': 21}


def check_wire_permissions() -> None:
    """PermissionError (one line) unless this process has the capabilities of the wire in its
    effective set: CAP_NET_ADMIN, CAP_NET_RAW and CAP_SYS_ADMIN (root has them, unless a
    container took them away)."""
    with open('/proc/self/status') as status:
        effective = next((int(line.split()[1], 16) for line in status
                          if line.startswith('CapEff:')), 0)
    missing = [name for name, bit in _CAPABILITIES.items() if not effective >> bit & 1]
    if missing:
        raise PermissionError(f'the EtherCAT wire needs {", ".join(_CAPABILITIES)} (root) for '
                              f'its network namespace and raw sockets; missing: '
                              f'{", ".join(missing)}')


def own_veth_pair(interface: str, peer: str) -> None:
    """Move the calling thread (at start-up: the process) into a network namespace of its own
    with the veth pair ``interface`` - ``peer``, both ends and lo up. The namespace has no name:
    it goes when the last process or socket in it does, so a killed run leaves nothing behind.
    Another process enters it through ``/proc/<pid>/ns/net`` (:func:`entered_namespace`)."""
    libc = ctypes.CDLL(None, use_errno=True)
    if libc.unshare(_CLONE_NEWNET) != 0:
        error = ctypes.get_errno()
        raise WireError(f'unshare(CLONE_NEWNET): {os.strerror(error)}')
    _ip('link', 'add', interface, 'type', 'veth', 'peer', 'name', peer)
    for name in ('lo', interface, peer):
        _ip('link', 'set', name, 'up')


@contextlib.contextmanager
def veth_namespace(prefix: str = 'ecat') -> Iterator[tuple[str, str, str]]:
    """A fresh network namespace holding a veth pair, both ends and lo up.

    Yields (namespace, master interface, segment interface); the namespace, and the pair
    with it, is deleted on exit, also after an error or a KeyboardInterrupt. Names carry the
    process id and a counter, so parallel runs do not collide.
    """
    tag = f'{os.getpid() % 100000}x{next(_names)}'
    namespace = f'{prefix}-{tag}'
    master, segment = f'em{tag}'[:15], f'es{tag}'[:15]
    _ip('netns', 'add', namespace)
    try:
        _ip('-n', namespace, 'link', 'add', master, 'type', 'veth', 'peer', 'name', segment)
        for interface in ('lo', master, segment):
            _ip('-n', namespace, 'link', 'set', interface, 'up')
        yield namespace, master, segment
    finally:
        with contextlib.suppress(WireError):
            _ip('netns', 'delete', namespace)


def _setns(fd: int) -> None:
    libc = ctypes.CDLL(None, use_errno=True)
    if libc.setns(fd, _CLONE_NEWNET) != 0:
        error = ctypes.get_errno()
        raise OSError(error, f'setns: {os.strerror(error)}')


@contextlib.contextmanager
def entered_namespace(name: str) -> Iterator[None]:
    """Run the calling thread in network namespace ``name`` (a name of ``ip netns``, or a path
    such as ``/proc/<pid>/ns/net``); back to its own one on exit."""
    own = os.open(f'/proc/self/task/{threading.get_native_id()}/ns/net', os.O_RDONLY)
    try:
        try:
            target = os.open(name if name.startswith('/') else f'/run/netns/{name}', os.O_RDONLY)
        except FileNotFoundError:
            raise ValueError(f'no network namespace {name!r}') from None
        try:
            _setns(target)
        finally:
            os.close(target)
        try:
            yield
        finally:
            _setns(own)
    finally:
        os.close(own)


def open_raw_socket(interface: str) -> socket.socket:
    """An AF_PACKET raw socket bound to ethertype 0x88A4 on ``interface``."""
    sock = socket.socket(socket.AF_PACKET, socket.SOCK_RAW, socket.htons(ETHERTYPE_ECAT))
    try:
        sock.bind((interface, ETHERTYPE_ECAT))
    except OSError:
        sock.close()
        raise
    return sock


class SegmentServer:
    """Answers the EtherCAT frames arriving on ``sock`` with ``segment``.

    ``clock()`` is the segment's time (s) for each frame. Counters: ``frames`` (EtherCAT frames
    received), ``malformed_frames`` (dropped as not well formed), ``process_seconds`` and
    ``max_process_seconds`` (time spent in ``Segment.process``); the cycle and lost frames are
    counted by the segment (``cycle_frames``, ``lost_frames``), ``cycle_process_seconds`` the
    time spent on cycle frames (their datagrams and the applications' cycle).
    """

    def __init__(self, segment: Segment, sock: socket.socket, clock: Callable[[], float]) -> None:
        self.segment = segment
        self.sock = sock
        self.clock = clock
        self.frames = 0
        self.malformed_frames = 0
        self.process_seconds = 0.0
        self.max_process_seconds = 0.0
        self.cycle_process_seconds = 0.0
        #: Called once a cycle frame is answered (or lost: not answered).
        self.after_cycle_frame: Callable[[], None] | None = None

    @property
    def cycle_frames(self) -> int:
        return self.segment.cycle_frames

    @property
    def lost_frames(self) -> int:
        return self.segment.lost_frames

    def serve_once(self, timeout: float) -> bool:
        """Serve one frame if one arrives within ``timeout`` s (True); else tick the
        watchdogs (False)."""
        readable, _, _ = select.select([self.sock], [], [], timeout)
        if not readable:
            self.segment.tick(self.clock())
            return False
        packet, address = self.sock.recvfrom(65536)
        if address[2] == socket.PACKET_OUTGOING or len(packet) < _ETH_HEADER:
            return True
        if packet[12] << 8 | packet[13] != ETHERTYPE_ECAT:
            return True
        self.frames += 1
        started = time.perf_counter()
        cycles = self.segment.cycle_frames
        try:
            reply = self.segment.process(packet[_ETH_HEADER:], self.clock())
        except MalformedFrame:  # dropped and counted; the application's own errors propagate
            self.malformed_frames += 1
            return True
        spent = time.perf_counter() - started
        cycle = self.segment.cycle_frames != cycles
        if cycle:
            self.cycle_process_seconds += spent
        self.process_seconds += spent
        self.max_process_seconds = max(self.max_process_seconds, spent)
        if reply is not None:
            source = bytes([packet[6] | 0x02]) + packet[7:12]
            frame = packet[0:6] + source + packet[12:14] + reply
            self.sock.send(frame.ljust(_ETH_MIN_FRAME, b'\x00'))
        if cycle and self.after_cycle_frame is not None:
            self.after_cycle_frame()
        return True

    def serve_forever(self, stop: threading.Event, poll: float = 0.005) -> None:
        """Serve until ``stop`` is set (checked every ``poll`` s when idle)."""
        while not stop.is_set():
            self.serve_once(poll)
