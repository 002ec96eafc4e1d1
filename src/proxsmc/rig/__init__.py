"""Closing the loop with a rig: the protocol, the rig emulator and the controller loop.

- :mod:`proxsmc.rig.protocol`: the packets (little-endian float64 only) and ``[io]``;
- :mod:`proxsmc.rig.emulator`: ``proxsmc rig``, the scenario's plant behind a UDP socket;
- :mod:`proxsmc.rig.loop`: ``proxsmc run`` / :func:`proxsmc.run`, the controller loop;
- :mod:`proxsmc.rig.transport`: :class:`Rig` (UDP, a Python callable, your own link).

Only the protocol is imported eagerly (the scenario loader reads ``[io]`` with it).
"""

from .protocol import IoSettings, command_size, measurement_size

_LAZY = {"PlantEmulator": "emulator", "RigFaults": "emulator", "RigServer": "emulator",
         "FLAGS": "loop", "LOG_COLUMNS": "loop", "RigResult": "loop", "run": "loop",
         "CallableRig": "transport", "Rig": "transport", "UdpRig": "transport"}

__all__ = ["IoSettings", "command_size", "measurement_size", *_LAZY]


def __getattr__(name):
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(f"{__name__}.{_LAZY[name]}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
