"""Faults and imperfections of a real rig, injected into a simulation (table ``[faults]``).

Each fault is a sub-table with a ``start`` time and a ``duration`` (s; omit the
duration for "until the end") and its own parameters::

    [faults]
    seed = 3
    noise_burst = { start = 1.0, duration = 0.5, std_q = 1e-4, std_qdot = 0.01 }
    spikes = { start = 2.0, duration = 1.0, magnitude = 0.005, rate = 5.0 }
    dropout = { start = 3.0, duration = 0.2, probability = 1.0 }
    stuck = { start = 4.0, duration = 0.3 }
    delay = { start = 0.0, samples = 3 }
    quantization = { start = 0.0, step = 1e-5 }
    rate_limit = { start = 0.0, rate = 2000.0 }
    valve = { start = 0.0, tau = 0.02 }
    load_change = { start = 5.0, duration = 2.0, mass = 12.0 }

Each kind is a module of this package holding its descriptor and its law: noise bursts,
spikes and dropouts are drawn, seeded, into the measurement noise; the others are compiled
steps the simulation loop applies in a fixed order (:mod:`proxsmc.engine.record`,
:mod:`proxsmc.engine.lockstep`, whose kernels for runs without faults have no fault code).
The schedule and the registry of the kinds: :mod:`~proxsmc.faults.schedule`.
The trajectory's ``faults`` column is the bit mask of the faults active at each
sample (:data:`FAULT_BITS`).
"""

from __future__ import annotations

# the kinds and their checks stay importable here, as before (not API)
from .base import Window  # noqa: F401
from .delay import Delay  # noqa: F401
from .dropout import Dropout  # noqa: F401
from .noise_burst import NoiseBurst  # noqa: F401
from .quantization import Quantization  # noqa: F401
from .rate_limit import RateLimit  # noqa: F401
from .schedule import _KINDS, FAULT_BITS, FAULT_KINDS, Faults, check_kinds, fault_names  # noqa: F401
from .spikes import Spikes  # noqa: F401
from .stuck import Stuck  # noqa: F401
from .valve import Valve  # noqa: F401

__all__ = ["Faults", "FAULT_BITS", "FAULT_KINDS", "fault_names"]
