"""Read a Foxglove export back with the plain ``mcap`` reader and validate every message
against its channel's schema: JSON messages with ``jsonschema``, protobuf messages by parsing
them with the message class built from the schema's own FileDescriptorSet."""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path

import jsonschema
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from mcap.reader import make_reader


def _protobuf_class(schema):
    fds = descriptor_pb2.FileDescriptorSet.FromString(schema.data)
    pool = descriptor_pool.DescriptorPool()
    for fd in fds.file:
        pool.Add(fd)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(schema.name))


def read_validated(path: Path) -> dict[str, list]:
    """topic -> decoded messages (dicts for JSON, protobuf objects), every one validated;
    AssertionError naming the first message that does not match its schema."""
    out: dict[str, list] = {}
    validators, classes = {}, {}
    with open(path, "rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics.message_count > 0
        counts = Counter()
        for schema, channel, message in reader.iter_messages():
            assert schema is not None, f"{channel.topic}: no schema"
            if channel.message_encoding == "json":
                assert schema.encoding == "jsonschema", channel.topic
                v = validators.get(schema.id)
                if v is None:
                    doc = json.loads(schema.data)
                    jsonschema.Draft202012Validator.check_schema(doc)
                    v = validators[schema.id] = jsonschema.Draft202012Validator(doc)
                value = json.loads(message.data)
                errors = sorted(v.iter_errors(value), key=str)
                assert not errors, f"{channel.topic}: {errors[0].message}"
            else:
                assert channel.message_encoding == "protobuf" == schema.encoding
                cls = classes.get(schema.id) or classes.setdefault(schema.id,
                                                                    _protobuf_class(schema))
                value = cls.FromString(message.data)
                # every byte is a known field of the schema: it re-encodes to the same bytes
                assert value.SerializeToString() == message.data, channel.topic
            out.setdefault(channel.topic, []).append(value)
            counts[channel.topic] += 1
        assert sum(counts.values()) == summary.statistics.message_count
    return out
