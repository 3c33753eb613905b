"""Dotted-path overrides of frozen configuration dataclasses (``KEY=VALUE`` on the command line).

Used for the simulator's physics (``scorelm simulate --set scene.stop_prob=1.0``) and the fixed
front end's detector settings (``scorelm extract --frontend threshold_db=15``), both for
sensitivity studies; the chosen settings are recorded with what they produce (the campaign
manifest, the token stores' front-end configuration).
"""
from __future__ import annotations

import json
from dataclasses import fields, is_dataclass, replace
from typing import Iterable


def parse_value(text: str):
    """'1.0' -> 1.0, '3' -> 3, 'true' -> True, '[1, 2]' -> (1, 2); anything else stays a string."""
    try:
        v = json.loads(text)
    except json.JSONDecodeError:
        return text
    return tuple(v) if isinstance(v, list) else v


def parse_assignments(items: Iterable[str], option: str) -> dict[str, str]:
    """['a.b=1', 'c=x'] -> {'a.b': '1', 'c': 'x'}; ValueError naming ``option`` for an item without '='."""
    out = {}
    for item in items:
        key, eq, value = item.partition("=")
        if not eq or not key.strip():
            raise ValueError(f"{option} takes KEY=VALUE; got {item!r}")
        out[key.strip()] = value.strip()
    return out


def apply_overrides(config, overrides: dict[str, object]):
    """``config`` with dotted-path fields replaced, e.g. {"scene.stop_prob": 1.0, "faults.zero_device_frames": 0}.

    Values may be strings (parsed as JSON numbers, booleans or lists). Nested frozen dataclasses are
    rebuilt with ``dataclasses.replace`` so their ``__post_init__`` validation runs. Unknown fields
    raise ValueError naming the field and the valid ones; so does a value of another type.
    """
    for key, value in overrides.items():
        parts = key.split(".")
        chain = [config]
        for name in parts[:-1]:
            node = chain[-1]
            names = {f.name for f in fields(node)}
            if name not in names or not is_dataclass(getattr(node, name)):
                raise ValueError(f"override {key!r}: {type(node).__name__} has no section {name!r}; "
                                 f"sections: {sorted(n for n in names if is_dataclass(getattr(node, n)))}")
            chain.append(getattr(node, name))
        leaf = chain[-1]
        names = {f.name for f in fields(leaf)}
        if parts[-1] not in names:
            raise ValueError(f"override {key!r}: {type(leaf).__name__} has no field {parts[-1]!r}; "
                             f"fields: {sorted(names)}")
        old = getattr(leaf, parts[-1])
        new = parse_value(value) if isinstance(value, str) else value
        if isinstance(old, float) and isinstance(new, int) and not isinstance(new, bool):
            new = float(new)
        if is_dataclass(old) or (old is not None and type(new) is not type(old)
                                 and not (isinstance(old, tuple) and isinstance(new, tuple))):
            raise ValueError(f"override {key!r}: expected a {type(old).__name__} like {old!r}; got {value!r}")
        updated = replace(leaf, **{parts[-1]: new})
        for node, name in zip(reversed(chain[:-1]), reversed(parts[:-1])):
            updated = replace(node, **{name: updated})
        config = updated
    return config
