"""Keys: building, parsing, and the README key table generated from the code."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from shared.contract import keys
from shared.contract.messages import MESSAGE_TYPES

README = Path(__file__).resolve().parents[2] / "README.md"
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


def _project_exprs() -> list[str]:
    """The key shapes the project builds (concrete keys, each builder's wildcards, the
    recorder's and launcher's subscriptions) and a few verbatim and edge cases."""
    out = [keys.ALL, keys.robot_all("r1"), keys.robot_all("*"), keys.alive("r1"),
           keys.alive("r1", "**"), keys.alive("*", "planner"), "saguri/**", "**", "*/@v1/**",
           "saguri/@v2/r1/belief", "saguri/*/r1/belief", "saguri/@v1", "saguri/@v1/*",
           "saguri/@v1/**/belief", "saguri/@v1/*/*/**", "**/belief", "**/@v1/r1/plan",
           "saguri/@v1/r1/@x/belief", "saguri/@v1/r1/*/belief"]
    for robot in ("r1", "r2", "*"):
        out += [keys.raw(robot, "look"), keys.raw(robot, "*"), keys.raw(robot, "**"),
                keys.features(robot, "v"), keys.features(robot, "*"), keys.belief(robot),
                keys.decision(robot), keys.episode(robot), keys.status(robot, "planner"),
                keys.status(robot, "*"), keys.plan(robot), keys.posterior(robot),
                keys.model(robot), keys.alive(robot, "planner", "p1")]
    return sorted(set(out))


def test_intersects_agrees_with_zenoh_on_every_pair_of_project_key_shapes():
    import zenoh

    exprs = _project_exprs()
    want = {(a, b): zenoh.KeyExpr(a).intersects(zenoh.KeyExpr(b)) for a in exprs for b in exprs}
    got = {(a, b): keys.intersects(a, b) for a in exprs for b in exprs}
    assert got == want
    assert sum(want.values()) > len(exprs)   # the table holds matches beyond a == b
    assert sum(not v for v in want.values()) > len(exprs)


@pytest.mark.parametrize("a, b", [
    ("a/**", "a"), ("a/**/b", "a/b"), ("**", "@v1"), ("*", "@v1"), ("a/*/c", "a/@x/c"),
    ("@v1/**", "@v1"), ("a/**/@v1", "a/@v1"), ("a/**/@v1", "a/b/c/@v1"), ("**/b", "a/@v1/b"),
    ("a/*", "a"), ("a/*/**", "a"), ("a/*/**", "a/b"), ("a/**", "a/**/b"), ("**/a", "a/**"),
    ("a/*/*", "a/**/b"), ("a/b", "a/b/c"), ("a/**/c/**", "a/c"), ("@a/**", "@a/@b/c"),
])
def test_intersects_agrees_with_zenoh_on_edge_cases(a, b):
    import zenoh

    want = zenoh.KeyExpr(a).intersects(zenoh.KeyExpr(b))
    assert keys.intersects(a, b) == keys.intersects(b, a) == want


@pytest.mark.parametrize("bad, words", [
    ("", "empty"), ("a//b", "empty chunk"), ("/a", "empty chunk"), ("a/", "empty chunk"),
    ("a/b*", "whole chunks"), ("a/**/**", "canon form"), ("a/**/*", "'*/**'"),
    ("a/#", "forbidden"),
])
def test_an_invalid_key_expression_is_named(bad, words):
    import zenoh

    with pytest.raises(zenoh.ZError):   # zenoh refuses it too
        zenoh.KeyExpr(bad)
    with pytest.raises(keys.KeyExprError, match=re.escape(words)):
        keys.intersects(bad, "a/b")
    with pytest.raises(keys.KeyExprError, match=re.escape(words)):
        keys.intersects("a/b", bad)


def test_sub_chunk_wildcards_are_refused_not_misread():
    with pytest.raises(keys.KeyExprError, match="sub-chunk"):
        keys.intersects("saguri/@v1/r1/raw/l$*", "saguri/@v1/r1/raw/look")


def test_a_key_chunk_has_at_most_64_characters():
    assert keys.chunk("a" * keys.MAX_CHUNK, "modality")
    with pytest.raises(keys.KeyExprError, match="longer than 64"):
        keys.features("robot", "a" * (keys.MAX_CHUNK + 1))
