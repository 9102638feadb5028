"""Parsers of command-line values shared by several commands."""

from __future__ import annotations

import argparse
import math

from shared.errors import UsageError


def positive_seconds(text: str) -> float:
    """argparse type: a finite number of seconds > 0."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected seconds, got {text!r}") from None
    if not math.isfinite(value) or value <= 0:
        raise argparse.ArgumentTypeError(f"expected seconds > 0, got {text!r}")
    return value


def modality_ints(spec: str, flag: str,
                  expected: str = "MODALITY=N,... with integers N >= 1") -> dict[str, int]:
    """``"v=25,h=5"`` -> {"v": 25, "h": 5}; UsageError naming `flag` for a malformed item or a
    modality given twice."""
    out: dict[str, int] = {}
    for item in spec.split(","):
        name, sep, value = (x.strip() for x in item.partition("="))
        if not sep or not name or not value.isdigit() or int(value) < 1:
            raise UsageError(f"{flag}: expected {expected}, got {item!r} in {spec!r}")
        if name in out:
            raise UsageError(f"{flag}: {name!r} given twice")
        out[name] = int(value)
    return out
