"""The rig protocol: little-endian IEEE doubles only, and the ``[io]`` scenario table.

Both directions are flat arrays of little-endian float64 (no header, no padding), so
Simulink's Pack/Unpack blocks and any C target read them directly:

- measurement (rig to controller): ``[seq, t, q_1..q_n, qdot_1..qdot_n]``, ``2 + 2 n``
  doubles; ``qdot_i = NaN`` where the rig measures no velocity;
- command (controller to rig): ``[seq, u_1..u_n]``, ``1 + n`` doubles.

``seq`` counts samples (an integer held in a double); ``t = seq T`` is the sample's time
[s].  The controller opens the exchange with the command ``[-1, NaN..]``; the rig answers
with measurement 0.  A command whose ``seq`` is below the rig's current sample asks it to
send that sample's measurement again (a lost packet, a timeout's safe output).
A scalar plant has ``n = 1``; an n-joint robot sends its n joints (``proxsmc rig`` /
``proxsmc run`` of a robot scenario).
"""

from __future__ import annotations

import ipaddress
import math
import socket
import struct
from dataclasses import dataclass

from ..params import ParameterError, check_fields, param

__all__ = ["IoSettings", "measurement_size", "command_size", "pack", "unpack",
           "parse_address", "OPEN_SEQ"]

OPEN_SEQ = -1.0  # the seq of the command that opens the exchange
MAX_SEQ = 2.0 ** 53  # integers above are not exact in a double


def measurement_size(n: int = 1) -> int:
    """Doubles in a measurement of ``n`` joints: ``[seq, t, q.., qdot..]``."""
    return 2 + 2 * n


def command_size(n: int = 1) -> int:
    """Doubles in a command of ``n`` joints: ``[seq, u..]``."""
    return 1 + n


_STRUCTS: dict[int, struct.Struct] = {}


def _struct(count: int) -> struct.Struct:
    s = _STRUCTS.get(count)
    if s is None:
        s = _STRUCTS[count] = struct.Struct(f"<{count}d")
    return s


def pack(values) -> bytes:
    """A flat sequence of numbers as little-endian float64 bytes."""
    return _struct(len(values)).pack(*values)


def unpack(data: bytes, count: int) -> tuple[float, ...] | None:
    """``count`` little-endian doubles from ``data``, or None when its length is not
    ``8 count`` bytes."""
    if len(data) != 8 * count:
        return None
    return _struct(count).unpack(data)


def valid_seq(seq: float) -> bool:
    """A sample counter: a whole number in [-1, 2^53]."""
    return math.isfinite(seq) and seq == math.floor(seq) and -1.0 <= seq <= MAX_SEQ


@dataclass(frozen=True, kw_only=True)
class IoSettings:
    """The scenario's ``[io]`` table: where the rig is and the watchdog's settings.

    The rig listens on ``rig_host:rig_port``; the controller loop binds
    ``listen_host:listen_port`` (port 0: any free port) and accepts measurements from the
    rig's address only.  Both hosts default to the loopback address: a loop that drives an
    actuator does not listen on a network unless told to.
    """

    rig_host: str = param("-", "address of the rig (proxsmc rig listens there)", "127.0.0.1",
                          kind=str)
    rig_port: int = param("-", "UDP port of the rig", 9000, kind=int, lo=1, hi=65535)
    listen_host: str = param("-", "address the controller loop binds", "127.0.0.1", kind=str)
    listen_port: int = param("-", "UDP port the controller loop binds (0: any free port)", 0,
                             kind=int, lo=0, hi=65535)
    timeout: float = param("s", "watchdog: longest wait for a valid measurement before the "
                           "safe output is sent", 0.05, lo=0.0, lo_open=True)
    max_timeouts: int = param("-", "consecutive timeouts after which the loop stops (safe "
                              "output sent, non-zero exit)", 20, kind=int, lo=1)

    def __post_init__(self):
        check_fields(self, "io")
        for key in ("rig_host", "listen_host"):
            host = getattr(self, key)
            if not host or any(c.isspace() for c in host):
                raise ParameterError(f"io.{key} must be a host name or IP address, got "
                                     f"{host!r}")

    def to_dict(self) -> dict:
        return {"rig_host": self.rig_host, "rig_port": self.rig_port,
                "listen_host": self.listen_host, "listen_port": self.listen_port,
                "timeout": self.timeout, "max_timeouts": self.max_timeouts}


def parse_address(text: str, what: str = "address") -> tuple[str, int]:
    """``HOST:PORT`` (``[v6]:PORT`` for IPv6) -> (host, port); a ParameterError naming
    ``what`` otherwise."""
    if not isinstance(text, str) or ":" not in text:
        raise ParameterError(f"{what} must be HOST:PORT, got {text!r}")
    host, _, port = text.rpartition(":")
    if host.startswith("[") and host.endswith("]"):
        host = host[1:-1]
    try:
        p = int(port)
    except ValueError:
        raise ParameterError(f"{what}: port must be an integer, got {port!r}") from None
    if not 0 <= p <= 65535 or not host:
        raise ParameterError(f"{what} must be HOST:PORT with a port in 0..65535, got {text!r}")
    return host, p


def resolve(host: str, port: int, what: str) -> tuple[str, int]:
    """(ip, port) of ``host`` (a name resolved once, IPv4), so that the source address of
    every packet can be compared with it exactly."""
    try:
        ip = str(ipaddress.ip_address(host))
    except ValueError:
        try:
            ip = socket.gethostbyname(host)
        except OSError as exc:
            raise ParameterError(f"{what}: cannot resolve host {host!r} ({exc})") from None
    return ip, int(port)
