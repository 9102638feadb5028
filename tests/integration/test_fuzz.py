"""Fuzzed payloads on every key and query of a real running stack (router, features,
inference, planner, sim driver, recorder, viewer as processes on loopback): no service exits,
every query gets a reply, valid traffic flows during and after (a full episode completes).
``saguri bench faults --fuzz 10000`` is the long version, over TCP and TLS."""

from __future__ import annotations

import pytest

from services.bench.faults import SERVICES, fuzz_stack
from shared.contract import keys

pytestmark = pytest.mark.integration


def test_a_thousand_fuzzed_payloads_end_no_service(tmp_path, model_dir, exp1_dir):
    r = fuzz_stack(tmp_path, model_dir, exp1_dir, 1000, seed=1, transport="tcp")
    assert r["service_exits"] == 0, r["exited"]
    assert set(r["exit_codes"].values()) == {0}, r["exit_codes"]  # and each stops cleanly
    kinds = {keys.kind_of(k) for k in r["keys"]}
    assert kinds == {kind for kind in keys.BY_KIND if kind != "alive"}  # every key kind
    assert r["published"] + r["queries"] == 1000 and r["queries"] > 50
    assert r["unanswered"] == 0 and r["replies_undecodable"] == 0
    assert r["replies_error"] > 0 and r["valid_queries"] > 5
    assert r["valid_queries_ok"] == r["valid_queries"]  # valid queries served during the fuzz
    ep = r["episode_after"]
    assert ep["completed"] and ep["reason"] != "timeout", ep
    assert ep["decisions"][-1] is None and len(ep["decisions"]) >= 2
    for service in SERVICES:  # each got its share of bad input, refused and counted
        counters = r["status_counters"][service]
        assert counters.get("rejected", 0) + counters.get("queries_rejected", 0) > 0, service
        assert counters.get("rejected.too_large", 0) > 0, service  # the nested map, at least
        assert counters.get("handler_errors", 0) + counters.get("queries_failed", 0) == 0, (
            service, counters)  # no service bug reached
    assert r["status_counters"]["recorder"]["recorded"] > 500
    assert r["tracebacks"] == {name: 0 for name in r["tracebacks"]}
