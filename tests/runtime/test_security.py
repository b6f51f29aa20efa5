"""The secure bus on loopback: real mutual TLS, the router's ACL, and the config builders.

One router with the ACL of cf1 and cf2 serves the whole module; each test opens the clients it
needs with `open_session`. A denial is silent (the sender sees nothing), so every "never
arrives" check first waits for a legitimate message sent after the forbidden one, then a grace.
"""

import json
import os
import threading
import time
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass

import pytest

from bus_schemas import keys
from coordinator.certificates import add_agents, init_keys
from runtime.security import (
    acl_rules,
    key_files,
    secure_bus,
    secure_client_extra,
    secure_router_extra,
    tls_endpoint,
)
from runtime.session import (
    BusConfig,
    BusConfigError,
    open_session,
    router_config,
)
from tests.support.bus import free_endpoint

AGENTS = ["cf1", "cf2"]
GRACE_S = 0.3


@dataclass
class Secure:
    keys_dir: object
    other_dir: object
    endpoint: str  # tcp/...; secure_bus turns it into tls/...
    tls: str

    @contextmanager
    def client(self, identity, keys_dir=None):
        s = open_session(
            secure_bus(BusConfig(connect=(self.endpoint,)), keys_dir or self.keys_dir, identity)
        )
        try:
            yield s
        finally:
            s.close()


@pytest.fixture(scope="module")
def sec(tmp_path_factory):
    base = tmp_path_factory.mktemp("sec")
    init_keys(base / "keys", AGENTS)
    init_keys(base / "other", ["cf1"])  # a second CA with its own cf1
    ep = free_endpoint()
    router = open_session(secure_bus(router_config(ep), base / "keys", "router", AGENTS))
    try:
        yield Secure(base / "keys", base / "other", ep, tls_endpoint(ep))
    finally:
        router.close()


class Inbox:
    """Samples received by a callback, with a wait."""

    def __init__(self):
        self.items = []
        self.cond = threading.Condition()

    def __call__(self, sample):
        with self.cond:
            self.items.append((str(sample.key_expr), sample.payload.to_bytes()))
            self.cond.notify_all()

    def wait_for(self, item, timeout=3.0):
        with self.cond:
            assert self.cond.wait_for(lambda: item in self.items, timeout), (item, self.items)


def settle():
    time.sleep(GRACE_S)


# --- who can connect ----------------------------------------------------------------------------


def expect_refused(bus):
    t0 = time.monotonic()
    with pytest.raises(BusConfigError, match="Unable to connect"):
        open_session(bus).close()
    assert time.monotonic() - t0 < 5


def test_every_identity_of_the_key_set_connects(sec):
    with ExitStack() as stack:
        for ident in ["coordinator", "world", "deploy", *AGENTS]:
            stack.enter_context(sec.client(ident))


def test_plain_tcp_cannot_connect_to_the_tls_port(sec):
    expect_refused(BusConfig(connect=(sec.tls.replace("tls/", "tcp/"),)))


def test_a_client_without_a_certificate_cannot_connect(sec):
    ca = json.dumps(str(sec.keys_dir / "ca.pem"))
    expect_refused(
        BusConfig(connect=(sec.tls,), extra=(("transport/link/tls/root_ca_certificate", ca),))
    )


def test_a_certificate_of_another_ca_cannot_connect(sec):
    # cf1 of the other CA, trusting our CA for the router: the router refuses the client
    ours = json.dumps(str(sec.keys_dir / "ca.pem"))
    extra = (
        *secure_client_extra(sec.other_dir, "cf1"),
        ("transport/link/tls/root_ca_certificate", ours),
    )
    expect_refused(BusConfig(connect=(sec.tls,), extra=extra))
    # and all of the other key set: the client refuses the router too
    expect_refused(secure_bus(BusConfig(connect=(sec.endpoint,)), sec.other_dir, "cf1"))


def test_the_router_certificate_is_no_client_certificate(sec):
    _, cert, key = key_files(sec.keys_dir, "router")
    extra = (
        *secure_client_extra(sec.keys_dir, "cf1"),
        ("transport/link/tls/connect_certificate", json.dumps(str(cert))),
        ("transport/link/tls/connect_private_key", json.dumps(str(key))),
    )
    expect_refused(BusConfig(connect=(sec.tls,), extra=extra))


def test_a_client_certificate_cannot_pose_as_the_router(sec):
    # a stolen agent key serving a fake router: its certificate has no server usage (nor SAN)
    ep = free_endpoint()
    fake = BusConfig(
        mode="router",
        connect=(),
        listen=(tls_endpoint(ep),),
        extra=secure_router_extra(sec.keys_dir, "cf2", AGENTS),
    )
    with open_session(fake):
        expect_refused(secure_bus(BusConfig(connect=(ep,)), sec.keys_dir, "cf1"))
        expect_refused(secure_bus(BusConfig(connect=(ep,)), sec.keys_dir, "cf1", verify_name=False))


# --- what each identity may do ------------------------------------------------------------------


def test_subscriptions_work_for_all(sec):
    names = ["coordinator", "world", "deploy", *AGENTS]
    with ExitStack() as stack:
        s = {n: stack.enter_context(sec.client(n)) for n in names}
        inbox = {n: Inbox() for n in names}
        for n in names:
            s[n].declare_subscriber(f"{keys.PREFIX}/**", inbox[n])
        settle()
        sent = [
            ("world", keys.WORLD_STATE),
            ("deploy", keys.DEPLOY_STATUS),
            ("cf1", keys.plan("cf1")),
            ("cf1", keys.status("cf1")),
            ("cf2", keys.plan("cf2")),
            ("cf2", keys.status("cf2")),
        ]
        # declared publishers, as the processes use: they send only while the router has told
        # them of a matching subscriber (declare_subscriber egress), unlike session.put
        pubs = [s[who].declare_publisher(key) for who, key in sent]
        settle()
        for pub, (who, _) in zip(pubs, sent, strict=True):
            pub.put(who.encode())
        s["cf1"].put(keys.plan("cf1"), b"session.put")
        inbox["world"].wait_for((keys.plan("cf1"), b"session.put"))
        for n in names:
            for who, key in sent:
                inbox[n].wait_for((key, who.encode()))


def test_an_agent_cannot_put_on_another_agents_plan(sec):
    with sec.client("world") as world, sec.client("coordinator") as coord:
        with sec.client("cf1") as cf1, sec.client("cf2") as cf2:
            seen_w, seen_c = Inbox(), Inbox()
            world.declare_subscriber(keys.ALL_PLANS, seen_w)
            coord.declare_subscriber(f"{keys.PREFIX}/**", seen_c)
            settle()
            assert cf2.put(keys.plan("cf1"), b"spoof") is None  # no error for the sender
            cf2.put(keys.status("cf1"), b"spoof")
            spoofer = cf2.declare_publisher(keys.plan("cf1"))  # declared without error
            settle()
            spoofer.put(b"spoof")
            cf1.put(keys.plan("cf1"), b"real")
            seen_w.wait_for((keys.plan("cf1"), b"real"))
            seen_c.wait_for((keys.plan("cf1"), b"real"))
            settle()
            assert (keys.plan("cf1"), b"spoof") not in seen_w.items
            assert [i for i in seen_c.items if i[1] == b"spoof"] == []


def test_only_the_world_publishes_the_world_state(sec):
    with sec.client("coordinator") as coord, sec.client("world") as world:
        with sec.client("cf2") as cf2, sec.client("deploy") as deploy:
            seen = Inbox()
            coord.declare_subscriber(f"{keys.PREFIX}/**", seen)
            settle()
            cf2.put(keys.WORLD_STATE, b"spoof")
            cf2.put(keys.DEPLOY_STATUS, b"spoof")
            deploy.put(keys.WORLD_STATE, b"spoof")
            world.put(keys.DEPLOY_STATUS, b"spoof")
            world.put(keys.WORLD_STATE, b"real")
            deploy.put(keys.DEPLOY_STATUS, b"real")
            seen.wait_for((keys.WORLD_STATE, b"real"))
            seen.wait_for((keys.DEPLOY_STATUS, b"real"))
            settle()
            assert [i for i in seen.items if i[1] == b"spoof"] == []


def serve(session, key, answer, calls):
    def on_query(query):
        calls.append(answer)
        with query:
            query.reply(key, answer)

    return session.declare_queryable(key, on_query)


def answers(session, key, timeout=2.0):
    import zenoh

    return sorted(
        r.ok.payload.to_bytes()
        for r in session.get(key, timeout=timeout, target=zenoh.QueryTarget.ALL)
        if r.ok is not None
    )


def test_only_the_coordinator_commands_an_agent(sec):
    with sec.client("coordinator") as coord, sec.client("world") as world:
        with sec.client("cf1") as cf1, sec.client("cf2") as cf2, sec.client("deploy") as deploy:
            calls = []
            serve(cf1, keys.agent_cmd("cf1"), b"cf1-ack", calls)
            serve(cf2, keys.agent_cmd("cf2"), b"cf2-ack", calls)
            settle()
            t0 = time.monotonic()
            assert answers(cf2, keys.agent_cmd("cf1")) == []
            assert time.monotonic() - t0 < 1.0  # a denied query ends at once, like "nobody"
            assert answers(world, keys.agent_cmd("cf1")) == []
            assert answers(deploy, keys.ALL_AGENT_CMDS) == []
            assert answers(cf1, keys.agent_cmd("cf2")) == []
            assert calls == []
            assert answers(coord, keys.agent_cmd("cf1")) == [b"cf1-ack"]
            assert answers(coord, keys.ALL_AGENT_CMDS) == [b"cf1-ack", b"cf2-ack"]
            # a declared querier also learns of the queryables (declare_queryable egress)
            querier = coord.declare_querier(keys.agent_cmd("cf2"))
            settle()
            assert [r.ok.payload.to_bytes() for r in querier.get() if r.ok is not None] == [
                b"cf2-ack"
            ]
            querier.undeclare()


def test_an_agent_cannot_answer_another_agents_commands(sec):
    with sec.client("coordinator") as coord, sec.client("cf1") as cf1, sec.client("cf2") as cf2:
        calls = []
        serve(cf1, keys.agent_cmd("cf1"), b"cf1-ack", calls)
        serve(cf2, keys.agent_cmd("cf1"), b"impostor", calls)  # declared without error
        settle()
        assert answers(coord, keys.agent_cmd("cf1")) == [b"cf1-ack"]
        assert answers(coord, keys.ALL_AGENT_CMDS) == [b"cf1-ack"]


def test_the_world_and_the_bridge_serve_their_commands_to_the_coordinator(sec):
    with sec.client("coordinator") as coord, sec.client("world") as world:
        with sec.client("deploy") as deploy, sec.client("cf1") as cf1:
            calls = []
            serve(world, keys.WORLD_CMD, b"world-ack", calls)
            serve(deploy, keys.DEPLOY_CMD, b"deploy-ack", calls)
            serve(cf1, keys.DEPLOY_CMD, b"impostor", calls)
            settle()
            assert answers(cf1, keys.WORLD_CMD) == []
            assert answers(world, keys.DEPLOY_CMD) == []
            assert answers(coord, keys.WORLD_CMD) == [b"world-ack"]
            assert answers(coord, keys.DEPLOY_CMD) == [b"deploy-ack"]


def test_the_world_map_is_served_to_agents(sec):
    with sec.client("world") as world, sec.client("cf1") as cf1, sec.client("cf2") as cf2:
        with sec.client("deploy") as deploy, sec.client("coordinator") as coord:
            calls = []
            serve(world, keys.WORLD_MAP, b"MAP", calls)
            serve(cf2, keys.WORLD_MAP, b"fake map", calls)  # only the world may serve it
            settle()
            for s in (cf1, cf2, deploy, coord):
                assert answers(s, keys.WORLD_MAP) == [b"MAP"]
            # the ACL key must include the queried key: a wildcard is denied, query it exactly
            assert answers(cf1, f"{keys.PREFIX}/world/*") == []


def alive_set(inbox):
    import zenoh

    out = set()
    for key, kind in inbox.items:
        if kind == zenoh.SampleKind.PUT:
            out.add(key)
        else:
            out.discard(key)
    return out


class AliveInbox(Inbox):
    def __call__(self, sample):
        with self.cond:
            self.items.append((str(sample.key_expr), sample.kind))
            self.cond.notify_all()


def test_a_token_on_another_agents_alive_key_is_not_seen(sec):
    import zenoh

    with sec.client("coordinator") as coord, sec.client("world") as world:
        with sec.client("cf2") as cf2, sec.client("deploy") as deploy:
            seen = AliveInbox()
            coord.liveliness().declare_subscriber(f"{keys.PREFIX}/**", seen)
            settle()
            tokens = [  # a token lives while referenced
                cf2.liveliness().declare_token(keys.alive("cf1")),  # declared without error
                cf2.liveliness().declare_token(keys.DEPLOY_ALIVE),
                world.liveliness().declare_token(keys.alive("cf2")),
                cf2.liveliness().declare_token(keys.alive("cf2")),
                deploy.liveliness().declare_token(keys.DEPLOY_ALIVE),
            ]
            seen.wait_for((keys.alive("cf2"), zenoh.SampleKind.PUT))
            seen.wait_for((keys.DEPLOY_ALIVE, zenoh.SampleKind.PUT))
            settle()
            assert alive_set(seen) == {keys.alive("cf2"), keys.DEPLOY_ALIVE}
            assert [k for k, _ in seen.items].count(keys.DEPLOY_ALIVE) == 1
            # a liveliness query from a session without a liveliness subscriber of its own
            with sec.client("cf1") as cf1:
                got = {
                    str(r.ok.key_expr)
                    for r in cf1.liveliness().get(f"{keys.PREFIX}/**")
                    if r.ok is not None
                }
            assert got == {keys.alive("cf2"), keys.DEPLOY_ALIVE}
            for t in tokens:
                t.undeclare()


def test_an_agent_added_after_the_router_opened_can_do_nothing(sec, tmp_path):
    # cf3 has a valid certificate of the CA, but the running router's ACL does not list it
    import shutil

    keys_copy = tmp_path / "keys"
    shutil.copytree(sec.keys_dir, keys_copy)
    add_agents(keys_copy, ["cf3"])
    with sec.client("coordinator") as coord, sec.client("world") as world:
        with sec.client("cf3", keys_dir=keys_copy) as cf3, sec.client("cf1") as cf1:
            seen, seen3 = Inbox(), Inbox()
            coord.declare_subscriber(f"{keys.PREFIX}/**", seen)
            cf3.declare_subscriber(f"{keys.PREFIX}/**", seen3)
            serve(world, keys.WORLD_MAP, b"MAP", [])
            settle()
            cf3.put(keys.plan("cf3"), b"cf3")
            cf1.put(keys.plan("cf1"), b"cf1")
            seen.wait_for((keys.plan("cf1"), b"cf1"))
            assert answers(cf3, keys.WORLD_MAP) == []
            settle()
            assert (keys.plan("cf3"), b"cf3") not in seen.items
            assert (keys.plan("cf1"), b"cf1") not in seen3.items


# --- the builders -------------------------------------------------------------------------------


def test_the_acl_for_two_agents():
    acl = acl_rules(["cf1", "cf2"])
    assert acl["enabled"] is True and acl["default_permission"] == "deny"
    rules = {r["id"]: r for r in acl["rules"]}
    subjects = {s["id"]: s for s in acl["subjects"]}
    assert len(rules) == len(acl["rules"]) and len(subjects) == len(acl["subjects"])
    for p in acl["policies"]:
        assert set(p["rules"]) <= set(rules) and set(p["subjects"]) <= set(subjects)
    assert rules["agent.cf2.publish"]["key_exprs"] == [
        "ibr/agent/cf2/plan/**",
        "ibr/agent/cf2/status",
    ]
    assert rules["agent.cf1.serve"] == {
        "id": "agent.cf1.serve",
        "messages": ["declare_queryable", "reply"],
        "flows": ["ingress"],
        "permission": "allow",
        "key_exprs": ["ibr/agent/cf1/cmd"],
    }
    assert rules["coordinator.command"]["key_exprs"] == [
        "ibr/world/cmd",
        "ibr/deploy/cmd",
        "ibr/agent/*/cmd",
    ]
    assert subjects["role.everyone"]["cert_common_names"] == [
        "coordinator",
        "world",
        "deploy",
        "cf1",
        "cf2",
    ]
    # every subject is by CN only (mixing subject shapes lets an allow override a deny)
    assert all(set(s) == {"id", "cert_common_names"} for s in acl["subjects"])
    assert not any("router" in s["cert_common_names"] for s in acl["subjects"])
    json.dumps(acl)


@pytest.mark.parametrize(
    ("agents", "message"),
    [
        (["cf1", "world"], "reserved"),
        (["cf1", "Router"], "reserved"),
        (["cf1", "cf1"], "listed twice"),
        (["cf1", "bad/id"], "invalid"),
        ("cf1", "got the string"),
    ],
)
def test_the_acl_refuses_bad_agent_lists(agents, message):
    with pytest.raises(BusConfigError, match=message):
        acl_rules(agents)


@pytest.mark.parametrize(
    ("endpoint", "out"),
    [
        ("tcp/127.0.0.1:7447", "tls/127.0.0.1:7447"),
        ("tls/127.0.0.1:7447", "tls/127.0.0.1:7447"),
        ("tcp/0.0.0.0:7447", "tls/0.0.0.0:7447"),
        ("tcp/router.lab:7447", "tls/router.lab:7447"),
        ("tcp/[::1]:7447", "tls/[::1]:7447"),
    ],
)
def test_tls_endpoint(endpoint, out):
    assert tls_endpoint(endpoint) == out


@pytest.mark.parametrize(
    ("endpoint", "message"),
    [
        ("udp/127.0.0.1:7447", "protocol 'udp' cannot be secured"),
        ("quic/127.0.0.1:7447", "protocol 'quic'"),
        ("tcp/127.0.0.1", "must look like"),
        ("127.0.0.1:7447", "must look like"),
        ("tcp/127.0.0.1:0", "port 0 is not in 1-65535"),
        ("tcp/127.0.0.1:70000", "port 70000"),
        ("tls/127.0.0.1:7447#root_ca_certificate_file=/x", "inline"),
        ("tcp/127.0.0.1:7447?iface=lo", "inline"),
        (7447, "must be a string"),
    ],
)
def test_tls_endpoint_refuses(endpoint, message):
    with pytest.raises(BusConfigError, match=message):
        tls_endpoint(endpoint)


def test_the_client_extra_names_the_key_set_files(sec):
    extra = dict(secure_client_extra(sec.keys_dir, "cf1"))
    d = sec.keys_dir.resolve()
    assert extra == {
        "transport/link/tls/root_ca_certificate": json.dumps(str(d / "ca.pem")),
        "transport/link/tls/connect_certificate": json.dumps(str(d / "cf1.pem")),
        "transport/link/tls/connect_private_key": json.dumps(str(d / "cf1.key")),
        "transport/link/tls/enable_mtls": "true",
        "transport/link/tls/verify_name_on_connect": "true",
    }
    router = dict(secure_router_extra(sec.keys_dir, "router", AGENTS))
    assert router["transport/link/tls/listen_certificate"] == json.dumps(str(d / "router.pem"))
    assert router["transport/link/tls/enable_mtls"] == "true"
    assert json.loads(router["access_control"]) == acl_rules(AGENTS)


def test_secure_bus_converts_endpoints_and_refuses_what_it_cannot_secure(sec):
    b = secure_bus(
        BusConfig(connect=("tcp/10.0.0.1:7447",), extra=(("a", "1"),)), sec.keys_dir, "cf1"
    )
    assert b.connect == ("tls/10.0.0.1:7447",) and b.extra[0] == ("a", "1") and len(b.extra) == 6
    r = secure_bus(router_config("tcp/0.0.0.0:7447"), sec.keys_dir, "router", AGENTS)
    assert r.listen == ("tls/0.0.0.0:7447",)
    cases = [
        (BusConfig(mode="peer"), "cf1", None, "peers would exchange data past"),
        (router_config(), "router", None, "needs agent_ids"),
        (
            BusConfig(mode="router", connect=("tcp/h:1",), listen=("tcp/h:2",)),
            "router",
            AGENTS,
            "does not connect",
        ),
        (BusConfig(connect=("tcp/h:1",), listen=("tcp/h:2",)), "cf1", None, "does not listen"),
        (BusConfig(connect=()), "cf1", None, "needs a connect endpoint"),
    ]
    for bus, ident, agents, message in cases:
        with pytest.raises(BusConfigError, match=message):
            secure_bus(bus, sec.keys_dir, ident, agents)


def test_key_files_are_checked_before_zenoh_sees_them(sec, tmp_path):
    import shutil

    d = tmp_path / "keys"
    shutil.copytree(sec.keys_dir, d)
    with pytest.raises(BusConfigError, match=r"cf9\.pem: missing \(identity 'cf9'\)"):
        key_files(d, "cf9")
    with pytest.raises(BusConfigError, match="no such directory"):
        key_files(tmp_path / "nowhere", "cf1")
    with pytest.raises(BusConfigError, match="not a key-set identity"):
        key_files(d, "ca")
    with pytest.raises(BusConfigError, match="invalid"):
        key_files(d, "../cf1")
    os.chmod(d / "cf1.key", 0o644)
    with pytest.raises(BusConfigError, match=r"cf1\.key: permissions 0644 are too open"):
        secure_client_extra(d, "cf1")
    (d / "ca.pem").unlink()
    with pytest.raises(BusConfigError, match=r"ca\.pem: missing"):
        secure_router_extra(d, "router", AGENTS)


def test_a_config_that_zenoh_refuses_is_reported(sec):
    # the extra is applied with insert_json5: a user's bad value arrives as BusConfigError
    bus = secure_bus(BusConfig(connect=(sec.endpoint,)), sec.keys_dir, "cf1")
    bad = BusConfig(
        connect=bus.connect, extra=(*bus.extra, ("transport/link/tls/enable_mtls", '"yes"'))
    )
    with pytest.raises(BusConfigError):
        open_session(bad).close()
