"""Keys: building, parsing, and the README key table generated from the code."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from shared.contract import keys
from shared.contract.messages import MESSAGE_TYPES

README = Path(__file__).resolve().parents[1] / "README.md"
BEGIN, END = "<!-- keys:begin -->", "<!-- keys:end -->"


def test_builders():
    assert keys.raw("r1", "look") == "saguri/@v1/r1/raw/look"
    assert keys.features("r1", "*") == "saguri/@v1/r1/features/*"
    assert keys.alive("r1", "planner", "p12") == "saguri/@v1/r1/alive/planner/p12"
    assert keys.plan("r1") == "saguri/@v1/r1/plan"
    assert keys.ALL == "saguri/@v1/**"
    for bad in ("Look", "a/b", "", "a-b", "**x"):
        with pytest.raises(keys.KeyExprError):
            keys.raw("r1", bad)


def test_parse_roundtrip_and_rejection():
    p = keys.parse(keys.status("r1", "planner"))
    assert (p.robot, p.kind, p.detail) == ("r1", "status", ("planner",))
    assert p.spec.message == "Status"
    for bad in ("saguri/@v2/r1/belief", "saguri/@v1/r1/nope", "saguri/@v1/r1/belief/x",
                "saguri/@v1/r1/raw", "other/@v1/r1/belief"):
        with pytest.raises(keys.KeyExprError):
            keys.parse(bad)


def test_table_names_real_messages_and_qos():
    for spec in keys.KEYS:
        if spec.interaction != "liveliness":
            assert spec.message in MESSAGE_TYPES
            assert spec.congestion in ("block", "drop")
        if spec.reply:
            assert spec.reply in MESSAGE_TYPES
    # Only the heartbeat may be dropped; everything in the loop blocks.
    assert {s.kind for s in keys.KEYS if s.congestion == "drop"} == {"status"}


def test_readme_key_table_matches_code():
    assert README.exists(), "README.md must document the key table"
    text = README.read_text()
    assert BEGIN in text and END in text, f"README.md must contain {BEGIN} ... {END}"
    block = re.search(re.escape(BEGIN) + r"\n(.*?)" + re.escape(END), text, re.S)
    assert block, "key table markers out of order"
    assert block.group(1).strip() == keys.render_key_table().strip(), (
        "README key table is stale: paste the output of "
        "`python -c 'from shared.contract.keys import render_key_table as r; print(r())'`")
