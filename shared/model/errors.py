"""The error the statistics core raises for arguments it cannot work with."""

from __future__ import annotations

from shared.errors import SaguriError


class ModelError(SaguriError, ValueError):
    """Bad arguments of the model core: shapes, counts, sizes, policies (the message names them)."""
