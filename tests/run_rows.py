"""Run-file records as comparable rows, from the project's reader and from the plain `mcap`
package's readers (for tests that check one against the other), and a rerun recording's
rows per entity."""

from __future__ import annotations

from collections import Counter

from mcap.reader import NonSeekingReader, make_reader


def rows(records):
    return [(r.key, r.payload, r.log_time_ns, r.publish_time_ns, r.sequence) for r in records]


def plain_rows(path, seeking: bool):
    """Every message as the `mcap` package's own readers see it (CRCs checked)."""
    with open(path, "rb") as fh:
        reader = make_reader(fh, validate_crcs=True) if seeking else \
            NonSeekingReader(fh, validate_crcs=True)
        return [(ch.topic, msg.data, msg.log_time, msg.publish_time, msg.sequence)
                for _, ch, msg in reader.iter_messages()]


def rrd_rows(path) -> tuple[Counter, list]:
    """Rows per non-static entity of an `.rrd` file, and its blueprints."""
    from rerun.chunk import RrdReader

    reader = RrdReader(path)
    rows: Counter = Counter()
    for chunk in reader.stream():
        if not chunk.is_static:
            rows[chunk.entity_path] += chunk.num_rows
    return rows, reader.blueprints()
