"""proxsmc._fold: branches on compile-time constants are folded before numba types them.

Each dead branch below holds code that does not type (a float plus a string): a function
compiles only if that branch was folded away.  The live branches are checked against the
pure-Python function, so a fold that took the wrong branch fails too.
"""

from __future__ import annotations

import numpy as np
import pytest

from proxsmc import _jit
from proxsmc._jit import DISABLED, FOLD, PIPELINE, jit, py

pytestmark = pytest.mark.skipif(DISABLED or not FOLD or PIPELINE is None,
                                reason="PROXSMC_DISABLE_JIT, PROXSMC_FOLD=0 or another numba: "
                                       "no folding")

A, B, C = 0, 1, 2
KIND = B  # a module constant, as a specialized kernel's PTYPE / CTYPE


@jit(inline=True)
def _law(kind, x):
    if kind == A:
        return x + 1.0
    if kind == B:
        return 2.0 * x
    if kind == C:
        return x + "C does not type"
    return x + "nothing else types"


@jit(inline=True)
def _twice(kind, x):  # the constant goes on through a second inlined level
    return _law(kind, x) + _law(kind, 1.0)


@jit
def _called(kind, x):  # a call, not inlined: compiled for the literal it is passed
    return _twice(kind, x)


@jit
def _through_call(x):
    return _called(KIND, x)


@jit
def _chain(k, x):
    if k < A or k > C:  # two comparisons on a literal argument
        return x + "out of range does not type"
    return _law(k, x)


@jit
def _chained(x):
    return _chain(KIND, x)


@jit(inline=True)
def _flag(on, x):
    if on:
        return x - 1.0
    return x + "off does not type"


@jit
def _flagged(on, x):
    return _flag(on, x)


@jit
def _bool_constant(x):
    return _flagged(True, x)


@jit
def _negated(k, x):
    if not k == B:
        return x + "not taken does not type"
    return -x


@jit
def _not_constant(x):
    return _negated(KIND, x)


def test_an_inlined_dispatch_on_a_literal_argument_compiles_only_its_branch():
    """numba folds a constant of the function itself after inlining, but not an argument the
    function is compiled for as a literal (what a specialized kernel passes its lane loops
    and the integrator), nor before it copies a callee in."""
    assert _through_call(3.0) == py(_law)(B, 3.0) + py(_law)(B, 1.0) == 8.0
    (sig,) = _called.signatures
    assert "Literal[int](1)" in str(sig[0])


def test_chained_comparisons_booleans_and_not_are_folded():
    assert _chained(4.0) == 8.0
    assert _bool_constant(4.0) == 3.0
    assert _not_constant(4.0) == -4.0


@jit
def _runtime(kind, x):
    if kind == A:
        return x + 1.0
    if kind == B:
        return 2.0 * x
    return x - 1.0


def test_run_time_values_keep_every_branch():
    """Without constants nothing is folded: a run-time dispatch takes each branch."""
    kinds = np.array([A, B, C, 7])
    assert [_runtime(int(k), 3.0) for k in kinds] == [4.0, 6.0, 2.0, 2.0]


@jit(inline=True)
def _many_blocks(kind, x):  # many blocks and variables: the inliner's scope copy
    s = 0.0
    for i in range(5):
        if kind == A:
            s += x * i
        elif i % 2 == 0:
            s -= x
        else:
            s += 2.0 * x
    if s > 1e9:
        s = 1e9
    return s


@jit
def _inline_many(x):
    return _many_blocks(A, x) + _many_blocks(B, x)


def test_inlined_code_with_loops_and_branches_equals_python():
    x = 1.25
    assert _inline_many(x) == py(_many_blocks)(A, x) + py(_many_blocks)(B, x)


# the compile-time arguments of the laws: type codes, the integrator, feature flags
COMPILE_TIME = {"ptype", "mtype", "ctype", "dtype", "dk", "kind", "method", "vel", "est",
                "faults", "has_noise", "lagged"}


def test_compile_time_arguments_are_never_rebound():
    """A test on a literal argument folds only if the argument has one definition: a law
    that rebinds one (``if kind == DYNAMIC: kind = dp[0]``) gets every branch of its
    dispatch compiled into a specialized kernel (the no-disturbance kernel compiled every
    disturbance kind's code so), silently.  No law in src/proxsmc/laws rebinds one."""
    import ast
    from pathlib import Path

    import proxsmc.laws

    found = []
    for path in sorted(Path(proxsmc.laws.__file__).parent.glob("*.py")):
        for fn in ast.walk(ast.parse(path.read_text())):
            if not isinstance(fn, ast.FunctionDef):
                continue
            params = {a.arg for a in fn.args.args} & COMPILE_TIME
            for node in ast.walk(fn):
                targets = (node.targets if isinstance(node, ast.Assign) else
                           [node.target] if isinstance(node, (ast.AugAssign, ast.AnnAssign,
                                                              ast.For)) else [])
                for t in targets:
                    names = [t] if isinstance(t, ast.Name) else (
                        [e for e in t.elts if isinstance(e, ast.Name)]
                        if isinstance(t, ast.Tuple) else [])
                    found += [f"{path.name}:{node.lineno} {fn.name} rebinds {n.id}"
                              for n in names if n.id in params]
    assert not found, found


def test_another_numba_compiles_with_its_own_pipeline(monkeypatch):
    """The folding passes use numba 0.68's internals: with any other numba (pyproject pins
    0.68, but an environment may hold another), proxsmc warns once and compiles with
    numba's own pipeline instead of failing at import or, worse, miscompiling."""
    monkeypatch.setattr(_jit.numba, "__version__", "0.70.1")
    with pytest.warns(RuntimeWarning, match="numba 0.70.1 is not the tested 0.68"):
        assert _jit._fold_pipeline() is None
