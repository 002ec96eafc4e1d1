"""Excitation design: an input sequence to play on a rig for identification.

Pressure (input) steps of random length that alternate up and down, so that a
PMA contracts and extends (both damping modes), plus a random-phase multisine
over 0.3-15 Hz; the sum stays inside the plant's input limits.  Seeded: the
same arguments give the same file.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from ..params import ParameterError
from ..plants import PLANTS, Plant
from .data import IdentificationError

__all__ = ["design_excitation", "write_excitation", "HOLD_S", "BAND_HZ", "N_SINES",
           "SINE_SHARE", "MAX_SAMPLES"]

HOLD_S = (0.4, 1.5)  # step hold times [s]: several of the PMA's slow time constant (0.2 s)
BAND_HZ = (0.3, 15.0)  # multisine band [Hz]
N_SINES = 12
SINE_SHARE = 0.1  # multisine peak, as a share of the input range
MAX_SAMPLES = 10**7  # samples of a designed record (2.8 h at 1 kHz; a CSV of about 0.4 GB)


def _limits(plant, u_min, u_max):
    if isinstance(plant, Plant):
        lo, hi = plant.u_min, plant.u_max
    else:
        if plant not in PLANTS:
            from ..params import suggest

            raise IdentificationError(f"--design: unknown plant type '{plant}'"
                                      + suggest(str(plant), PLANTS)
                                      + f"; known: {', '.join(PLANTS)}")
        f = {f.name: f for f in dataclasses.fields(PLANTS[plant])}
        lo, hi = f["u_min"].default, f["u_max"].default
    lo = lo if u_min is None else float(u_min)
    hi = hi if u_max is None else float(u_max)
    if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
        raise IdentificationError(f"input limits must be finite with u_min < u_max, got "
                                  f"[{float(lo):g}, {float(hi):g}]")
    return lo, hi


def design_excitation(plant="pma", duration: float = 30.0, T: float = 1e-3, seed: int = 0,
                      u_min: float | None = None, u_max: float | None = None):
    """Times ``t = k T`` (k = 0..N, N T = duration) [s] and inputs ``u`` [u-unit].

    Parameters
    ----------
    plant : str or Plant
        Plant type (its default input limits) or a plant (its limits).
    duration : float
        Record length [s], at least 4 s (a few steps each way).
    T : float
        Sample period [s].
    seed : int
        Random seed of the step times, levels and multisine phases.
    u_min, u_max : float, optional
        Input limits overriding the plant's [u-unit].
    """
    lo, hi = _limits(plant, u_min, u_max)
    for name, v in (("duration", duration), ("T", T)):
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v) \
                or v <= 0:
            raise IdentificationError(f"--{name if name != 'T' else 'period'} must be a "
                                      f"positive number, got {v!r}")
    if duration < 4.0:
        raise IdentificationError(f"--duration must be at least 4 s, got {duration!r}")
    if T > 1.0 / (10.0 * BAND_HZ[1]):  # ten samples per period of the fastest tone
        raise IdentificationError(f"--period {T:g} s is too long for a {BAND_HZ[1]:g} Hz "
                                  f"multisine (at most {1 / (10 * BAND_HZ[1]):.4g} s)")
    if duration / T > MAX_SAMPLES:
        raise IdentificationError(f"--duration {duration:g} s at --period {T:g} s is "
                                  f"{duration / T:.3g} samples; a designed record has at most "
                                  f"{MAX_SAMPLES:.0e} (shorten --duration or lengthen --period)")
    n = int(round(duration / T))
    t = np.arange(n + 1) * T
    rng = np.random.default_rng(seed)
    amp = SINE_SHARE * (hi - lo)
    return t, _steps(t, lo + amp, hi - amp, rng) + _multisine(t, amp, rng)


def _steps(t, lo, hi, rng):
    u = np.empty_like(t)
    level, k, up = 0.5 * (lo + hi), 0, True
    while k < len(t):
        hold = int(round(rng.uniform(*HOLD_S) / (t[1] - t[0])))
        u[k:k + hold] = level
        k += hold
        # next level on the other side: up, then down (both directions of motion)
        level = rng.uniform(level + 0.15 * (hi - level), hi) if up else \
            rng.uniform(lo, level - 0.15 * (level - lo))
        up = not up
    return u


def _multisine(t, amp, rng):
    f = np.geomspace(*BAND_HZ, N_SINES)
    ph = rng.uniform(0.0, 2.0 * np.pi, N_SINES)
    s = np.zeros_like(t)
    for fk, pk in zip(f, ph, strict=True):  # one tone at a time: memory of one record
        s += np.sin(2.0 * np.pi * fk * t + pk)
    return amp * s / np.max(np.abs(s))


def write_excitation(path, t, u) -> None:
    """CSV with the header ``t,u`` (full precision, atomic write)."""
    from ..simulate import atomic_write

    arr = np.column_stack([t, u])

    def write(fh):
        fh.write("t,u\n")
        np.savetxt(fh, arr, delimiter=",", fmt="%.17g")

    try:
        atomic_write(path, write)
    except OSError as exc:
        raise ParameterError(f"cannot write '{path}': {exc.strerror or exc}") from None
