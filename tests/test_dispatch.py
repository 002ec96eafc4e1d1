"""proxsmc._jit: the component dispatch through numba's public API, and nothing private."""

from __future__ import annotations

import ast
import math
from pathlib import Path

import pytest

from proxsmc import _jit
from proxsmc._jit import DISABLED, dispatch, jit

SRC = Path(_jit.__file__).parent

# a throwaway table: case 2 cannot be typed by numba (a float has no attribute ``nope``), so
# a compiled caller that works proves that case 2 was never typed
pick = dispatch(globals(), "pick", "code, x, y", {
    0: "x + y",
    1: "x * y",
    2: "x.nope",
}, "x - y", "A test table.")


@jit
def _pick_one(x, y):
    return pick(1, x, y)  # a constant code: its case alone


@jit
def _pick_default(x, y):
    return pick(7, x, y)  # a constant the table does not name: the default


@jit
def _pick_bool(x, y):
    return pick(True, x, y)  # True == 1: the case of 1


@jit
def _pick_any(code, x, y):
    return pick(code, x, y)  # a code known at run time: the whole table


def test_the_dispatch_is_python_first():
    assert pick(0, 2.0, 3.0) == 5.0
    assert pick(1, 2.0, 3.0) == 6.0
    assert pick(9, 2.0, 3.0) == -1.0
    assert pick.__doc__ == "A test table."
    assert pick.__module__ == __name__
    with pytest.raises(AttributeError):
        pick(2, 2.0, 3.0)


@pytest.mark.skipif(DISABLED, reason="PROXSMC_DISABLE_JIT: nothing is compiled")
def test_a_constant_code_compiles_its_case_alone():
    assert _pick_one(2.0, 3.0) == 6.0
    assert _pick_default(2.0, 3.0) == -1.0
    assert _pick_bool(2.0, 3.0) == 6.0
    # a run-time code types every case, the one that cannot be typed included
    from numba.core.errors import TypingError  # (the test may import numba's errors)

    with pytest.raises(TypingError, match="nope"):
        _pick_any(0, 2.0, 3.0)


runtime = dispatch(globals(), "runtime", "code, x", {0: "x + 1.0", 1: "math.sqrt(x)"},
                   "math.nan")


@jit
def _runtime_any(code, x):
    return runtime(code, x)


@pytest.mark.skipif(DISABLED, reason="PROXSMC_DISABLE_JIT: nothing is compiled")
def test_a_runtime_code_gets_the_whole_table_with_the_same_bits():
    for code in (0, 1, 5):
        for x in (0.0, 2.0, 1e300, 7.25):
            assert _runtime_any(code, x) == runtime(code, x) or math.isnan(runtime(code, x))
    assert math.isnan(_runtime_any(1, -1.0))  # numpy's error model: sqrt(-1) is NaN
    with pytest.raises(ValueError):
        runtime(1, -1.0)  # Python's refuses it (the interpreted tier then runs compiled)


CHILD = """
import json, proxsmc
from proxsmc.batch.plan import scenario_with
from proxsmc.engine import controllers, disturbance, integrate, plants
sc = scenario_with(proxsmc.load_scenario("msd-tracking"), {
    "simulation.duration": 0.01, "simulation.integrator": "rk4"})
proxsmc.simulate(sc)
tables = {"plant_fb": plants.plant_fb, "controller_law": controllers.controller_law,
          "estimate": controllers.estimate, "substep": integrate.substep,
          "disturbance_at": disturbance.disturbance_at,
          "disturbance_kind": disturbance.disturbance_kind}
print(json.dumps({n: sorted(map(str, f.compiled_cases)) for n, f in tables.items()}))
"""


@pytest.mark.skipif(DISABLED, reason="PROXSMC_DISABLE_JIT: nothing is compiled")
def test_a_specialized_kernel_compiles_only_the_cases_of_its_run(tmp_path):
    """A fresh process (empty cache) runs one mass-spring-damper + epsmc + RK4 run in its
    specialized kernel: each dispatch on its way built the case of that run alone, none of
    the other plants, laws, estimators or integrators (a generic kernel builds "any")."""
    import json
    import os
    import subprocess
    import sys

    from proxsmc.engine import controllers, integrate, plants

    env = {**os.environ, "PROXSMC_CACHE_DIR": str(tmp_path), "PROXSMC_ENGINE": "compiled",
           "PROXSMC_KERNELS": "specialized"}
    out = subprocess.run([sys.executable, "-c", CHILD], env=env, capture_output=True,
                         text=True, timeout=600)
    assert out.returncode == 0, out.stderr
    built = json.loads(out.stdout.strip().splitlines()[-1])
    assert built == {"plant_fb": [str(plants.MSD)], "controller_law": [str(controllers.EPSMC)],
                     "estimate": [], "substep": [str(integrate.RK4)],
                     # no disturbance: the tables' default (0), no kind compiled
                     "disturbance_at": ["default"], "disturbance_kind": ["default"]}


def _imports(path: Path):
    tree = ast.parse(path.read_text(), str(path))
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            yield from (a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            yield node.module
            yield from (f"{node.module}.{a.name}" for a in node.names)


def test_no_private_numba_module_is_imported():
    bad = []
    for path in sorted(SRC.rglob("*.py")):
        for name in _imports(path):
            parts = name.split(".")
            if parts[0] == "numba" and len(parts) > 1 and (parts[1] == "core"
                                                           or parts[1].startswith("_")):
                bad.append(f"{path.relative_to(SRC)}: {name}")
    assert not bad, bad


def test_specialized_modules_live_in_the_kernels_package():
    from proxsmc.engine import specialize
    from proxsmc.engine.plants import PMA

    key = specialize.KernelKey(PMA, PMA, 0, 0, 1, 0, False, False)
    mod = specialize.module_for(key)
    assert mod.__name__.startswith(_jit.KERNELS_PACKAGE + ".")


def test_unknown_inline_option_is_refused():
    with pytest.raises(ValueError, match="inline"):
        _jit.jit(lambda x: x, inline="always")


_ROWS, _COLS = 3, 4  # (module constants: what a kernel's constants block gives stack_array)


@jit(nrt=False)
def _in_frame(x):
    a = _jit.stack_array((_ROWS, _COLS))
    for i in range(_ROWS):
        for j in range(_COLS):
            a[i, j] = x[j] * (i + 1) + j
    total = 0.0
    for i in range(_ROWS):
        for j in range(_COLS):
            total += a[i, j] * (j + 1)
    return total, a.shape[0], a.shape[1], a.strides[0], a.strides[1], a[2, 3]


@jit
def _sized_at_run_time(n):
    a = _jit.stack_array((n,))
    return a.shape[0]


@pytest.mark.skipif(DISABLED, reason="compiled code only")
def test_a_stack_array_is_a_c_order_array_of_its_constant_shape():
    """proxsmc._jit.stack_array (the specialized joint kernel's work arrays in its frame):
    the shape and C-order strides asked for, every entry holding what was written (against
    numpy), in a function compiled without reference counting; a shape known only at run time
    is refused while typing."""
    import numba
    import numpy as np

    x = np.array([0.5, -1.0, 2.0, 3.25])
    ref = np.array([[x[j] * (i + 1) + j for j in range(4)] for i in range(3)])
    total, r, c, s0, s1, last = _in_frame(x)
    assert (r, c, s0, s1) == (3, 4, 32, 8)
    assert total == float(np.sum(ref * np.arange(1, 5)))
    assert last == ref[2, 3]
    with pytest.raises(numba.core.errors.TypingError, match="stack_array"):
        _sized_at_run_time(3)
