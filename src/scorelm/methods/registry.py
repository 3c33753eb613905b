"""One registry for methods, by name (``@register("score")``).

Adding a method: write ``methods/<name>.py`` with a ``Method`` subclass decorated
with ``@register("<name>")``, then add the module to ``_MODULES`` below.
"""
from __future__ import annotations

import importlib
from typing import Callable

from .base import Method

_REGISTRY: dict[str, type[Method]] = {}

# Modules imported on first lookup so that registering never needs a manual import.
_MODULES = ("scorelm.methods.score.method", "scorelm.methods.centroid", "scorelm.methods.raw_readout",
            "scorelm.methods.rdcnn", "scorelm.methods.coral", "scorelm.methods.mixstyle",
            "scorelm.methods.darm", "scorelm.methods.dddg", "scorelm.methods.bdc",
            "scorelm.methods.dwcn", "scorelm.methods.radrnet")


def register(name: str) -> Callable[[type[Method]], type[Method]]:
    def deco(cls: type[Method]) -> type[Method]:
        if name in _REGISTRY and _REGISTRY[name] is not cls:
            raise ValueError(f"method {name!r} is already registered by {_REGISTRY[name].__module__}")
        cls.name = name
        _REGISTRY[name] = cls
        return cls
    return deco


def _load_all() -> None:
    for mod in _MODULES:
        try:
            importlib.import_module(mod)
        except ModuleNotFoundError as exc:
            if exc.name != mod:
                raise


def available() -> list[str]:
    _load_all()
    return sorted(_REGISTRY)


def get(name: str) -> type[Method]:
    _load_all()
    if name not in _REGISTRY:
        raise KeyError(f"unknown method {name!r}; registered: {', '.join(sorted(_REGISTRY))}")
    return _REGISTRY[name]


def create(name: str, profile: str = "quick", **overrides) -> Method:
    return get(name)(profile=profile, **overrides)


def recipe_overrides(methods: list[str], assignments: dict[str, str]) -> tuple[tuple[str, object], ...]:
    """``evaluate --recipe``'s settings as job overrides, sorted by key: {"ssl_weight": "0"} -> (("ssl_weight", 0.0),).

    Every method of ``methods`` must offer every key (``Method.recipe_fields``); a value is parsed as
    JSON and must have the type of the key's paper value (an integer is accepted for a float); a setting
    whose paper value is None (``max_frames_per_window``: all frames) takes a number of its declared type
    (``Method.recipe_type``) or ``null``. Raises ValueError naming the method, the key and what it takes.
    """
    from ..overrides import parse_value

    out = []
    for key in sorted(assignments):
        if key == "variant":
            raise ValueError("--recipe variant: choose variants with --experiments ablations --variants")
        value = parse_value(assignments[key])
        for name in methods:
            fields = get(name).recipe_fields()
            if key not in fields:
                offered = ", ".join(sorted(fields)) if fields else "none"
                raise ValueError(f"--recipe {key}: method {name!r} has no such recipe setting (it takes: {offered})")
            paper, wanted = fields[key], get(name).recipe_type(key)
            if value is None and paper is None:
                continue                               # null: the paper value of an optional setting
            if wanted is float and isinstance(value, int) and not isinstance(value, bool):
                value = float(value)
            if type(value) is not wanted:
                also = " or null" if paper is None else ""
                raise ValueError(f"--recipe {key}={assignments[key]}: {name!r} needs a value of type "
                                 f"{wanted.__name__}{also} (paper value {paper!r})")
        out.append((key, value))
    return tuple(out)
