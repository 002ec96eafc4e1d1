"""The scenario tables' common readers: a table, its ``type`` key, a plant from its table.

Shared by the closed-loop scenarios (:mod:`proxsmc.scenario`) and the open-loop ones
(:mod:`proxsmc.openloop`), below both.
"""

from __future__ import annotations

from .params import ScenarioError, build, suggest
from .plants import PLANTS, PMA, PMA_PRESETS

__all__ = ["table_of", "type_of", "plant_from"]


def table_of(doc: dict, name: str) -> dict:
    t = doc.get(name, {})
    if not isinstance(t, dict):
        raise ScenarioError(f"[{name}] must be a table, got {type(t).__name__}")
    return dict(t)


def type_of(table: dict, where: str, registry: dict, default: str | None = None) -> str:
    kind = table.pop("type", default)
    if kind is None:
        raise ScenarioError(f"[{where}] missing required key 'type' (one of "
                            f"{', '.join(registry)})")
    if not isinstance(kind, str):
        raise ScenarioError(f"[{where}] type must be a string, got {kind!r}")
    if kind not in registry:
        raise ScenarioError(f"[{where}] type: unknown '{kind}'" + suggest(kind, registry)
                            + f"; known: {', '.join(registry)}")
    return kind


def plant_from(table: dict, where: str):
    table = dict(table)
    kind = type_of(table, where, PLANTS)
    cls = PLANTS[kind]
    preset = table.pop("preset", None)
    if preset is not None and not isinstance(preset, str):
        raise ScenarioError(f"[{where}] preset must be a string, got {preset!r}")
    if preset is not None:
        if cls is not PMA:
            raise ScenarioError(f"[{where}] preset: plant type '{kind}' has no presets")
        if preset not in PMA_PRESETS:
            raise ScenarioError(f"[{where}] preset: unknown '{preset}'"
                                + suggest(str(preset), PMA_PRESETS)
                                + f"; known: {', '.join(PMA_PRESETS)}")
        table = {**PMA_PRESETS[preset], **table}
    return build(cls, table, where)
