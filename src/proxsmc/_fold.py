"""Compile-time folding of the branches on constants: numba's pipeline, for proxsmc's laws.

A specialized kernel (:mod:`proxsmc.laws.specialize`) passes its plant, law, disturbance
and integrator types as constants; the laws dispatch on them with plain ``if ptype ==
PMA:`` tests.  numba folds such a test where the constant is a global or a constant of the
function being compiled, but not where it is an argument the function is compiled for as
a literal (numba compiles a jitted function called with a constant for that value): the
kernel's lane loops and the integrator it calls got every branch of every dispatch typed,
lowered and optimized, though never taken, and an inlined callee was copied in whole
before anything was folded (a specialized kernel compiled longer than the generic one).

This pipeline is numba's nopython pipeline with two changes:

- :class:`FoldConstants` runs after numba's own branch pruning and again after inlining:
  it folds the tests whose operands are constants, globals, or literal arguments, and
  drops the blocks no longer reached;
- :class:`InlineFolded` replaces numba's inlining pass: the IR of a function inlined at a
  call site is built for the constants of that site (its arguments that are constants
  there are literals in its own pipeline, which folds its branches before it inlines
  further), so a dispatch is never copied whole to be cut afterwards.  The folded IR of a
  callee is kept per (function, literals) for the process, and its copy into a call site
  copies the callee's variable scope once, not once per block as numba's did.

Only compile time changes: a folded test is one the run would have taken the same way.
"""

from __future__ import annotations

import operator

from numba.core import ir, ir_utils, postproc, types
from numba.core.analysis import compute_cfg_from_blocks
from numba.core.compiler import CompilerBase, DefaultPassBuilder
from numba.core.compiler_machinery import FunctionPass, PassManager, register_pass
from numba.core.inline_closurecall import InlineWorker, callee_ir_validator
from numba.core.untyped_passes import DeadBranchPrune, InlineInlinables

__all__ = ["Pipeline", "FoldConstants", "InlineFolded"]

_UNKNOWN = object()


def _const_of(func_ir, var, args):
    """The compile-time value of ``var``: a constant, a global, or an argument compiled for
    a literal type; else ``_UNKNOWN``."""
    d = ir_utils.guard(ir_utils.get_definition, func_ir, var)
    if isinstance(d, ir.Arg):
        t = args[d.index] if d.index < len(args) else None
        if isinstance(t, types.Literal):
            return t.literal_value
        if isinstance(t, types.Omitted):
            return t.value
        return _UNKNOWN
    if isinstance(d, (ir.Const, ir.Global, ir.FreeVar)):
        return d.value
    return _UNKNOWN


def _scalar(value) -> bool:
    return isinstance(value, (bool, int, float)) and not isinstance(value, types.Type)


def _branch_value(func_ir, branch, args):
    """True/False where the branch's test is known at compile time, else ``_UNKNOWN``."""
    cond = branch.cond
    pred = ir_utils.guard(ir_utils.get_definition, func_ir, cond)
    if isinstance(pred, ir.Expr) and pred.op == "call":
        fn = ir_utils.guard(ir_utils.get_definition, func_ir, pred.func)
        if not (isinstance(fn, ir.Global) and fn.value is bool and len(pred.args) == 1):
            return _UNKNOWN
        cond = pred.args[0]
    d = ir_utils.guard(ir_utils.get_definition, func_ir, cond)
    if isinstance(d, ir.Expr) and d.op == "binop":
        lhs = _const_of(func_ir, d.lhs, args)
        rhs = _const_of(func_ir, d.rhs, args)
        if not (_scalar(lhs) and _scalar(rhs)):
            return _UNKNOWN
        try:
            return bool(d.fn(lhs, rhs))
        except Exception:  # noqa: BLE001 (not foldable here: left to typing)
            return _UNKNOWN
    if isinstance(d, ir.Expr) and d.op == "unary" and d.fn is operator.not_:
        val = _const_of(func_ir, d.value, args)
        return (not val) if _scalar(val) else _UNKNOWN
    val = _const_of(func_ir, cond, args)
    return bool(val) if _scalar(val) else _UNKNOWN


def fold(func_ir, args) -> bool:
    """Fold the branches of ``func_ir`` known at compile time (repeatedly: a fold can make
    another test constant), drop the blocks no longer reached.  Returns whether any was."""
    changed = False
    while True:
        func_ir._definitions = ir_utils.build_definitions(func_ir.blocks)
        folded = False
        for blk in func_ir.blocks.values():
            br = blk.body[-1]
            if isinstance(br, ir.Branch):
                val = _branch_value(func_ir, br, args)
                if val is not _UNKNOWN:
                    blk.body[-1] = ir.Jump(br.truebr if val else br.falsebr, loc=br.loc)
                    folded = True
        if not folded:
            return changed
        changed = True
        cfg = compute_cfg_from_blocks(func_ir.blocks)
        for dead in cfg.dead_nodes():
            del func_ir.blocks[dead]
        postproc.PostProcessor(func_ir).run()
        func_ir.blocks = ir_utils.simplify_CFG(func_ir.blocks)


@register_pass(mutates_CFG=True, analysis_only=False)
class FoldConstants(FunctionPass):
    """:func:`fold` on the function's IR, with its arguments' literal types."""

    _name = "proxsmc_fold_constants"

    def __init__(self):
        FunctionPass.__init__(self)

    def run_pass(self, state):
        changed = fold(state.func_ir, tuple(state.args or ()))
        if changed:
            state.func_ir._definitions = ir_utils.build_definitions(state.func_ir.blocks)
        return changed


@register_pass(mutates_CFG=True, analysis_only=False)
class FoldInlined(FoldConstants):
    """:class:`FoldConstants` again, on the code :class:`InlineFolded` brought in."""

    _name = "proxsmc_fold_inlined"


def _untyped(state, name="untyped") -> PassManager:
    """numba's untyped pipeline with folding before and after inlining (folded inlining)."""
    pm = DefaultPassBuilder.define_untyped_pipeline(state, name)
    out = PassManager(name)
    first = True
    for cls, desc in pm.passes:
        if cls is InlineInlinables:
            out.add_pass(InlineFolded, "inline, the inlined code built for the site's constants")
            out.add_pass(FoldInlined, "fold the constant branches of the inlined code")
            continue
        out.add_pass(cls, desc)
        if cls is DeadBranchPrune and first:
            first = False
            out.add_pass(FoldConstants, "fold branches on constants and literal arguments")
    return out


_CALLEE_IR: dict = {}  # (function, literal arguments, flags) -> its folded untyped IR


class _FoldingWorker(InlineWorker):
    """numba's inliner, running the callee's untyped pipeline as :func:`_untyped` with the
    call site's constant arguments as literals (so the callee is folded before it is
    copied in)."""

    def inline_shared_scope(self, caller_ir, block, i, callee_ir, freevars):
        """``inline_ir``, copying less of the callee:

        - its variable scope once for the call instead of once per block.  numba
          deep-copies each block with a memo of its own, so the whole scope (every variable
          of the callee) was copied again for every block: the largest single cost of
          inlining.  The blocks' copies share one copy of the scope (the cached callee IR
          keeps its own);
        - its blocks once, not twice: ``inline_ir`` copies them a second time to return an
          unchanged copy of the callee, which :class:`InlineFolded` does not use (the
          second copy is the blocks themselves: about 0.5 s of a first start)."""
        import copy

        from numba.core import inline_closurecall

        scopes = {id(b.scope): b.scope for b in callee_ir.blocks.values()}
        copies = {k: copy.deepcopy(sc) for k, sc in scopes.items()}
        had = ir.Scope.__dict__.get("__deepcopy__")
        ir.Scope.__deepcopy__ = lambda sc, memo: copies.get(id(sc), sc)
        n = len(callee_ir.blocks)  # inline_ir's first copy: a deepcopy per block
        done = [0]

        class _CopyOnce:  # the ``copy`` module as inline_ir sees it, for this call
            @staticmethod
            def deepcopy(x, memo=None):
                done[0] += 1
                return copy.deepcopy(x, memo) if done[0] <= n else x

        inline_closurecall.copy = _CopyOnce
        try:
            return self.inline_ir(caller_ir, block, i, callee_ir, freevars)
        finally:
            inline_closurecall.copy = copy
            if had is None:
                del ir.Scope.__deepcopy__
            else:
                ir.Scope.__deepcopy__ = had

    def run_untyped_passes_for(self, func, literal_args):
        f = self.flags  # the flags the untyped passes read
        key = (func, tuple(literal_args), bool(f.auto_parallel.enabled), bool(f.no_rewrites),
               bool(f.nrt))
        hit = _CALLEE_IR.get(key)
        if hit is None:  # (inline_ir copies the callee's IR before it changes it)
            hit = _CALLEE_IR[key] = self._untyped_ir(func, literal_args)
        return hit

    def _untyped_ir(self, func, literal_args):
        from numba.core import bytecode
        from numba.core.compiler import StateDict, _CompileStatus
        from numba.core.untyped_passes import ExtractByteCode
        from numba.parfors.parfor import ParforDiagnostics

        state = StateDict()
        state.func_ir = None
        state.typingctx = self.typingctx
        state.targetctx = self.targetctx
        state.locals = self.locals
        state.pipeline = self.pipeline
        state.flags = self.flags
        state.flags.enable_ssa = False
        state.func_id = bytecode.FunctionIdentity.from_function(func)
        state.typemap = None
        state.calltypes = None
        state.type_annotation = None
        state.status = _CompileStatus(False)
        state.return_type = None
        state.parfor_diagnostics = ParforDiagnostics()
        state.metadata = {}
        ExtractByteCode().run_pass(state)
        n = len(state.bc.func_id.pysig.parameters)
        # numba passes pyobject for every argument here (a placeholder); the constants of
        # the call site are literals instead
        state.args = tuple(literal_args[i] if i < len(literal_args) else types.pyobject
                           for i in range(n))
        pm = _untyped(state, "folded inline")
        pm.finalize()
        pm.run(state)
        return state.func_ir


@register_pass(mutates_CFG=True, analysis_only=False)
class InlineFolded(FunctionPass):
    """numba's ``InlineInlinables`` (inline the functions jitted with ``inline=...`` at the
    sites it chooses), the callee's IR built for the site's constant arguments."""

    _name = "proxsmc_inline_folded"

    def __init__(self):
        FunctionPass.__init__(self)

    def run_pass(self, state):
        worker = _FoldingWorker(state.typingctx, state.targetctx, state.locals, state.pipeline,
                                state.flags, validator=callee_ir_validator)
        args = tuple(state.args or ())
        modified = False
        work = list(state.func_ir.blocks.items())
        while work:
            _label, block = work.pop()
            for i, instr in enumerate(block.body):
                if (isinstance(instr, ir.Assign) and isinstance(instr.value, ir.Expr)
                        and instr.value.op == "call"):
                    if ir_utils.guard(self._inline, state, work, block, i, instr.value, worker,
                                      args):
                        modified = True
                        break  # the block was split: its rest is on the work list
        if modified:
            cfg = compute_cfg_from_blocks(state.func_ir.blocks)
            for dead in cfg.dead_nodes():
                del state.func_ir.blocks[dead]
            postproc.PostProcessor(state.func_ir).run()
            state.func_ir.blocks = ir_utils.simplify_CFG(state.func_ir.blocks)
        return True

    @staticmethod
    def _inline(state, work, block, i, expr, worker, args):
        from numba.core.compiler import run_frontend
        from numba.core.cpu import InlineOptions

        func_ir = state.func_ir
        try:
            target = func_ir.get_definition(expr.func)
        except Exception:  # noqa: BLE001 (no definition: not ours to inline)
            return False
        if getattr(target, "op", False) == "make_function":
            return False
        if getattr(target, "op", False) == "getattr":
            val = ir_utils.resolve_func_from_module(func_ir, target)
        else:
            try:
                val = getattr(target, "value", False)
            except Exception:  # noqa: BLE001
                raise ir_utils.GuardException from None
        opts = getattr(val, "targetoptions", False) if val else False
        how = opts.get("inline", None) if opts else None
        if how is None:
            return False
        inline = InlineOptions(how)
        if inline.is_never_inline:
            return False
        if inline.has_cost_model and not how(expr, func_ir, run_frontend(val.py_func)):
            return False
        lits = []
        for a in expr.args:
            c = _const_of(func_ir, a, args)
            ok = isinstance(c, (bool, int)) and not isinstance(c, types.Type)
            lits.append(types.literal(c) if ok else types.pyobject)
        callee = worker.run_untyped_passes_for(val.py_func, lits)
        freevars = val.py_func.__code__.co_freevars
        _, _, _, new_blocks = worker.inline_shared_scope(func_ir, block, i, callee, freevars)
        work.extend(new_blocks)
        return True


class Pipeline(CompilerBase):
    """The nopython pipeline, its untyped part as :func:`_untyped`."""

    def define_pipelines(self):
        dpb = DefaultPassBuilder
        pm = PassManager("proxsmc")
        pm.passes.extend(_untyped(self.state).passes)
        pm.passes.extend(dpb.define_typed_pipeline(self.state).passes)
        pm.passes.extend(dpb.define_nopython_lowering_pipeline(self.state).passes)
        pm.finalize()
        return [pm]
