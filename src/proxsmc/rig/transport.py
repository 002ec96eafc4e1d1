"""How the controller loop talks to its rig: :class:`Rig` and its UDP and Python forms.

A :class:`Rig` moves the protocol's packets (bytes of little-endian doubles, see
:mod:`proxsmc.rig.protocol`); the loop validates every packet itself.  Subclass it to put
the loop on another link (a serial port, a fieldbus master): implement ``send`` and
``receive``, and count in ``foreign`` what came from anyone but the rig.
"""

from __future__ import annotations

import collections
import select
import socket

import numpy as np

from ..params import ParameterError
from .protocol import command_size, pack, resolve, unpack

__all__ = ["Rig", "UdpRig", "CallableRig"]


class Rig:
    """Base of the loop's transports.

    ``open()`` once before the first packet, ``send(data)`` one command, ``receive(timeout)``
    the next packet from the rig (bytes) or None when none came within ``timeout`` [s],
    ``close()`` at the end.  ``foreign`` counts the packets the transport refused because
    they came from another address."""

    foreign: int = 0

    def open(self) -> None:
        """Get ready (bind a socket, open a port)."""

    def send(self, data: bytes) -> None:
        raise NotImplementedError

    def receive(self, timeout: float) -> bytes | None:
        raise NotImplementedError

    def close(self) -> None:
        """Release the link."""

    def describe(self) -> str:
        return type(self).__name__


class UdpRig(Rig):
    """The rig at ``host:port`` over UDP; the loop binds ``listen`` (default 127.0.0.1, any
    free port).  Only packets whose source is exactly the rig's address are returned; the
    others are counted in ``foreign`` and never used."""

    def __init__(self, host: str = "127.0.0.1", port: int = 9000,
                 listen: tuple[str, int] = ("127.0.0.1", 0)):
        self.rig = resolve(host, port, "rig")
        if self.rig[1] == 0:
            raise ParameterError("rig port must be in 1..65535, got 0")
        self.listen = resolve(listen[0], listen[1], "listen")
        self.foreign = 0
        self.sock = None

    def open(self) -> None:
        fam = socket.AF_INET6 if ":" in self.rig[0] else socket.AF_INET
        self.sock = socket.socket(fam, socket.SOCK_DGRAM)
        try:
            self.sock.bind(self.listen)
        except OSError as exc:
            self.sock.close()
            self.sock = None
            raise ParameterError(f"cannot bind {self.listen[0]}:{self.listen[1]} "
                                 f"({exc.strerror or exc})") from None
        self.sock.setblocking(False)

    @property
    def address(self):
        """The loop's own bound (host, port)."""
        return self.sock.getsockname()[:2]

    def send(self, data: bytes) -> None:
        try:
            self.sock.sendto(data, self.rig)
        except BlockingIOError:
            pass  # a full send buffer: the packet is lost, as on a wire
        except OSError:
            pass  # the rig unreachable for now (ICMP): the watchdog handles silence

    def receive(self, timeout: float) -> bytes | None:
        sock = self.sock
        import time

        end = time.perf_counter() + max(timeout, 0.0)
        while True:
            try:
                data, addr = sock.recvfrom(4096)
            except BlockingIOError:
                left = end - time.perf_counter()
                if left <= 0.0:
                    return None
                r, _, _ = select.select([sock], [], [], left)
                if not r:
                    return None
                continue
            except OSError:
                return None
            if addr[0] == self.rig[0] and addr[1] == self.rig[1]:
                return data
            self.foreign += 1

    def close(self) -> None:
        if self.sock is not None:
            self.sock.close()
            self.sock = None

    def describe(self) -> str:
        return f"udp {self.rig[0]}:{self.rig[1]}"


class CallableRig(Rig):
    """A rig that is a Python callable: ``fn(seq, u)`` receives each command (``seq`` an
    int, ``u`` an array of n inputs; the opening has ``seq = -1`` and NaN inputs) and
    returns the next measurement ``(seq, t, q_1..q_n, qdot_1..qdot_n)``, or None for no
    answer.  It has no clock: ``receive`` never waits."""

    def __init__(self, fn, n: int = 1):
        if not callable(fn):
            raise ParameterError(f"CallableRig needs a callable fn(seq, u), got "
                                 f"{type(fn).__name__}")
        self.fn = fn
        self.n = int(n)
        self.foreign = 0
        self._queue: collections.deque = collections.deque()

    def send(self, data: bytes) -> None:
        vals = unpack(data, command_size(self.n))
        out = self.fn(int(vals[0]), np.array(vals[1:]))
        if out is not None:
            self._queue.append(pack([float(x) for x in out]))

    def receive(self, timeout: float) -> bytes | None:
        return self._queue.popleft() if self._queue else None

    def describe(self) -> str:
        return f"callable {getattr(self.fn, '__name__', type(self.fn).__name__)}"
