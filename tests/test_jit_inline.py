"""The compile policy of proxsmc._jit: where an ``inline="kernel"`` law is inlined."""

from types import SimpleNamespace

import pytest

from proxsmc import _jit


def _caller(modname, qualname):
    return SimpleNamespace(func_id=SimpleNamespace(modname=modname, func_qualname=qualname))


def test_kernel_laws_inline_into_specialized_kernels_and_inner_functions_only():
    kernel = _caller(f"{_jit.KERNELS_PACKAGE}.p0_m0_c0_d2_i1_v0_n0_f0", "run_lanes")
    assert _jit._inline_here(None, kernel, None)
    if not _jit.DISABLED:
        assert _jit._inline_here(None, _caller("proxsmc.laws.integrate", "rk4_core"), None)
    # the generic kernel, the Radau iteration, the controller: a call
    for mod, name in [("proxsmc.laws.lockstep", "run_lanes"), ("proxsmc.laws.integrate", "_radau"),
                      ("proxsmc.laws.controllers", "controller_step"),
                      ("proxsmc._kernelsX", "run_lanes")]:
        assert not _jit._inline_here(None, _caller(mod, name), None), (mod, name)


def test_specialized_modules_live_in_the_kernels_package():
    from proxsmc.laws import specialize
    from proxsmc.laws.plants import PMA

    key = specialize.KernelKey(PMA, PMA, 0, 0, 1, 0, False, False)
    mod = specialize.module_for(key)
    assert mod.__name__.startswith(_jit.KERNELS_PACKAGE + ".")


def test_unknown_inline_option_is_refused():
    with pytest.raises(ValueError, match="inline"):
        _jit.jit(lambda x: x, inline="always")
