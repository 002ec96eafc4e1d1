"""The package's layers: no import circle among proxsmc's modules, counting the imports
inside functions too (a module reaching back up to a layer above it)."""

from __future__ import annotations

import ast
from pathlib import Path

import proxsmc

ROOT = Path(proxsmc.__file__).parent


def _modules() -> dict[str, Path]:
    out = {}
    for p in ROOT.rglob("*.py"):
        parts = p.relative_to(ROOT.parent).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        out[name] = p
    return out


def import_graph() -> dict[str, set[str]]:
    """Module -> the proxsmc modules it imports, anywhere in its body."""
    mods = _modules()
    graph: dict[str, set[str]] = {m: set() for m in mods}
    for m, p in mods.items():
        pkg = m if p.name == "__init__.py" else m.rsplit(".", 1)[0]
        for n in ast.walk(ast.parse(p.read_text())):
            if isinstance(n, ast.ImportFrom):
                if n.level:
                    base = pkg.split(".")[:len(pkg.split(".")) - n.level + 1]
                    target = ".".join(base + ([n.module] if n.module else []))
                else:
                    target = n.module or ""
                for a in n.names:
                    sub = f"{target}.{a.name}"
                    if sub in mods:
                        graph[m].add(sub)
                    elif target in mods:
                        graph[m].add(target)
            elif isinstance(n, ast.Import):
                graph[m].update(a.name for a in n.names if a.name in mods)
    return graph


def circles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    out: list[list[str]] = []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_no_import_circle():
    graph = import_graph()
    assert "proxsmc.engine.lockstep" in graph and graph["proxsmc.simulate"]
    assert circles(graph) == []


def test_a_circle_is_found():
    """The check itself: a module of the laws importing the scenario layer closes one."""
    graph = import_graph()
    graph["proxsmc.engine.integrate"].add("proxsmc.scenario")
    found = circles(graph)
    assert found and {"proxsmc.engine.integrate", "proxsmc.scenario"} <= set(found[0])


# -- a folder per kind of component ----------------------------------------------------------
KINDS = ("plants", "controllers", "estimators", "sensors", "disturbances", "faults")


def _components():
    """(kind folder, descriptor class, its compiled laws) of every registered component."""
    from proxsmc.controllers import CONTROLLERS
    from proxsmc.disturbances import DISTURBANCES
    from proxsmc.estimators import ESTIMATOR_CLASSES
    from proxsmc.faults import _KINDS
    from proxsmc.plants import PLANTS
    from proxsmc.plants.joints import _COMPILED, JOINT_PLANTS
    from proxsmc.sensors import VELOCITY_ESTIMATORS

    joint_laws = {code: laws for code, *laws in _COMPILED.values()}
    for cls in PLANTS.values():
        yield "plants", cls, (cls.fb_law, cls.switch_law)
    for cls in JOINT_PLANTS.values():
        yield "plants", cls, joint_laws.get(cls.jtype, ())
    for cls in CONTROLLERS.values():
        yield "controllers", cls, (cls.law, cls.gap)
    for cls in ESTIMATOR_CLASSES.values():
        yield "estimators", cls, (cls.law,)
    for cls in VELOCITY_ESTIMATORS.values():
        yield "sensors", cls, (cls.step,)
    for cls in DISTURBANCES.values():
        yield "disturbances", cls, (cls.law,)
    for cls in _KINDS.values():
        yield "faults", cls, (cls.law,)


def misplaced(components) -> list[str]:
    """The components whose descriptor is not in a module of its kind's folder, or whose
    compiled laws are not in that same module."""
    from proxsmc._jit import py

    bad = []
    for kind, cls, laws in components:
        if not cls.__module__.startswith(f"proxsmc.{kind}."):
            bad.append(f"{cls.__name__} in {cls.__module__}")
        for fn in laws:
            if fn is not None and py(fn).__module__ != cls.__module__:
                bad.append(f"{cls.__name__}'s {py(fn).__name__} in {py(fn).__module__}")
    return bad


def test_each_component_is_one_module_of_its_kinds_folder_with_its_laws():
    found = list(_components())
    assert {kind for kind, _, _ in found} == set(KINDS)
    assert len(found) >= 30  # every built-in: 6 plants, 6 laws, 3 + 4 estimators, 4 + 8 more
    assert misplaced(found) == []


def test_a_misplaced_component_is_found():
    """The check itself: a law kept in the engine, a descriptor outside its folder."""
    from proxsmc.controllers import EPSMC
    from proxsmc.engine.controllers import implicit_sgn_solve
    from proxsmc.sensors import Sensor

    class Stray(EPSMC):
        law = implicit_sgn_solve

    assert misplaced([("controllers", Stray, (Stray.law,))]) == [
        f"Stray in {__name__}", "Stray's implicit_sgn_solve in proxsmc.engine.controllers"]
    assert misplaced([("faults", Sensor, ())]) == ["Sensor in proxsmc.sensors.sensor"]


# the compiled engine: its tables are filled by the components' registration, so it imports
# none of them (the closed loop's preparation, the tiers and the kernel building may)
COMPILED_ENGINE = ("controllers", "disturbance", "integrate", "joints", "kernel_key", "lockstep",
                   "openloop", "plants", "record", "sensors")


def component_imports(graph) -> list[tuple[str, str]]:
    return sorted((m, d) for m in (f"proxsmc.engine.{x}" for x in COMPILED_ENGINE)
                  for d in graph[m] if d.split(".")[1] in KINDS)


def test_the_compiled_engine_imports_no_component():
    graph = import_graph()
    assert all(f"proxsmc.engine.{x}" in graph for x in COMPILED_ENGINE)
    assert component_imports(graph) == []
    graph["proxsmc.engine.joints"].add("proxsmc.controllers.epsmc")  # the check can fail
    assert component_imports(graph) == [("proxsmc.engine.joints", "proxsmc.controllers.epsmc")]
