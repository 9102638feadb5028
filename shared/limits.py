"""Limits on the parameters that several places check, each defined once.

The message contract (queries asking for a sample count), the configuration (a service's
setting, refused when the configuration loads) and the services use the same ``Limit``, so a
value one of them accepts is never refused by another later. Configuration fields carry
theirs as ``Annotated[int, N_SAMPLES]`` (``shared.config`` checks it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal, get_args


@dataclass(frozen=True)
class Limit:
    """``low <= value <= high`` (``low < value`` if not ``low_inclusive``; None: unbounded),
    or exactly ``off`` (a value that switches the setting off, e.g. -1)."""

    low: float | None = None
    high: float | None = None
    why_low: str = ""  # why a smaller value cannot work
    why_high: str = ""  # why a larger value is refused
    low_inclusive: bool = True
    off: float | None = None

    def violation(self, value) -> tuple[str, str] | None:
        """None if ``value`` is within the limit, else (code, message): code ``too_large``
        above it, ``bad_request`` below it or for a value that is not a finite number."""
        if isinstance(value, bool) or not isinstance(value, int | float) or (
                isinstance(value, float) and not math.isfinite(value)):
            return "bad_request", f"expected a finite number, got {value!r}"
        if self.off is not None and value == self.off:
            return None
        off = "" if self.off is None else f" or {self.off:g} (off)"
        if self.high is not None and value > self.high:
            why = f" ({self.why_high})" if self.why_high else ""
            return "too_large", f"{value!r} exceeds {self.high:g}{why}"
        if self.low is not None and (value < self.low or (value == self.low
                                                          and not self.low_inclusive)):
            sign = ">=" if self.low_inclusive else ">"
            why = f" ({self.why_low})" if self.why_low else ""
            return "bad_request", f"must be {sign} {self.low:g}{off}, got {value!r}{why}"
        return None


# Posterior samples K of one recognition (the particles of a belief): a standard error of the
# K terms needs two of them; information gain costs O(K^2 V), which bounds what one request
# may ask for.
N_SAMPLES = Limit(2, 20_000, why_low="a standard error needs 2 samples",
                  why_high="information gain costs O(K^2 V)")
PARTICLES = N_SAMPLES
N_BURNIN = Limit(0, None)
COUNT = Limit(0, None)
COUNT_OR_OFF = Limit(0, None, off=-1)
QUEUE_SIZE = Limit(1, None, why_low="a bounded inbox holds at least one message")
POSITIVE_SECONDS = Limit(0, None, low_inclusive=False)
SECONDS = Limit(0, None)
SHARE = Limit(0, 1, low_inclusive=False)  # a fraction of something, above 0

Policy = Literal["greedy", "lazy_greedy", "random", "cost_aware"]
POLICIES: tuple[str, ...] = get_args(Policy)
# what an information gain is about (shared.model.infogain.IG_TARGETS)
IgTarget = Literal["category", "particle"]
