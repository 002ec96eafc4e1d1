"""Kernels specialized per plant, model, law, disturbance, integrator and feature set.

:func:`kernel` returns the lockstep loop of :mod:`proxsmc.engine.lockstep` for one
:class:`KernelKey`, either

- *generic*: the template module itself (``GENERIC = True``), which reads the key from its
  ``kind`` argument and dispatches at run time: one compile serves every run; or
- *specialized*: the template copied byte for byte into the cache folder (keyed by the
  laws' sources, see :mod:`proxsmc._jit`) and imported under the key's name, from which
  its constants block reads the key (:mod:`proxsmc.engine.kernel_key`), so numba compiles
  it with the key's values as constants and caches it on disk.  numba prunes its branches
  on them before typing, and the codes it passes on reach the laws' dispatch tables as
  constants (:func:`proxsmc._jit.dispatch`): it compiles only the plant, law, estimator,
  integrator and features the key uses.

Both are the same source, without fastmath: they give the same bits.  ``PROXSMC_KERNELS``
chooses: ``auto`` (default: the key's specialized kernel, which compiles only what the run
uses, except for the calls of fewer than :data:`SPECIALIZE_LANES` runs made within
:func:`many_kinds`, a job that declares it runs many kinds of runs, which all share the
generic kernel, compiled once; the choice depends on the call and its job only, never on
what the cache folder holds), ``generic`` or ``specialized``.  Only the kernels a process
uses are compiled, when first used.
"""

from __future__ import annotations

import contextlib
import importlib.util
import os
import shutil
import sys
from pathlib import Path

from .. import _jit
from . import lockstep
from .kernel_key import KERNEL_KEYS, JointKey, KernelKey

__all__ = ["KernelKey", "JointKey", "kernel", "joint_runner", "module_for", "many_kinds",
           "SPECIALIZE_LANES"]

SPECIALIZE_LANES = 256
KERNELS = os.environ.get("PROXSMC_KERNELS", "auto")
if KERNELS not in ("auto", "generic", "specialized"):
    raise ValueError(f"PROXSMC_KERNELS must be auto, generic or specialized, got {KERNELS!r}")

_MODULES: dict = {}


def _folder() -> Path:
    return Path(_jit.CACHE_DIR) / "kernels"


def _template(key):
    """The template module a key specializes: :mod:`proxsmc.engine.lockstep` (a
    :class:`KernelKey`) or :mod:`proxsmc.engine.joints` (a :class:`JointKey`)."""
    if isinstance(key, JointKey):
        from . import joints

        return joints
    return lockstep


def _path(key) -> Path:
    stem = Path(_template(key).__file__).stem
    return _folder() / f"{stem}_{key.slug()}.py"


def module_for(key: KernelKey | JointKey):
    """The specialized module of ``key`` (its template written to the cache folder on first
    use)."""
    mod = _MODULES.get(key)
    if mod is not None:
        return mod
    path = _path(key)
    if not path.exists():  # the template itself, byte for byte (the cache folder's name
        # hashes the laws' sources: a copy there is always of the template of this code)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".{os.getpid()}.tmp")
        shutil.copyfile(_template(key).__file__, tmp)
        if not path.exists():  # another process may have written it meanwhile: keep that
            os.replace(tmp, path)
        else:
            tmp.unlink()
    name = f"{_jit.KERNELS_PACKAGE}.{key.slug()}"
    KERNEL_KEYS[name] = key  # what the copy reads its constants from when it is imported
    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    spec.loader.exec_module(mod)
    _MODULES[key] = mod
    return mod


_MANY_KINDS = [0]  # > 0 inside many_kinds()


@contextlib.contextmanager
def many_kinds():
    """The scope of a job that runs many kinds of runs (``proxsmc reproduce``, ``compare``,
    a sweep or run list of small groups of several kinds: :func:`proxsmc.batch.kernel.
    run_groups`): its small calls get the generic kernel, compiled once for all of them,
    instead of a specialized kernel for each key."""
    _MANY_KINDS[0] += 1
    try:
        yield
    finally:
        _MANY_KINDS[0] -= 1


def kernel(key: KernelKey, parallel: bool = False, lanes: int = 1, mode: str | None = None):
    """The lockstep kernel for ``lanes`` runs of ``key``: ``run_lanes`` (one thread; what
    ``simulate`` uses) or ``run_blocks`` (blocks of lanes over the cores; what a sweep
    uses), generic or specialized (``mode``, default ``PROXSMC_KERNELS``).  Same arguments
    (``key.kind()`` first), same results."""
    mod = module_for(key) if _special(key, lanes, mode) else lockstep
    return mod.run_blocks if parallel else mod.run_lanes


def _special(key: KernelKey, lanes: int, mode: str | None) -> bool:
    """Whether :func:`kernel` takes the key's specialized kernel: a function of the call
    and of the job around it only, never of what the cache folder holds."""
    mode = mode or KERNELS
    if getattr(key, "source", ""):  # a component registered at run time: not in the generic
        return True
    if mode == "auto":
        return lanes >= SPECIALIZE_LANES or not _MANY_KINDS[0]
    return mode == "specialized"


def _label(key: KernelKey, generic: bool) -> str:
    """``pma/epsmc`` (and the estimator): the kernel's name on the compile line."""
    if generic:
        return "generic (every plant and law)"
    from ..controllers import CONTROLLERS
    from ..estimators import ESTIMATOR_CLASSES, ModelEstimator
    from ..plants import PLANTS

    plants = {c.ptype: n for n, c in PLANTS.items() if getattr(c, "ptype", None) is not None}
    laws = {c.ctype: n for n, c in CONTROLLERS.items()}
    est = {c.code: f"/{n}" for n, c in ESTIMATOR_CLASSES.items() if c is not ModelEstimator}
    est = est.get(key.est, "")
    return f"{plants.get(key.ptype, 'user')}/{laws.get(key.ctype, key.ctype)}{est}"


def runner(key: KernelKey, method: str, lanes: int, N: int, nsub: int, parallel: bool = False):
    """The call for ``lanes`` runs of ``key`` of N samples and ``nsub`` substeps: the
    compiled kernel (:func:`kernel`) or the same laws interpreted, as
    :mod:`proxsmc.engine.tier` decides (same arguments as ``run_lanes``, same bits)."""
    from . import tier

    special = _special(key, lanes, None)
    name = key.slug() if special else "generic"

    def compiled(announce):
        if not tier.is_built(name):
            announce(f"compiling the {_label(key, not special)} kernel (first start only)...")
        mod = module_for(key) if special else lockstep
        return (mod.run_blocks if parallel else mod.run_lanes), name

    return tier.runner(name, method, lanes, N, nsub, compiled, many=not special)


def joint_runner(key: JointKey, entry: str, lanes: int, N: int, nsub: int, label: str):
    """The call of the n-joint loop ``entry`` (``joint_loop``, ``joint_lanes`` of
    :mod:`proxsmc.engine.joints`) for ``lanes`` runs of ``key``: the key's specialized kernel or
    the generic one (by the rule of :func:`kernel`), compiled or interpreted as
    :mod:`proxsmc.engine.tier` decides (same arguments, same bits).  ``label``: the kernel's name on
    the compile line (``arm2/epsmc``)."""
    from . import joints, tier

    special = _special(key, lanes, None)
    name = f"joints-{key.slug()}" if special else "joints-generic"

    def compiled(announce):
        if not tier.is_built(name):
            what = label if special else "generic (every joint plant and law)"
            announce(f"compiling the {what} joint kernel (first start only)...")
        return getattr(module_for(key) if special else joints, entry), name

    # (a joint kernel's compile, specialized or not, costs about what the generic scalar
    # kernel's does, 20-45 s here: that kernel's interpreted budget, tier.BUDGET_MANY_S)
    return tier.runner(name, "rk4", lanes, N, nsub, compiled, many=True, entry=entry)
