"""The live Foxglove view: the viewer with outputs ["foxglove"] on a real router serves the
export's topics over the Foxglove WebSocket protocol on loopback; a plain WebSocket client
subscribes and decodes a belief with its category names."""

from __future__ import annotations

import json
import struct
import time

import msgspec
import pytest
from bus_fixtures import ROBOT, bus_config, free_port, saguri_argv
from test_viewer import loop_messages
from test_viewer_entry import _listeners
from websockets.sync.client import connect

from shared.contract import decode, encode, keys
from shared.contract import messages as m

pytestmark = pytest.mark.integration
NAMES = ["c0 cup", "c1 bell", "new"]


def _named_loop():
    out = []
    for key, payload in loop_messages():
        if key == keys.belief(ROBOT):
            msg = decode(payload, m.BeliefMsg)
            msg.categories = NAMES
            payload = encode(msg)
        out.append((key, payload))
    return out


def _advertised(ws, topics: set[str], timeout: float = 30.0) -> dict[str, dict]:
    seen: dict[str, dict] = {}
    deadline = time.monotonic() + timeout
    while not topics <= set(seen):
        msg = ws.recv(timeout=max(0.1, deadline - time.monotonic()))
        if isinstance(msg, str) and json.loads(msg)["op"] == "advertise":
            seen.update({c["topic"]: c for c in json.loads(msg)["channels"]})
    return seen


def test_live_foxglove_view_serves_the_export_topics(router, start_process):
    from shared.bus.zbus import ZenohBus

    port = free_port()
    proc = start_process(saguri_argv(
        "run", "viewer", "--connect", router, "--set", f"bus.robot={ROBOT}",
        "--set", 'viewer.outputs=["foxglove"]', "--set", f"viewer.foxglove_port={port}",
        "--set", "viewer.image_period_s=0", "--instance", "viewer_foxglove"), "viewer")
    proc.wait_for_output("ready", timeout=60)
    assert f"foxglove ws://127.0.0.1:{port}" in proc.output()
    assert _listeners(port) == {"127.0.0.1"}
    messages = _named_loop()
    belief_topic = f"/{ROBOT}/belief"
    with ZenohBus.open(bus_config(router)) as bus, \
            connect(f"ws://127.0.0.1:{port}", subprotocols=["foxglove.sdk.v1"]) as ws:
        assert bus.wait_matching(sorted({k for k, _ in messages}), 10) == set()
        for key, payload in messages:  # the channels appear with their first message
            bus.publish(key, payload)
        channels = _advertised(ws, {belief_topic, f"/{ROBOT}/camera/look/view0",
                                    f"/{ROBOT}/decision", f"/{ROBOT}/log"})
        assert channels[f"/{ROBOT}/camera/look/view0"]["schemaName"] == "foxglove.RawImage"
        belief = channels[belief_topic]
        assert belief["encoding"] == "json" and belief["schemaEncoding"] == "jsonschema"
        assert "posterior" in json.loads(belief["schema"])["properties"]
        ws.send(json.dumps({"op": "subscribe",
                            "subscriptions": [{"id": 7, "channelId": belief["id"]}]}))
        decoded = None
        deadline = time.monotonic() + 30
        while decoded is None and time.monotonic() < deadline:
            for key, payload in messages:
                if key == keys.belief(ROBOT):
                    bus.publish(key, payload)
            try:
                frame = ws.recv(timeout=1.0)
            except TimeoutError:
                continue
            if isinstance(frame, bytes) and frame[0] == 1:  # message data
                assert struct.unpack_from("<I", frame, 1)[0] == 7
                decoded = json.loads(frame[13:])
    assert decoded is not None, proc.output()[-2000:]
    sent = msgspec.msgpack.decode(dict(messages)[keys.belief(ROBOT)])
    assert decoded["categories"] == NAMES
    assert len(decoded["posterior"]) == len(NAMES) == len(sent["categories"])
    assert proc.stop() == 0, proc.output()[-2000:]
    assert not _listeners(port)
