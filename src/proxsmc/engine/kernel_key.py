"""The compile-time choices of a lockstep kernel, and where a kernel module reads them.

A specialized kernel is the template :mod:`proxsmc.engine.lockstep` copied byte for byte into
the cache folder and imported as ``proxsmc._kernels.<slug>``
(:func:`proxsmc.engine.specialize.module_for`, which records the module's key in
:data:`KERNEL_KEYS` first); the template's constants block reads them back with
:func:`key_of` its module name.  Imported as itself, the template gets the generic
kernel's defaults.  (numba compiles a module's globals as constants: the branches on them
fold away.)
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["KernelKey", "JointKey", "KERNEL_KEYS", "key_of"]

KERNEL_KEYS: dict = {}  # kernel module name -> its KernelKey


@dataclass(frozen=True)
class KernelKey:
    """The compile-time choices of a kernel (ints are the laws' type codes)."""

    ptype: int
    mtype: int
    ctype: int
    dtype: int
    method: int
    vel: int
    noise: bool
    faults: bool
    est: int = -1  # the controller's estimator of f + d (controllers.EST_*; -1: any)
    # a hash of the source of a component registered at run time (not one of proxsmc's):
    # its kernels are its own (the generic kernel knows proxsmc's components only)
    source: str = ""

    def slug(self) -> str:
        def n(x):
            return str(x).replace("-", "m")

        return (f"p{n(self.ptype)}_m{n(self.mtype)}_c{n(self.ctype)}_d{n(self.dtype)}"
                f"_i{self.method}_v{self.vel}_n{int(self.noise)}_f{int(self.faults)}"
                f"_e{n(self.est)}" + (f"_s{self.source}" if self.source else ""))

    def kind(self):
        """The key as the kernel's ``kind`` argument (what the generic kernel reads)."""
        import numpy as np

        return np.array([self.ptype, self.mtype, self.ctype, self.dtype, self.method,
                         self.vel, int(self.noise), int(self.faults)], dtype=np.int64)


def key_of(module_name: str):
    """The :class:`KernelKey` of the kernel module ``module_name``; None for the template
    imported as itself (the generic kernel, which reads the key from its ``kind`` argument
    at run time)."""
    return KERNEL_KEYS.get(module_name)


@dataclass(frozen=True)
class JointKey:
    """The compile-time choices of an n-joint kernel (:mod:`proxsmc.engine.joints` specialized:
    the plant's, the model's and the law's codes, the law's estimator, the disturbance kind,
    the velocity mode when every joint has the same one (-1: each joint's own, read at run
    time), whether noise and faults are present, whether the law goes through the model term
    and the ball proxy, and the number of joints ``n``, a constant there, so that LLVM
    unrolls the loops over joints).  Only built-in components: a Python robot or law runs
    interpreted."""

    jtype: int
    mtype: int
    ctype: int
    est: int
    dk: int
    vel: int
    noise: bool
    faults: bool
    through_model: bool
    ball: bool
    n: int

    def slug(self) -> str:
        def n(x):
            return str(x).replace("-", "m")

        return (f"j{n(self.jtype)}_m{n(self.mtype)}_c{n(self.ctype)}_e{n(self.est)}"
                f"_d{n(self.dk)}_v{n(self.vel)}_n{int(self.noise)}_f{int(self.faults)}"
                f"_t{int(self.through_model)}_b{int(self.ball)}_n{self.n}")
