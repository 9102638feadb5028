"""Introspection pieces: JSON views of messages, key expressions, rates; `saguri echo` of
valid and invalid payloads published on a real router."""

from __future__ import annotations

import json
import subprocess

import msgpack
import numpy as np
import pytest
from bus_fixtures import REPO, bus_config, saguri_argv

from services.inspect.jsonview import message_json, raw_json, summarise
from services.inspect.live import Rate, key_expr
from shared.bus.zbus import ZenohBus
from shared.contract import encode, keys
from shared.contract import messages as m


def belief_msg(robot: str, n: int = 3) -> m.BeliefMsg:
    particles = np.full((50, n), 1.0 / n)
    return m.BeliefMsg(header=m.header(robot, "test/pub", 1, 2), model_id="abc",
                       belief=m.BeliefState(observed=["v"], posterior=np.full(n, 1.0 / n),
                                            particles=particles))


def test_small_arrays_whole_large_ones_summarised():
    assert summarise(np.arange(3)) == [0, 1, 2]
    s = summarise(np.arange(100, dtype=np.uint8).reshape(10, 10))
    assert s == {"dtype": "uint8", "shape": [10, 10], "min": 0, "max": 99, "mean": 49.5}
    assert summarise(np.arange(100), max_items=-1) == list(range(100))
    d = message_json(belief_msg("r"))
    assert d["type"] == "belief" and d["belief"]["posterior"] == pytest.approx([1 / 3] * 3)
    assert d["belief"]["particles"]["shape"] == [50, 3]
    assert d["header"]["episode"] == 1 and d["header"]["step"] == 2


def test_raw_json_needs_no_contract():
    payload = msgpack.packb({"a": b"\x00\x01", "arr": {"dtype": "int64", "shape": [2],
                                                       "data": np.array([4, 5]).tobytes()}})
    assert raw_json(payload) == {"a": "AAE=", "arr": [4, 5]}
    with pytest.raises(ValueError, match="not msgpack"):
        raw_json(b"\xc1")


def test_key_expressions():
    assert key_expr("belief", None) == "saguri/@v1/*/belief"
    assert key_expr("features/*", "sim") == "saguri/@v1/sim/features/*"
    assert key_expr("saguri/@v1/sim/**", "other") == "saguri/@v1/sim/**"
    with pytest.raises(ValueError, match="not a valid key expression"):
        key_expr("a//b?x", None)


def test_rate_over_known_receive_times():
    r = Rate(window=3)
    for t in (0.0, 0.1, 0.3, 0.6, 1.0):  # intervals 0.1 0.2 0.3 0.4; the window keeps 3
        r.add(int(t * 1e9), 10)
    st = r.stats()
    assert st["count"] == 5 and st["window"] == 3
    assert st["rate_hz"] == pytest.approx(3 / 0.9, rel=1e-3)
    assert st["min_s"] == pytest.approx(0.2) and st["max_s"] == pytest.approx(0.4)
    assert Rate().stats() == {"count": 0, "rate_hz": None}


@pytest.mark.integration
def test_echo_prints_valid_and_invalid_payloads(router, start_process, tmp_path):
    robot = "echo_unit"
    proc = start_process(saguri_argv("echo", "belief", "--robot", robot, "--connect", router,
                                     "-n", "3", "--timeout", "60"), "echo")
    with ZenohBus.open(bus_config(router, robot)) as bus:
        assert not bus.wait_matching([keys.belief(robot)], 30)  # only echo subscribes
        bus.publish(keys.belief(robot), encode(belief_msg(robot)))
        bus.publish(keys.belief(robot), b"\x93garbage")
        bus.publish(keys.belief(robot), encode(belief_msg(robot, 4)))
        assert proc.popen.wait(60) == 0, proc.output()
    lines = [json.loads(x) for x in proc.output().splitlines() if x.startswith("{")]
    assert [ln["key"] for ln in lines] == [keys.belief(robot)] * 3
    assert lines[0]["message"]["model_id"] == "abc"
    assert "error" in lines[1] and lines[1]["bytes"] == 8
    assert len(lines[2]["message"]["belief"]["posterior"]) == 4
    raw = subprocess.run(saguri_argv("echo", "--help"), capture_output=True, text=True,
                         cwd=REPO)
    assert "examples:" in raw.stdout and "saguri echo belief" in raw.stdout
