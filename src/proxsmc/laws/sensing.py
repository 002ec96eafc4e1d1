"""The velocity measurement of the measurement chain, written once.

:func:`velocity_measure` is the one call site of the loop that turns the (noisy, faulty)
sampled position and velocity into the velocity the controller reads.  A new velocity
mode (an observer, a filtered difference) is a new ``VEL_*`` constant, a branch here and,
if it needs memory, entries of the per-run state vector ``vs`` (``N_VSTATE`` long,
zeros at the start of a run).
"""

from __future__ import annotations

from .._jit import jit

VEL_TRUE, VEL_DIFF = 0, 1
VELOCITY_MODES = {"true": VEL_TRUE, "difference": VEL_DIFF}
# per-run state of the velocity measurement: the previous measured position
VS_QPREV = 0
N_VSTATE = 1


@jit(inline=True)
def velocity_measure(mode, k, qm, vm, T, vs):
    """The measured velocity at sample k from the measured position ``qm`` and velocity
    ``vm``: ``vm`` itself (VEL_TRUE) or the backward difference of ``qm`` over the period
    T (VEL_DIFF; ``vm`` at k = 0).  Updates ``vs``."""
    if mode == VEL_DIFF:
        if k > 0:
            vm = (qm - vs[VS_QPREV]) / T
        vs[VS_QPREV] = qm
    return vm
