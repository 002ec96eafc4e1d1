"""The fault kinds' descriptor base class: a window in time and the kind's parameters."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from ..params import check_fields, param


@dataclass(frozen=True, kw_only=True)
class Window:
    """A fault kind's descriptor: its ``[faults]`` key ``name``, its index in the compiled
    fault vector and bit mask (``index``: the ``F_*`` of :mod:`proxsmc.engine.record`, where
    the loop applies it), its window and parameters (the dataclass fields, with units), the
    parameter the loop reads and its place in the vector (``slot``: (field, ``FP_*``)), and
    for the faults drawn into the measurement noise beforehand, :meth:`draw`; for those the
    loop applies, their ``stage`` ("measurement" or "actuator") and compiled step ``law``
    (:data:`proxsmc.engine.record.MEASURE_ARGS`, :data:`~proxsmc.engine.record.ACTUATE_ARGS`),
    which :func:`proxsmc.engine.record.faulty_measurement` and
    :func:`~proxsmc.engine.record.faulty_actuator` call in their fixed order."""

    name: ClassVar[str] = ""
    index: ClassVar[int] = -1
    slot: ClassVar[tuple[str, int] | None] = None
    drawn: ClassVar[bool] = False  # drawn into the noise by :meth:`draw`
    stage: ClassVar[str] = ""  # where the loop applies it: "measurement" or "actuator"
    law: ClassVar[Any] = None  # its compiled step there

    start: float = param("s", "when the fault begins", lo=0.0)
    duration: float | None = param("s", "how long it lasts (omitted: to the end of the run)",
                                   None, lo=0.0, lo_open=True)

    def __post_init__(self):
        check_fields(self)

    @property
    def span(self) -> float:
        return math.inf if self.duration is None else self.duration

    def mask(self, t: np.ndarray) -> np.ndarray:
        """Samples inside the window (same rule as ``engine.fault_on``)."""
        tol = 1e-9 * (t[1] - t[0]) if len(t) > 1 else 0.0
        return (t >= self.start - tol) & (t < self.start + self.span - tol)

    def draw(self, rng: np.random.Generator, t: np.ndarray, out: np.ndarray) -> None:
        """Add this fault to the measurement noise ``out`` (2, len(t)), drawing from
        ``rng`` (the drawn kinds, in the order of the vector)."""
