"""Recipes as records store them: flattened, JSON-comparable settings, and what changed between two.

A job record stores the recipe it ran (``config``: the method's ``config_dict()``, nested dataclasses
as nested dicts). The report compares those stored recipes with each method's paper recipe, and the
sweep compares a done record it reuses with the recipe the job would run now.
"""
from __future__ import annotations

import json
from typing import Any


def json_value(v: Any) -> Any:
    """``v`` as a JSON round trip gives it back (tuples as lists), so a stored and a live setting compare."""
    return json.loads(json.dumps(v, sort_keys=True, default=str))


def flat_settings(d: dict, prefix: str = "") -> dict[str, Any]:
    """Nested settings as one level (``pretrain.epochs``), each value JSON-normalised."""
    out: dict[str, Any] = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(flat_settings(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = json_value(v)
    return out


def recipe_changes(stored: dict | None, now: dict) -> list[str]:
    """``"setting: stored -> now"`` for every stored setting whose value ``now`` differs (both
    ``config_dict()``-shaped); empty when nothing differs or nothing was stored. A setting only ``now``
    has is left out: settings added later default to the behaviour from before them."""
    if not stored:
        return []
    a, b = flat_settings(stored), flat_settings(now)
    return [f"{k}: {a[k]!r} -> {b.get(k)!r}" for k in sorted(a) if a[k] != b.get(k)]
