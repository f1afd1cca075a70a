"""The Zenoh configuration a secure node generates from its PKI folder (pure data: a dict that
is Zenoh's JSON5 configuration; :func:`teleseg.net.zenoh_transport.make_config` opens it).

Links are ``tls/host:port`` only (the router lists ``tls`` as its one protocol, so a plain
``tcp`` client cannot open a session). Two ways to authenticate a client (``auth``):

* ``mtls`` (default): mutual TLS. The router checks each client's certificate against
  ``ca.crt`` (``enable_mtls``); the client needs ``enable_mtls`` as well as its certificate
  and key. The link's identity is the certificate's common name (CN);
* ``password``: TLS that authenticates the router only, and Zenoh's user/password
  authentication on top (the router's dictionary ``users.txt``, each node's
  ``<name>.password``); the identity is the user name. For deployments whose clients have
  no certificates.

Access control on the router (:func:`acl`): default deny; each name in ``policy.json`` gets
exactly what its role needs, on its sessions, and nothing else (flows are the router's:
*ingress* is what the client sends, *egress* what it may receive):

==========  ================================================================================
role        may
==========  ================================================================================
remote      put on ``teleseg/<s>/cmd``; serve ``teleseg/<s>/clock``; hear state, ack, report;
            its liveliness token ``teleseg/<s>/alive/remote``; fetch the bank; the console's
            ``teleseg/<s>/bank/use`` and teaching requests ``teleseg/teach/request``
edge        put on ``teleseg/<s>/state``, ``ack``, ``report``, ``bank/edge``; hear cmd;
            query the clock; its liveliness token ``teleseg/<s>/alive/edge``; fetch the bank
cloud       serve ``teleseg/bank/**`` and its token ``teleseg/alive/cloud/*``, answer teaching
            requests (when the Cloud is a client of a separate router; the Cloud that embeds
            the router is the router)
==========  ================================================================================

A client that matches no policy gets the default, deny: it may connect (its certificate is
valid) but everything it sends is dropped, silently (Zenoh logs it at ``info`` on the router:
"did not match any configured ACL subject").
"""

from __future__ import annotations

from .pki import PKI

__all__ = ["AUTH_MODES", "acl", "client_config", "router_config"]

AUTH_MODES = ("mtls", "password")
ROOT = "teleseg"


def _base(mode: str, lease_ms: int | None) -> dict:
    c = {"mode": mode, "scouting": {"multicast": {"enabled": False},
                                     "gossip": {"enabled": False}},
         "transport": {"link": {"protocols": ["tls"]}}}
    if lease_ms is not None:
        c["transport"]["link"]["tx"] = {"lease": int(lease_ms)}
    return c


def _check(endpoint: str, auth: str) -> None:
    if not endpoint.startswith("tls/"):
        raise ValueError(f"a secure node's endpoint is tls/HOST:PORT, got {endpoint!r}")
    if auth not in AUTH_MODES:
        raise ValueError(f"auth must be one of {AUTH_MODES}, got {auth!r}")


def router_config(pki: PKI, endpoint: str, auth: str = "mtls",
                  lease_ms: int | None = 1000) -> dict:
    """The router's configuration: listen on ``endpoint`` (tls/...) with ``pki``'s certificate
    (the router's name in it), authenticate clients by ``auth``, access control on."""
    _check(endpoint, auth)
    c = _base("router", lease_ms)
    c["listen"] = {"endpoints": [endpoint], "exit_on_failure": True}
    tls = {"listen_certificate": str(pki.cert), "listen_private_key": str(pki.key),
           "root_ca_certificate": str(pki.ca), "enable_mtls": auth == "mtls",
           "close_link_on_expiration": True}
    c["transport"]["link"]["tls"] = tls
    if auth == "password":
        c["transport"]["auth"] = {"usrpwd": {"dictionary_file": str(pki.users)}}
    c["access_control"] = acl(pki, auth)
    return c


def client_config(pki: PKI, endpoint: str, auth: str = "mtls", lease_ms: int | None = 1000,
                  retry: bool = True, password: str | None = None) -> dict:
    """A client's configuration: connect to ``endpoint`` (tls/...), trust ``ca.crt``, show the
    node's certificate (``mtls``) or its user name and password (``password``: from
    ``<name>.password`` unless given). ``retry``: wait for a router that is not up yet."""
    _check(endpoint, auth)
    c = _base("client", lease_ms)
    c["connect"] = {"endpoints": [endpoint]}
    if retry:
        c["connect"].update(timeout_ms=-1, exit_on_failure=False,
                            retry={"period_init_ms": 100, "period_max_ms": 1000,
                                   "period_increase_factor": 1.5})
    tls = {"root_ca_certificate": str(pki.ca), "verify_name_on_connect": True}
    if auth == "mtls":
        tls.update(enable_mtls=True, connect_certificate=str(pki.cert),
                   connect_private_key=str(pki.key))
    c["transport"]["link"]["tls"] = tls
    if auth == "password":
        c["transport"]["auth"] = {"usrpwd": {"user": pki.name,
                                             "password": password or pki.password()}}
    return c


# ------------------------------------------------------------------------------ access rules
_NODE_RULES = {
    # role: [(flow, messages, key suffixes under teleseg/<s>/)]
    "remote": [
        ("ingress", ["put"], ["cmd"]),
        ("egress", ["declare_subscriber"], ["cmd"]),
        ("ingress", ["declare_subscriber"], ["state", "ack", "report"]),
        ("egress", ["put"], ["state", "ack", "report"]),
        ("ingress", ["declare_queryable", "reply"], ["clock"]),
        ("egress", ["query"], ["clock"]),
        ("ingress", ["liveliness_token"], ["alive/remote"]),
        ("ingress", ["declare_liveliness_subscriber", "liveliness_query"], ["alive/*"]),
        ("egress", ["liveliness_token", "reply"], ["alive/edge"]),
        # the console's record mode (teleseg.live.bankswitch): take up this bank
        ("ingress", ["put"], ["bank/use"]),
        ("egress", ["declare_subscriber"], ["bank/use"]),
        ("ingress", ["declare_subscriber"], ["bank/edge"]),
        ("egress", ["put"], ["bank/edge"]),
    ],
    "edge": [
        ("ingress", ["put"], ["state", "ack", "report"]),
        ("egress", ["declare_subscriber"], ["state", "ack", "report"]),
        ("ingress", ["declare_subscriber"], ["cmd"]),
        ("egress", ["put"], ["cmd"]),
        ("ingress", ["query"], ["clock"]),
        ("egress", ["declare_queryable", "reply"], ["clock"]),
        ("ingress", ["liveliness_token"], ["alive/edge"]),
        ("ingress", ["declare_liveliness_subscriber", "liveliness_query"], ["alive/*"]),
        ("egress", ["liveliness_token", "reply"], ["alive/remote"]),
        ("ingress", ["put"], ["bank/edge"]),
        ("egress", ["declare_subscriber"], ["bank/edge"]),
        ("ingress", ["declare_subscriber"], ["bank/use"]),
        ("egress", ["put"], ["bank/use"]),
    ],
}
# the console's teaching requests to the Cloud (teleseg.console.teach), by the operator's side
_TEACH_REMOTE = [
    ("ingress", ["put"], [f"{ROOT}/teach/request"]),
    ("egress", ["declare_subscriber"], [f"{ROOT}/teach/request"]),
    ("ingress", ["declare_subscriber"], [f"{ROOT}/teach/result"]),
    ("egress", ["put"], [f"{ROOT}/teach/result"]),
]
# what every remote and edge needs of the Cloud: the bank by hash, and its announcement
_BANK_CLIENT = [
    ("ingress", ["query"], [f"{ROOT}/bank/**"]),
    ("egress", ["reply", "declare_queryable"], [f"{ROOT}/bank/**"]),
    ("ingress", ["liveliness_query", "declare_liveliness_subscriber"], [f"{ROOT}/alive/cloud/*"]),
    ("egress", ["liveliness_token", "reply"], [f"{ROOT}/alive/cloud/*"]),
]
_CLOUD = [
    ("ingress", ["declare_queryable", "reply"], [f"{ROOT}/bank/**"]),
    ("egress", ["query"], [f"{ROOT}/bank/**"]),
    ("ingress", ["liveliness_token"], [f"{ROOT}/alive/cloud/*"]),
    ("ingress", ["declare_subscriber"], [f"{ROOT}/teach/request"]),
    ("egress", ["put"], [f"{ROOT}/teach/request"]),
    ("ingress", ["put"], [f"{ROOT}/teach/result"]),
    ("egress", ["declare_subscriber"], [f"{ROOT}/teach/result"]),
]


def acl(pki: PKI, auth: str = "mtls") -> dict:
    """Zenoh's ``access_control`` section for ``pki``'s policy: default deny, one subject per
    name (its CN under mTLS, its user name under password authentication), one rule set per
    role and session."""
    rules, subjects, policies = [], [], []
    ident = "cert_common_names" if auth == "mtls" else "usernames"
    for name, grant in sorted(pki.policy.nodes.items()):
        role = grant["role"]
        entries = []
        if role in _NODE_RULES:
            for s in grant.get("sessions", []):
                for flow, msgs, suffixes in _NODE_RULES[role]:
                    entries.append((flow, msgs, [f"{ROOT}/{s}/{x}" for x in suffixes]))
            entries += _BANK_CLIENT + (_TEACH_REMOTE if role == "remote" else [])
        elif role == "cloud":
            entries = list(_CLOUD)
        if not entries:
            continue
        sid = f"subject {name}"
        subjects.append({"id": sid, ident: [name]})
        ids = []
        for i, (flow, msgs, ks) in enumerate(entries):
            rid = f"{name} {i}"
            rules.append({"id": rid, "permission": "allow", "flows": [flow], "messages": msgs,
                          "key_exprs": ks})
            ids.append(rid)
        policies.append({"id": f"policy {name}", "rules": ids, "subjects": [sid]})
    return {"enabled": True, "default_permission": "deny", "rules": rules,
            "subjects": subjects, "policies": policies}
