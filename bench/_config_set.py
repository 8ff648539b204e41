"""`--set SECTION.FIELD=VALUE` for the benches: change config fields from the command line."""
from __future__ import annotations

import excavision as ev


def apply_sets(cfg: ev.Config, sets: list[str]) -> ev.Config:
    """Set each SECTION.FIELD=VALUE of `sets` on `cfg` (the value parsed as the field's type)."""
    for kv in sets:
        key, value = kv.split("=", 1)
        section, field = key.split(".")
        sec = getattr(cfg, section)
        old = getattr(sec, field)
        if isinstance(old, bool):
            new = value.lower() in ("1", "true", "on")
        else:
            new = type(old)(value)
        setattr(sec, field, new)
    return cfg
