"""Run-file records as comparable rows, from the project's reader and from the plain `mcap`
package's readers (for tests that check one against the other)."""

from __future__ import annotations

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
