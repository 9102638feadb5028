"""Parsers of command-line values shared by several commands."""

from __future__ import annotations


def modality_ints(spec: str, flag: str,
                  expected: str = "MODALITY=N,... with integers N >= 1") -> dict[str, int]:
    """``"v=25,h=5"`` -> {"v": 25, "h": 5}; SystemExit naming `flag` for a malformed item or a
    modality given twice."""
    out: dict[str, int] = {}
    for item in spec.split(","):
        name, sep, value = (x.strip() for x in item.partition("="))
        if not sep or not name or not value.isdigit() or int(value) < 1:
            raise SystemExit(f"{flag}: expected {expected}, got {item!r} in {spec!r}")
        if name in out:
            raise SystemExit(f"{flag}: {name!r} given twice")
        out[name] = int(value)
    return out
