"""The remote-planner security setup: TLS with mutual authentication and the deny-by-default
ACL of deploy/zenoh/router-tls.json5, with certificates from deploy/gen-certs.sh."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import pytest
from bus_fixtures import REPO, ROBOT, Proc, free_port, saguri_argv, wait_until

from shared.bus.base import QueryError
from shared.bus.zbus import ZenohBus
from shared.config import BusConfig
from shared.contract import keys

pytestmark = pytest.mark.integration


def _tls(certs: Path, who: str) -> list[str]:
    side = "listen" if who == "router" else "connect"
    return [f"transport/link/tls/root_ca_certificate:{json.dumps(str(certs / 'ca.pem'))}",
            f"transport/link/tls/{side}_certificate:{json.dumps(str(certs / f'{who}.pem'))}",
            f"transport/link/tls/{side}_private_key:{json.dumps(str(certs / f'{who}.key'))}"]


def _gen_certs(tmp_path_factory, name: str) -> Path:
    """A fresh CA with router and client certificates, from deploy/gen-certs.sh."""
    out = tmp_path_factory.mktemp(name)
    subprocess.run([str(REPO / "deploy" / "gen-certs.sh"), str(out)], check=True,
                   capture_output=True)
    return out


@pytest.fixture(scope="module")
def certs(tmp_path_factory) -> Path:
    return _gen_certs(tmp_path_factory, "certs")


@pytest.fixture(scope="module")
def stranger(tmp_path_factory) -> Path:
    """Certificates from another CA, which the router does not trust."""
    return _gen_certs(tmp_path_factory, "other_ca")


@pytest.fixture(scope="module")
def secure_router(certs, tmp_path_factory):
    tcp, tls = f"tcp/127.0.0.1:{free_port()}", f"tls/127.0.0.1:{free_port()}"
    argv = saguri_argv("router", "--listen", tcp, "--listen", tls, "--set", f"bus.robot={ROBOT}",
                       "--set", "bus.zenoh_config=deploy/zenoh/router-tls.json5")
    for item in _tls(certs, "router"):
        argv += ["--cfg", item]
    proc = Proc(argv, tmp_path_factory.mktemp("srouter") / "router.log")
    proc.wait_for_output("ready")
    yield tcp, tls
    assert proc.stop() == 0


def _planner(certs: Path, tls: str) -> BusConfig:
    return BusConfig(robot=ROBOT, connect=[tls], zenoh_config="deploy/zenoh/planner-tls.json5",
                     cfg=_tls(certs, "planner"))


class Inbox:
    """What a subscription received, as (key, payload) pairs."""

    def __init__(self):
        self.got: list[tuple[str, bytes]] = []

    def __call__(self, key: str, payload: bytes) -> None:
        self.got.append((key, payload))

    def has(self, key: str, payload: bytes) -> bool:
        return (key, payload) in self.got

    def without(self, payload: bytes) -> list[tuple[str, bytes]]:
        return [kp for kp in self.got if kp[1] != payload]


def _answered(bus, key: str, want: bytes) -> bool:
    try:
        return bus.query(key, b"q", 1) == [want]
    except QueryError:
        return False  # the queryable's declaration is still on its way


def test_planner_certificate_may_only_act_as_a_planner(certs, secure_router):
    tcp, tls = secure_router
    local_got, planner_got = Inbox(), Inbox()
    with ZenohBus.open(BusConfig(robot=ROBOT, connect=[tcp])) as local, \
            ZenohBus.open(_planner(certs, tls)) as planner:
        local.subscribe(keys.robot_all(ROBOT), local_got)
        planner.subscribe(keys.belief(ROBOT), planner_got)
        planner.subscribe(keys.raw(ROBOT, "*"), planner_got)
        planner.serve(keys.plan(ROBOT), lambda q: (q.reply(b"plan-ok"), q.drop()))
        local.serve(keys.model(ROBOT), lambda q: (q.reply(b"model-ok"), q.drop()))
        local.serve(keys.posterior(ROBOT), lambda q: (q.reply(b"posterior"), q.drop()))
        token = planner.token(keys.alive(ROBOT, "planner", "remote"))  # noqa: F841 - keep it
        # Every declaration has reached the other side: probes get through, queries answered.
        probe = b"probe"
        wait_until(lambda: planner_got.has(keys.belief(ROBOT), probe),
                   "the planner's subscription",
                   every=lambda: local.publish(keys.belief(ROBOT), probe))
        wait_until(lambda: local_got.has(keys.decision(ROBOT), probe), "the local subscription",
                   every=lambda: planner.publish(keys.decision(ROBOT), probe))
        wait_until(lambda: _answered(local, keys.plan(ROBOT), b"plan-ok"), "the plan queryable")
        wait_until(lambda: _answered(planner, keys.model(ROBOT), b"model-ok"),
                   "the model queryable")
        wait_until(lambda: keys.alive(ROBOT, "planner", "remote") in local.alive(
            keys.alive(ROBOT, "**")), "the planner's token")
        # Allowed: what a planner does, every time (the router lets the planner learn the
        # robot's subscriptions, else its session would not send past the first).
        decisions = [b"d%d" % i for i in range(20)]
        for d in decisions:
            planner.publish(keys.decision(ROBOT), d)
        local.publish(keys.belief(ROBOT), b"b")
        local.publish(keys.raw(ROBOT, "look"), b"r")
        # Denied: anything else.
        planner.publish(keys.raw(ROBOT, "look"), b"forged")
        planner.publish(keys.features(ROBOT, "v"), b"forged")
        with pytest.raises(QueryError):
            planner.query(keys.posterior(ROBOT), b"q", 1)
        # The planner's status goes at the lowest priority, after everything above: once it
        # is in, a forged sample would be in too. The robot's last sample marks the same for
        # what the planner receives.
        planner.publish(keys.status(ROBOT, "planner"), b"last")
        local.publish(keys.belief(ROBOT), b"last")
        wait_until(lambda: local_got.has(keys.status(ROBOT, "planner"), b"last"), "the last status")
        wait_until(lambda: planner_got.has(keys.belief(ROBOT), b"last"), "the last belief")
    got_local, got_planner = local_got.without(probe), planner_got.without(probe)
    assert [p for k, p in got_local if k == keys.decision(ROBOT)] == decisions
    assert (keys.raw(ROBOT, "look"), b"forged") not in got_local
    assert (keys.features(ROBOT, "v"), b"forged") not in got_local
    # The planner sees beliefs, never the robot's raw data (only its own forged sample,
    # which a session always delivers to its own subscribers).
    assert sorted(got_planner) == [(keys.belief(ROBOT), b"b"), (keys.belief(ROBOT), b"last"),
                                   (keys.raw(ROBOT, "look"), b"forged")]


def test_a_message_over_the_routers_size_limit_is_dropped_not_fatal(certs, secure_router):
    """deploy/zenoh/router-tls.json5 caps what the router reassembles just above the largest
    payload a key accepts; a larger one from a TLS peer is dropped, the peer stays usable."""
    import zenoh

    limit = json.loads(zenoh.Config.from_file(str(REPO / "deploy" / "zenoh" / "router-tls.json5"))
                       .get_json("transport/link/rx/max_message_size"))
    assert max(keys.payload_limits().values()) < limit < 2**30  # zenoh's default: 1 GiB
    tcp, tls = secure_router
    local_got = Inbox()
    with ZenohBus.open(BusConfig(robot=ROBOT, connect=[tcp])) as local, \
            ZenohBus.open(_planner(certs, tls)) as planner:
        local.subscribe(keys.decision(ROBOT), local_got)
        wait_until(lambda: local_got.got, "the subscription",
               every=lambda: planner.publish(keys.decision(ROBOT), b"probe"))
        planner.publish(keys.decision(ROBOT), b"x" * (limit + 1024))
        planner.publish(keys.decision(ROBOT), b"small")
        wait_until(lambda: local_got.has(keys.decision(ROBOT), b"small"), "the small one after")
    assert all(len(p) < limit for _, p in local_got.got)


def test_unknown_certificates_cannot_connect(certs, stranger, secure_router):
    _, tls = secure_router
    bad = BusConfig(robot=ROBOT, connect=[tls], zenoh_config="deploy/zenoh/planner-tls.json5",
                    cfg=[*_tls(certs, "planner")[:1], *_tls(stranger, "planner")[1:]])
    none = BusConfig(robot=ROBOT, connect=[tls],
                     cfg=[f"transport/link/tls/root_ca_certificate:"
                          f"{json.dumps(str(certs / 'ca.pem'))}"])
    for cfg in (bad, none):
        cfg.cfg.append("connect/timeout_ms:1000")
        with pytest.raises(QueryError) as err:
            ZenohBus.open(cfg).close()
        # Zenoh reports a refused TLS session like an absent router ("Timeout!"): the
        # message must say which it is.
        assert f"no router answered at {tls} over TLS: it accepts connections, so the TLS " \
            "session was refused; check the certificate/CA" in str(err.value)
    absent = f"tls/127.0.0.1:{free_port()}"
    with pytest.raises(QueryError, match=f"no router reachable at {absent}: nothing accepts"):
        ZenohBus.open(BusConfig(robot=ROBOT, connect=[absent], cfg=_tls(certs, "planner"))).close()
