"""A recorded run -> a .rrd with the live viewer's views (``saguri replay --to-rrd``)."""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

from services.nodes.viewer.service import ViewerSection, close_recording, open_recording
from services.nodes.viewer.views import LoopLogger
from shared.contract import ContractError


def to_rrd(records: Iterable, out: str | Path, run_id: str,
           image_period_s: float = 0.5) -> dict[str, int]:
    """Log every record (``shared.recording.Record``) like the live viewer; rows per entity.
    Records that do not decode are counted as ``rejected``, never logged."""
    rec, _ = open_recording(ViewerSection(outputs=["save"], path=str(out)), run_id)
    logger = LoopLogger(rec, image_period_s)
    rejected = 0
    try:
        for r in records:
            if r.message_type is None:
                continue
            try:
                msg = r.decode()
            except ContractError:
                rejected += 1
                continue
            logger.log(msg, r.log_time_ns)
    finally:
        close_recording(rec)
    return {**logger.counts, "rejected": rejected}
