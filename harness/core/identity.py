"""Canonical hashing: what makes two units, configs or parts the same thing."""

from __future__ import annotations

import dataclasses
import hashlib
import json
from typing import Any


def canonical_json(obj: Any) -> str:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), default=str)


def short_hash(obj: Any, n: int = 16) -> str:
    return hashlib.sha256(canonical_json(obj).encode()).hexdigest()[:n]


# Field metadata for a config field added after results were logged: at its default it is left out of
# the config dict (so of every unit id and config hash, which then stay what they were), any other value
# is in it. `dataclasses.field(default=..., metadata={OMIT_AT_DEFAULT: True})`.
OMIT_AT_DEFAULT = "omit_at_default"


def config_dict(config: Any) -> dict:
    """A typed config as the plain dict its method is rebuilt from (`Config(**d)`) and hashed by."""
    if not dataclasses.is_dataclass(config):
        return {}
    out = dataclasses.asdict(config)
    for f in dataclasses.fields(config):
        if f.metadata.get(OMIT_AT_DEFAULT) and out[f.name] == f.default:
            del out[f.name]
    return out
