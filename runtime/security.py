"""Mutual TLS and access control for the bus: the Zenoh config entries, as ``BusConfig.extra``.

Pure builders: no Zenoh import, no network; the only I/O is a ``stat`` of the key files so that a
missing or world-readable key is reported by name instead of as Zenoh's "Unable to connect". The
files are those of a key set made by `coordinator.certificates` (``DIR/ca.pem``,
``DIR/NAME.pem``, ``DIR/NAME.key``; the router's identity is ``router``);
`coordinator.certificates.load_identity` checks them in depth (signature, expiry, key match).

    bus = secure_bus(BusConfig(connect=("tcp/10.0.0.1:7447",)), keys_dir, "cf1")
    bus = secure_bus(router_config("tcp/0.0.0.0:7447"), keys_dir, "router", agent_ids=ids)

* Every link is ``tls/``: `tls_endpoint` turns ``tcp/H:P`` into ``tls/H:P``. Clients present
  their certificate (``enable_mtls`` on both sides; without it on the client, the router answers
  CertificateRequired) and check the router's against ``ca.pem`` and the dialled name (the router
  certificate's SAN must hold the host or address clients dial).
* The router admits only certificates of the CA, and its ACL (`acl_rules`) decides, by the
  client certificate's CN, what each identity may do. Default deny.
* Publishers need to hear of subscribers: the ACL lets every client receive the declarations
  of subscribers and queryables, or declared publishers and queriers would send nothing.
* Denials are silent: a denied put returns normally and reaches nobody; a denied query returns
  at once with zero replies, as if nobody served the key; a denied token or queryable is
  declared without error and nobody sees it. Non-coordinators must query the exact key
  ``ibr/world/map``: an ACL key must *include* the queried key, so ``ibr/world/*`` is denied.
* The router's own in-process session is not checked on ingress: whatever runs in the router's
  process (`coordinator launch`, `coordinator bus`) is fully trusted.
* Only ``client`` and ``router`` modes: peers would talk to each other past the router's ACL.

**A user's ``--config FILE``.** `runtime.session.zenoh_config` loads the file first, then
applies the flags and ``extra`` with ``insert_json5``, so these win over the file:

* ``mode``, ``connect/endpoints``, ``listen/endpoints`` (from the flags, always; today silently),
  ``scouting/multicast/enabled``, ``transport/shared_memory/enabled``, ``transport/link/tx/lease``;
* from the client extra: ``transport/link/tls/{root_ca_certificate, connect_certificate,
  connect_private_key, enable_mtls, verify_name_on_connect}``;
* from the router extra: ``transport/link/tls/{root_ca_certificate, listen_certificate,
  listen_private_key, enable_mtls}`` and the whole ``access_control`` section.

Everything else in the file stays (e.g. ``transport/auth/usrpwd``, other TLS fields). A file
that sets a ``*_base64`` twin of a path set here makes `zenoh.open` fail ("Only one between ...");
endpoints with inline ``#...`` TLS settings are refused by `tls_endpoint`.
"""

from __future__ import annotations

import json
import re
import stat
from collections.abc import Iterable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from bus_schemas import keys
from bus_schemas.ids import InvalidAgentIdError, validate_agent_id
from runtime.busconfig import BusConfig, BusConfigError

ROUTER = "router"
COORDINATOR = "coordinator"
WORLD = "world"
DEPLOY = "deploy"
SERVICES = (COORDINATOR, WORLD, DEPLOY)
RESERVED = frozenset({"ca", ROUTER, *SERVICES})
"""Names an agent id may not take (case-insensitive), as in `coordinator.certificates`."""

TLS = "transport/link/tls"
_ENDPOINT = re.compile(
    r"^(?P<proto>[a-z0-9-]+)/(?P<host>\[[0-9A-Fa-f:.]+\]|[^:/?#\[\]]+):(?P<port>\d+)$"
)

ExtraPairs = tuple[tuple[str, str], ...]


# --- the ACL ------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Grant:
    """One ACL rule: ``policy`` (``everyone``, a service, or ``agent.<id>``) may send
    (``ingress``) or receive (``egress``) ``messages`` on ``key_exprs``; its id is
    ``<policy>.<name>``."""

    policy: str
    name: str
    messages: tuple[str, ...]
    flow: str
    key_exprs: tuple[str, ...]

    def rule(self) -> dict[str, Any]:
        return {
            "id": f"{self.policy}.{self.name}",
            "messages": list(self.messages),
            "flows": [self.flow],
            "permission": "allow",
            "key_exprs": list(self.key_exprs),
        }


EVERYONE = "everyone"
_PUBLISH = ("put", "delete")
_TOKEN = ("liveliness_token",)
_SERVE = ("declare_queryable", "reply")
_ALL_KEYS = (f"{keys.PREFIX}/**",)

# What everyone and each service may do (`acl_rules` says why), policy by policy, in order.
SERVICE_GRANTS = (
    Grant(
        EVERYONE,
        "read",
        ("declare_subscriber", "declare_liveliness_subscriber", "liveliness_query"),
        "ingress",
        _ALL_KEYS,
    ),
    Grant(
        EVERYONE,
        "receive",
        (
            "put",
            "delete",
            "liveliness_token",
            "query",
            "reply",
            "declare_subscriber",
            "declare_queryable",
        ),
        "egress",
        _ALL_KEYS,
    ),
    Grant(EVERYONE, "query_map", ("query",), "ingress", (keys.WORLD_MAP,)),
    Grant(
        COORDINATOR,
        "command",
        ("query",),
        "ingress",
        (keys.WORLD_CMD, keys.DEPLOY_CMD, keys.ALL_AGENT_CMDS),
    ),
    Grant(COORDINATOR, "log", ("put",), "ingress", (keys.COMMAND_LOG,)),
    Grant(WORLD, "publish", _PUBLISH, "ingress", (keys.WORLD_STATE,)),
    Grant(WORLD, "serve", _SERVE, "ingress", (keys.WORLD_MAP, keys.WORLD_CMD)),
    Grant(DEPLOY, "publish", _PUBLISH, "ingress", (keys.DEPLOY_STATUS,)),
    Grant(DEPLOY, "alive", _TOKEN, "ingress", (keys.DEPLOY_ALIVE,)),
    Grant(DEPLOY, "serve", _SERVE, "ingress", (keys.DEPLOY_CMD,)),
)


def agent_grants(a: str) -> tuple[Grant, ...]:
    """What agent ``a`` may do: publish its plans and status, hold its token, serve its
    commands."""
    policy = f"agent.{a}"
    return (
        Grant(policy, "publish", _PUBLISH, "ingress", (keys.plans_of(a), keys.status(a))),
        Grant(policy, "alive", _TOKEN, "ingress", (keys.alive(a),)),
        Grant(policy, "serve", _SERVE, "ingress", (keys.agent_cmd(a),)),
    )


def _policies(grants: Iterable[Grant], subject_of: dict[str, str]) -> list[dict[str, Any]]:
    """One policy per ``policy`` of ``grants`` (in their order), with its rules."""
    rules: dict[str, list[str]] = {}
    for g in grants:
        rules.setdefault(g.policy, []).append(f"{g.policy}.{g.name}")
    return [
        {"id": policy, "rules": ids, "subjects": [subject_of[policy]]}
        for policy, ids in rules.items()
    ]


def acl_rules(agent_ids: Iterable[str]) -> dict[str, Any]:
    """The router's ``access_control`` section: default deny, subjects by certificate CN.

    * everyone (coordinator, world, deploy, the agents): declare subscribers and liveliness
      subscribers and send liveliness queries on ``ibr/**``; query ``ibr/world/map``; receive
      (egress) puts, deletes, tokens, queries, replies, and the declarations of subscribers and
      queryables on ``ibr/**``;
    * ``coordinator``: query ``ibr/world/cmd``, ``ibr/deploy/cmd`` and ``ibr/agent/*/cmd``;
      put ``ibr/coordinator/cmd`` (each command sent, for recordings);
    * ``world``: put ``ibr/world/state``; serve (queryable and reply) ``ibr/world/map`` and
      ``ibr/world/cmd``;
    * ``deploy``: put ``ibr/deploy/status``; token ``ibr/deploy/alive``; serve ``ibr/deploy/cmd``;
    * each agent ``<id>``: put ``ibr/agent/<id>/plan`` and ``.../status``; token
      ``ibr/agent/<id>/alive``; serve ``ibr/agent/<id>/cmd``.

    A query needs four permissions (query ingress for the querier, query egress for the
    queryable's owner, reply ingress for the replier, reply egress for the querier); egress is
    granted broadly on ``ibr/**`` because queries only reach queryables whose declaration passed
    ingress, and a narrow egress would break the coordinator's wildcard queries. The per-owner
    reply rule is what stops an agent answering another agent's commands.

    The egress of ``declare_subscriber`` and ``declare_queryable`` is required: a declared
    `Publisher` (and a `Querier`) sends only once the router has told its session of a
    matching subscriber (queryable); without those two the processes' publishers, which is
    how the world, the agents and the bridge publish, stay silent while ``session.put`` works.
    It lets each client learn which keys others subscribe to; everyone may subscribe to
    everything anyway. ``router`` is in no subject: a client with the router's certificate
    may do nothing.

    Raises:
        BusConfigError: an agent id is invalid, reserved, or listed twice.
    """
    ids = _agent_list(agent_ids)
    everyone = [*SERVICES, *ids]
    grants = [*SERVICE_GRANTS, *(g for a in ids for g in agent_grants(a))]
    subject_of = {
        EVERYONE: "role.everyone",
        **{name: f"id.{name}" for name in SERVICES},
        **{f"agent.{a}": f"id.{a}" for a in ids},
    }
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": [g.rule() for g in grants],
        "subjects": [
            {"id": "role.everyone", "cert_common_names": everyone},
            *({"id": f"id.{name}", "cert_common_names": [name]} for name in everyone),
        ],
        "policies": _policies(grants, subject_of),
    }


def _agent_list(agent_ids: Iterable[str]) -> list[str]:
    if isinstance(agent_ids, str):
        raise BusConfigError(f"agent_ids must be a list of ids, got the string {agent_ids!r}")
    out: list[str] = []
    seen: dict[str, str] = {}
    for a in agent_ids:
        try:
            validate_agent_id(a)
        except InvalidAgentIdError as e:
            raise BusConfigError(f"ACL: {e}") from None
        low = a.lower()
        if low in RESERVED:
            raise BusConfigError(
                f"ACL: agent id {a!r} is reserved ({', '.join(sorted(RESERVED))}): it would get "
                "that identity's rights"
            )
        if low in seen:
            raise BusConfigError(f"ACL: agent id {a!r} listed twice (or as {seen[low]!r})")
        seen[low] = a
        out.append(a)
    return out


# --- TLS ----------------------------------------------------------------------------------------


def tls_endpoint(endpoint: str) -> str:
    """``tcp/HOST:PORT`` -> ``tls/HOST:PORT``; a ``tls/HOST:PORT`` endpoint is returned as is.

    Raises:
        BusConfigError: another protocol, inline ``?``/``#`` settings, or a bad host or port.
    """
    if not isinstance(endpoint, str):
        raise BusConfigError(f"endpoint must be a string like tcp/127.0.0.1:7447, got {endpoint!r}")
    if "#" in endpoint or "?" in endpoint:
        raise BusConfigError(
            f"endpoint {endpoint!r}: inline '?'/'#' settings are not supported on a secure bus "
            "(the TLS settings come from the key set)"
        )
    m = _ENDPOINT.match(endpoint.strip())
    if m is None:
        raise BusConfigError(f"endpoint {endpoint!r} must look like tcp/HOST:PORT or tls/HOST:PORT")
    proto, host, port = m["proto"], m["host"], int(m["port"])
    if proto not in ("tcp", "tls"):
        raise BusConfigError(
            f"endpoint {endpoint!r}: protocol {proto!r} cannot be secured here; use tcp/ or tls/"
        )
    if not 1 <= port <= 65535:
        raise BusConfigError(f"endpoint {endpoint!r}: port {port} is not in 1-65535")
    return f"tls/{host}:{port}"


def key_files(keys_dir: Path | str, identity: str) -> tuple[Path, Path, Path]:
    """``(ca.pem, IDENTITY.pem, IDENTITY.key)`` in ``keys_dir``, after a ``stat`` check: present,
    and the key readable by its owner only.

    Raises:
        BusConfigError: naming the file and what is wrong.
    """
    root = Path(keys_dir)
    if not isinstance(identity, str) or identity.lower() == "ca":
        raise BusConfigError(f"identity {identity!r} is not a key-set identity")
    if identity not in RESERVED:
        try:
            validate_agent_id(identity)
        except InvalidAgentIdError as e:
            raise BusConfigError(f"identity: {e}") from None
    if not root.is_dir():
        raise BusConfigError(f"keys: {root}: no such directory")
    files = (root / "ca.pem", root / f"{identity}.pem", root / f"{identity}.key")
    for p in files:
        if not p.is_file():
            raise BusConfigError(f"keys: {p}: missing (identity {identity!r})")
    mode = stat.S_IMODE(files[2].stat().st_mode)
    if mode & 0o077:
        raise BusConfigError(
            f"keys: {files[2]}: permissions {mode:04o} are too open: group/others can access this "
            f"private key (run: chmod 600 {files[2]})"
        )
    return tuple(p.resolve() for p in files)  # type: ignore[return-value]


def secure_client_extra(
    keys_dir: Path | str, identity: str, *, verify_name: bool = True
) -> ExtraPairs:
    """``BusConfig.extra`` for a client with ``identity``'s certificate (mutual TLS).

    ``verify_name=False`` skips the check of the router certificate's name (the CA chain is still
    checked); prefer adding the router's host to its certificate (`coordinator.certificates`).
    """
    ca, cert, key = key_files(keys_dir, identity)
    return (
        (f"{TLS}/root_ca_certificate", json.dumps(str(ca))),
        (f"{TLS}/connect_certificate", json.dumps(str(cert))),
        (f"{TLS}/connect_private_key", json.dumps(str(key))),
        (f"{TLS}/enable_mtls", "true"),
        (f"{TLS}/verify_name_on_connect", json.dumps(bool(verify_name))),
    )


def secure_router_extra(
    keys_dir: Path | str, identity: str, agent_ids: Iterable[str]
) -> ExtraPairs:
    """``BusConfig.extra`` for the router: TLS with ``identity``'s certificate (``router``), client
    certificates required and checked against ``ca.pem``, and `acl_rules` for ``agent_ids``."""
    acl = acl_rules(agent_ids)
    ca, cert, key = key_files(keys_dir, identity)
    return (
        (f"{TLS}/root_ca_certificate", json.dumps(str(ca))),
        (f"{TLS}/listen_certificate", json.dumps(str(cert))),
        (f"{TLS}/listen_private_key", json.dumps(str(key))),
        (f"{TLS}/enable_mtls", "true"),
        ("access_control", json.dumps(acl)),
    )


def secure_bus(
    bus: BusConfig,
    keys_dir: Path | str,
    identity: str,
    agent_ids: Iterable[str] | None = None,
    *,
    verify_name: bool = True,
) -> BusConfig:
    """``bus`` with ``tls/`` endpoints and the extra of `secure_router_extra` (mode ``router``,
    ``agent_ids`` required) or `secure_client_extra` (mode ``client``), after ``bus.extra``.

    Raises:
        BusConfigError: peer mode, a router that connects or a client that listens, no agent
            list for a router, or any error of the builders.
    """
    if bus.mode == "router":
        if agent_ids is None:
            raise BusConfigError("a secure router needs agent_ids for its ACL")
        if bus.connect:
            raise BusConfigError(
                f"a secure router does not connect to other routers (connect {list(bus.connect)})"
            )
        if not bus.listen:
            raise BusConfigError("a secure router needs a listen endpoint")
        extra = secure_router_extra(keys_dir, identity, agent_ids)
        return replace(
            bus, listen=tuple(tls_endpoint(e) for e in bus.listen), extra=(*bus.extra, *extra)
        )
    if bus.mode == "client":
        if bus.listen:
            raise BusConfigError(f"a secure client does not listen (listen {list(bus.listen)})")
        if not bus.connect:
            raise BusConfigError("a secure client needs a connect endpoint")
        extra = secure_client_extra(keys_dir, identity, verify_name=verify_name)
        return replace(
            bus, connect=tuple(tls_endpoint(e) for e in bus.connect), extra=(*bus.extra, *extra)
        )
    raise BusConfigError(
        f"mode {bus.mode!r} cannot be secured: peers would exchange data past the router's ACL; "
        "use client (or router)"
    )
