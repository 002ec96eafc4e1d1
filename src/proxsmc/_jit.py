"""The one place that decides how proxsmc compiles its kernels, through numba's public API.

All laws (plant equations, control laws, integrator, simulation loop) are
plain Python functions decorated with :func:`jit`.  They are compiled by numba
with an on-disk cache, so a second start of the CLI does not compile again.

numba's cache does not notice when a function *called* by a cached kernel
changes in another file; so the cache lives in a folder keyed by a hash of
every law source file and the numba version (``~/.cache/proxsmc/`` or
``$PROXSMC_CACHE_DIR``): any change to a law compiles afresh.

A choice among components (which plant, law, estimator, integrator) is a
:func:`dispatch`: one Python function written as a table of cases, which numba
resolves while typing (``numba.extending.overload``): a caller that passes the
code as a constant (a specialized kernel: :mod:`proxsmc.engine.specialize`) gets
the one case it names, compiled alone; a caller with a code known at run time
only (the generic kernel) gets the whole table, compiled once and called.

Setting ``PROXSMC_DISABLE_JIT=1`` runs the very same functions as pure
Python (slow; for debugging).
"""

from __future__ import annotations

import hashlib
import os
import warnings
from pathlib import Path

import numba
import numba.extending

DISABLED = os.environ.get("PROXSMC_DISABLE_JIT", "") not in ("", "0")
JIT_OPTIONS = {"error_model": "numpy"}  # numpy's IEEE semantics (1/0 = inf), no fastmath


# the folders of the compiled laws: the engine and one per kind of component
SOURCE_FOLDERS = ("engine", "plants", "controllers", "estimators", "sensors", "disturbances",
                  "faults")


def _cache_dir() -> str:
    h = hashlib.sha256(numba.__version__.encode())
    here = Path(__file__).parent
    # this file, the engine and every component (a component's compiled laws live with its
    # descriptor, in the folder of its kind)
    files = [Path(__file__)]
    for kind in SOURCE_FOLDERS:
        folder = here / kind
        files += sorted(folder.glob("*.py")) if folder.is_dir() else [here / f"{kind}.py"]
    for p in files:
        h.update(p.name.encode())
        h.update(p.read_bytes())
    root = os.environ.get("PROXSMC_CACHE_DIR") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache"), "proxsmc")
    return os.path.join(root, "numba-" + h.hexdigest()[:16])


# numba's SSA pass checks, pedantically, the variables of an overload inlined at numba's level
# (a dispatch's constant case, see dispatch) and warns "variable ... is not in scope" about
# the phi nodes of an inlined conditional expression; the compiled code is right (the bitwise
# tests hold it equal to the interpreted laws).  A user of proxsmc is not asked to report it
warnings.filterwarnings("ignore", message=r"variable '.*' is not in scope")

CACHE_DIR = _cache_dir()
if not DISABLED:
    numba.config.CACHE_DIR = CACHE_DIR


KERNELS_PACKAGE = "proxsmc._kernels"  # where proxsmc.engine.specialize imports its kernels


def jit(func=None, *, parallel: bool = False, inline: bool = False, inner: bool = False,
        nrt: bool = True, nogil: bool = False):
    """Compile ``func`` with numba (nopython, cached; no fastmath: exact IEEE results).

    ``inline``: False, a call (compiled once; LLVM may still inline it); True, inlined into
    every caller at numba's level (the small laws of the inner loops: their calls then cost
    nothing, but each call site compiles their body again).  Inlining never changes a result
    (no fastmath): only compile time and speed.  ``nrt=False`` compiles without numba's
    reference counting (a function that allocates nothing, e.g. a loop over lanes that takes
    a view of each lane's vectors: without it, every view costs two atomic reference count
    updates and a loop with them does not vectorize).  ``nogil=True``: the compiled function
    releases the GIL (an entry point that Python threads call side by side).  ``inner=True``:
    an inner loop of the generic kernel (the RK4 substep, the Jacobians), into which the
    run-time tables of the ``inline="constant"`` dispatches are inlined (:func:`dispatch`)."""
    if inline not in (False, True):
        raise ValueError(f"inline must be False or True, got {inline!r}")

    def wrap(f):
        if DISABLED:
            return f
        if inner:
            _INNER.add((f.__module__, f.__qualname__))
        opts = {} if nrt else {"_nrt": False}
        return numba.njit(cache=True, parallel=parallel, inline="always" if inline else "never",
                          nogil=nogil, **JIT_OPTIONS, **opts)(f)

    return wrap(func) if func is not None else wrap


_INNER: set = set()  # (module, qualname) of the inner loops of the generic kernel


@numba.extending.intrinsic(prefer_literal=True)
def stack_array(typingctx, shape):
    """An uninitialized float64 array of the constant ``shape`` (a tuple of integer constants:
    globals, literals) in the stack frame of the compiled function that calls it, C order.
    Compiled code only (``numba.extending.intrinsic``; its code asks the target context for
    numba's own array structure, as any intrinsic returning an array does).

    What it is for: the work arrays of a specialized kernel's loop (the state, the RK4
    stages, the law's signals of a few joints).  An array numba allocates lives on the heap,
    and LLVM must assume that every store into it may change every other array the loop
    reads (the parameters, the reference), so it reloads them after each store and keeps
    nothing in registers; an array in the frame aliases nothing outside it, and with the
    indices constant (``n`` fixed, the loops over joints unrolled) LLVM keeps its entries in
    registers.  The same bits (no fastmath): the arithmetic is unchanged.  The array must not
    outlive the call of the function that allocated it (never return it, never store it):
    call this from the function that owns the loop, not from one inlined into it whose
    result would escape, and not in a loop (each call is its own frame slot)."""
    from llvmlite import ir
    from numba import types

    dims = tuple(shape) if isinstance(shape, types.BaseTuple) else ()
    if not dims or not all(isinstance(d, types.IntegerLiteral) and d.literal_value > 0
                           for d in dims):
        return None
    sizes = [d.literal_value for d in dims]
    aryty = types.Array(types.float64, len(sizes), "C")

    def codegen(context, builder, signature, args):
        count = 1
        for d in sizes:
            count *= d
        f64 = context.get_data_type(types.float64)
        intp = context.get_value_type(types.intp)
        with builder.goto_entry_block():  # (an alloca in the entry block: promotable)
            slot = builder.alloca(ir.ArrayType(f64, count))
        strides, step = [], 8
        for d in reversed(sizes):
            strides.insert(0, step)
            step *= d
        ary = context.make_array(aryty)(context, builder)
        ary.meminfo = ir.Constant(ary.meminfo.type, None)
        ary.parent = ir.Constant(ary.parent.type, None)
        ary.nitems = ir.Constant(intp, count)
        ary.itemsize = ir.Constant(intp, 8)
        ary.data = builder.bitcast(slot, f64.as_pointer())
        ary.shape = ir.Constant(ir.ArrayType(intp, len(sizes)), sizes)
        ary.strides = ir.Constant(ir.ArrayType(intp, len(sizes)), strides)
        return ary._getvalue()

    return aryty(shape), codegen
INLINE = ("never", "constant", "always")


def dispatch(namespace: dict, name: str, signature: str, cases: dict, default: str,
             doc: str = "", inline: str = "never", inner: bool = False):
    """A choice among components by a type code: ``name(code, ...)`` returns the expression
    of ``cases[code]`` (``default`` for a code not in the table).

    ``signature`` names the arguments, the code first (``"ptype, q, v, t, mode, p"``); each
    case is an expression in those names and the module's globals (``namespace``, where the
    function is defined).  The function is ordinary Python (the if-chain over the table: what
    the interpreted tier and ``PROXSMC_DISABLE_JIT`` run, and what :mod:`proxsmc.engine.pyloop`
    clones).  In compiled code numba resolves each call while typing it
    (``numba.extending.overload``): a code that is a compile-time constant (a literal: a
    specialized kernel passes its key's codes so) gets its own case alone, so nothing else
    is typed or compiled; a code known at run time gets the if-chain, compiled once as a
    function of its own and called.  Either way the same expression computes the result:
    the same bits.

    ``inline``, numba's inlining at a call site: ``"never"`` (a call; a constant's case is
    compiled once per signature), ``"constant"`` (a constant's case inlined: a law inside a
    lane loop is then straight-line code there, which LLVM vectorizes; the run-time table a
    call, but inlined into the inner loops of the generic kernel, ``jit(inner=True)``),
    ``"always"`` (the case, or the whole if-chain, inlined at every call: small tables).
    ``inner=True``: the run-time table is itself such an inner loop."""
    if inline not in INLINE:
        raise ValueError(f"inline must be one of {INLINE}, got {inline!r}")
    args = [a.strip() for a in signature.split(",")]
    code, sig = args[0], ", ".join(args)
    cases = dict(cases)  # the live table: set_cases replaces it
    state = {"source": ""}

    def source_of() -> str:
        lines = [f"def {name}({sig}):", f"    {doc!r}"] if doc else [f"def {name}({sig}):"]
        for value, expr in cases.items():
            lines += [f"    if {code} == {value!r}:", f"        return {expr}"]
        lines.append(f"    return {default}")
        return "\n".join(lines)

    state["source"] = source_of()
    func = _define(namespace, name, state["source"])
    impls: dict = {}

    def set_cases(new_cases: dict) -> None:
        """Replace the table (a component registered or removed): the same function object,
        so every module that imported it sees the new table.  Its Python code is defined
        again; in compiled code, constant codes resolve against the new table from now on,
        and the run-time table is compiled again when next typed (what numba has compiled,
        in this process or on disk, keeps the table it was compiled with: a component
        registered at run time is never reached through a run-time code, see
        proxsmc.engine.kernel_key)."""
        cases.clear()
        cases.update(new_cases)
        state["source"] = source_of()
        func.__code__ = _define(namespace, name, state["source"]).__code__
        impls.clear()

    func.set_cases = set_cases
    func.cases = cases
    if DISABLED:
        return func
    if inner:
        _INNER.add((func.__module__, func.__qualname__))
    from numba import types
    from numba.extending import overload

    def choose(code_type, *_):
        value = _literal(code_type, types)
        key = value if value in cases else _DEFAULT
        if value is _RUNTIME:
            key = _RUNTIME
        impl = impls.get(key)
        if impl is None:
            if key is _RUNTIME and inline == "always":  # the if-chain, at each call site
                impl = _define(namespace, name, state["source"])
            elif key is _RUNTIME:  # the table, compiled once and called from every site
                table = numba.njit(**JIT_OPTIONS)(_define(namespace, name, state["source"]))
                impl = _define({**namespace, "_table": table}, name,
                               f"def {name}({sig}):\n    return _table({sig})")
            else:
                expr = cases[key] if key is not _DEFAULT else default
                impl = _define(namespace, name, f"def {name}({sig}):\n    return {expr}")
            impls[key] = impl
        return impl

    typer = _define({"choose": choose}, name, f"def {name}({sig}):\n    return choose({sig})")
    overload(func, prefer_literal=True, inline=_cost_model(inline),
             jit_options=JIT_OPTIONS)(typer)
    func.compiled_cases = _Built(impls)  # what this process compiled: codes, "any", "default"
    return func


class _Marker:
    def __init__(self, name):
        self.name = name

    def __repr__(self):
        return self.name


_DEFAULT = _Marker("default")  # a constant code the table does not name
_RUNTIME = _Marker("any")  # a code known at run time only


class _Built:
    """A read-only view of the cases a dispatch compiled in this process (for tests and
    diagnostics): iterating gives each case's code, ``any`` (the whole table) or
    ``default``."""

    def __init__(self, impls):
        self._impls = impls

    def __iter__(self):
        return iter(list(self._impls))

    def __len__(self):
        return len(self._impls)


def _cost_model(policy: str):
    """numba's inlining choice at each call of a dispatch (its documented ``inline`` cost
    model, given the caller's and the callee's IR and signature): see :func:`dispatch`."""
    if policy != "constant":
        return policy

    def decide(expr, caller_info, callee_info) -> bool:
        from numba import types

        args = callee_info.signature.args
        if args and _literal(args[0], types) is not _RUNTIME:
            return True
        fid = caller_info.func_ir.func_id
        return (fid.modname, fid.func_qualname) in _INNER

    return decide


def _literal(code_type, types):
    """The value of a code typed as a compile-time constant, else _RUNTIME."""
    if isinstance(code_type, types.Literal):
        return code_type.literal_value
    if isinstance(code_type, types.Omitted):
        return code_type.value
    return _RUNTIME


def _define(namespace: dict, name: str, source: str):
    """The function ``name`` defined by ``source`` with ``namespace`` as its globals (not
    stored there)."""
    local: dict = {}
    exec(compile(source, f"<proxsmc dispatch {name}>", "exec"), namespace, local)  # noqa: S102
    fn = local[name]
    fn.__module__ = namespace.get("__name__", fn.__module__)
    return fn


def bind(namespace: dict, fn, what: str, code) -> str:
    """The name by which a case of a dispatch defined in ``namespace`` calls the component
    function ``fn``: its own name when ``fn`` is that namespace's (so that
    :mod:`proxsmc.engine.pyloop` runs its clone), else ``_reg_<what>_<code>``, bound there (a
    component of another module, registered at run time)."""
    name = getattr(py(fn), "__name__", "")
    if namespace.get(name) is not fn:
        name = bound_name(what, code)
        namespace[name] = fn
    return name


def bound_name(what: str, code) -> str:
    """The name :func:`bind` gives the component ``code`` of kind ``what`` (``law``, ``est``,
    ``fb``, ...) of another module in a dispatch's namespace (and so in the interpreted
    tier's, :mod:`proxsmc.engine.pyloop`)."""
    return f"_reg_{what}_{code}"


def py(func):
    """The pure-Python function behind a possibly compiled law."""
    return getattr(func, "py_func", func)


_PURE: dict = {}


def pure(func):
    """:func:`py` of ``func``, calling the pure-Python functions behind the compiled ones it
    calls (and the tables, :func:`dispatch`, through which it reaches components), and so on
    (a clone over a copy of its module's globals): what an interpreted run calls, so that it
    compiles nothing (a plant's equations call their helpers, the fault chain its kinds)."""
    import types

    fn = py(func)
    if not isinstance(fn, types.FunctionType):
        return func
    key = (fn, fn.__code__)  # a table refilled (set_cases) has new code: cloned afresh
    if key in _PURE:
        return _PURE[key]
    glob = dict(fn.__globals__)
    clone = types.FunctionType(fn.__code__, glob, fn.__name__, fn.__defaults__, fn.__closure__)
    _PURE[key] = clone
    for name in fn.__code__.co_names:
        obj = glob.get(name)
        if hasattr(obj, "py_func") or _is_table(obj):
            glob[name] = pure(obj)
    return clone


def _is_table(obj) -> bool:
    """Whether ``obj`` is a :func:`dispatch` (a plain function whose cases call compiled
    components by name: :func:`pure` clones it too)."""
    import types

    return (isinstance(obj, types.FunctionType)
            and obj.__code__.co_filename.startswith("<proxsmc dispatch"))
