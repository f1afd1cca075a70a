"""``teleseg pki init|issue`` and ``teleseg bank sign|verify``; and what the live node commands
need to run secure (``--pki DIR``): the generated Zenoh configuration, the envelope that signs
and checks the session's messages, the bank's signature and its check."""

from __future__ import annotations

import sys
from pathlib import Path

SECURE_ENDPOINT = "tls/127.0.0.1:7447"


def add_security_options(p, role: str) -> None:
    """``--pki``, ``--auth``, ``--identity`` on a node command (``role``: its default name)."""
    p.add_argument("--pki", default=None, metavar="DIR",
                   help="run secure from this PKI folder (teleseg pki init DIR): TLS with "
                        "mutual authentication, access control, signed messages and bank")
    p.add_argument("--auth", default="mtls", choices=("mtls", "password"),
                   help="how clients authenticate to the router: their certificate (mtls) or "
                        "a user name and password over TLS")
    p.add_argument("--identity", default=role,
                   help=f"the name of this node's certificate in DIR (default {role})")


def _err(msg: str) -> None:
    print(f"teleseg: error: {msg}", file=sys.stderr)


class SecureSetupError(ValueError):
    pass


def secure_parts(args, mode: str, endpoint: str | None):
    """(Zenoh config, envelope or None, PKI) for a node run with ``--pki``; None without it.
    SecureSetupError (a one-line reason) for what does not fit."""
    pki_dir = getattr(args, "pki", None)
    if pki_dir is None:
        return None
    from ..net.zenoh_transport import config_from_dict
    from ..security.envelope import Envelope
    from ..security.pki import PKIError, load_pki
    from ..security.zenoh_config import client_config, router_config

    if getattr(args, "zenoh_config", None):
        raise SecureSetupError("--pki generates the Zenoh configuration: give --pki or "
                               "--zenoh-config, not both")
    endpoint = endpoint or SECURE_ENDPOINT
    try:
        pki = load_pki(pki_dir, args.identity)
        if mode == "router":
            conf = router_config(pki, endpoint, args.auth)
            env = None
        else:
            conf = client_config(pki, endpoint, args.auth)
            env = Envelope(pki)
        return config_from_dict(conf), env, pki
    except (PKIError, ValueError) as exc:
        raise SecureSetupError(str(exc)) from None


def bank_verifier(args):
    """``verify(blob, record)`` against the pinned ``bank.pub`` (None without ``--pki``)."""
    if getattr(args, "pki", None) is None:
        return None
    from ..security.banksig import BankSignatureError, load_public, verify_bank

    path = Path(args.pki) / "bank.pub"
    try:
        pub = load_public(path)
    except BankSignatureError as exc:
        raise SecureSetupError(f"the pinned bank key: {exc}") from None
    return lambda blob, record: verify_bank(blob, record, pub)


def bank_signer(args):
    """``sign(blob) -> record`` with the PKI folder's ``bank.key``, where it has one (a
    Cloud's folder); None otherwise."""
    if getattr(args, "pki", None) is None or not (Path(args.pki) / "bank.key").exists():
        return None
    from ..security.banksig import BankSignatureError, load_private, sign_bank

    try:
        key = load_private(Path(args.pki) / "bank.key")
    except BankSignatureError as exc:
        raise SecureSetupError(str(exc)) from None
    return lambda blob: sign_bank(blob, key)


def bank_signature(args, bank) -> bytes | None:
    """What the Cloud serves with ``bank``: ``--bank-sig FILE`` as it is, else a signature by
    the PKI folder's ``bank.key`` (None without ``--pki``)."""
    from ..security.banksig import BankSignatureError, load_private, sign_bank

    if getattr(args, "bank_sig", None):
        try:
            return Path(args.bank_sig).read_bytes()
        except OSError as exc:
            raise SecureSetupError(f"{args.bank_sig}: {exc.strerror}") from None
    if getattr(args, "pki", None) is None:
        return None
    key = Path(args.pki) / "bank.key"
    if not key.exists():
        raise SecureSetupError(f"{key} is absent: the Cloud signs the bank with it (or give "
                               f"a signature made offline: teleseg bank sign, --bank-sig)")
    try:
        return sign_bank(bank.to_bytes(), load_private(key))
    except BankSignatureError as exc:
        raise SecureSetupError(str(exc)) from None


def live_pki(args, tmp: str):
    """``teleseg live``'s PKI folder and a line saying how it runs: ``--pki DIR``; none with
    ``--insecure``; else a development PKI made in ``tmp`` (deleted after the run)."""
    if getattr(args, "insecure", False):
        return None, "Security: off (--insecure): plain TCP, no access control, nothing signed"
    if getattr(args, "pki", None):
        from ..security.pki import PKIError, load_pki

        try:
            load_pki(args.pki, "router")
        except PKIError as exc:
            raise SecureSetupError(str(exc)) from None
        return args.pki, f"Security: mutual TLS, access control and signatures from {args.pki}"
    from ..security.pki import init_pki

    d = init_pki(Path(tmp) / "pki")
    return d, ("Security: mutual TLS, access control (default deny), signed commands and bank "
               "from a development PKI made for this run (--pki DIR for your own, --insecure "
               "for none)")


# ------------------------------------------------------------------------------- commands
def cmd_pki(args) -> int:
    from ..security.pki import PKIError, init_pki, issue

    try:
        if args.action == "init":
            d = init_pki(args.dir, hosts=tuple(args.hosts))
            print(f"wrote a development PKI to {d}: ca.crt, cloud/edge/remote/router .crt and "
                  f".key (0600), bank.key (0600) and bank.pub, users.txt and passwords "
                  f"(0600), policy.json")
        else:
            if not args.name:
                raise PKIError("pki issue needs a NAME")
            p = issue(args.dir, args.name, tuple(args.hosts), args.role,
                      tuple(args.sessions.split(",")))
            print(f"wrote {p} and its key" + (f"; policy: {args.name} is a {args.role}"
                                              if args.role else " (no policy grant)"))
    except PKIError as exc:
        _err(str(exc))
        return 2
    return 0


def cmd_banksig(args) -> int:
    from ..cloud.bank import load_bank
    from ..security.banksig import (
        BankSignatureError,
        key_id,
        load_private,
        load_public,
        sign_bank,
        verify_bank,
    )

    sig = Path(args.sig or f"{args.bank}.sig")
    try:
        blob = Path(args.bank).read_bytes()
    except OSError as exc:
        _err(f"{args.bank}: {exc.strerror}")
        return 2
    try:
        if args.action == "sign":
            load_bank(args.bank)  # sign only a bank that loads
            key = load_private(args.key or Path(args.pki or ".") / "bank.key")
            sig.write_bytes(sign_bank(blob, key))
            print(f"signed {args.bank} with key {key_id(key.public_key())[:16]}: {sig}")
        else:
            pub = load_public(args.key or Path(args.pki or ".") / "bank.pub")
            try:
                record = sig.read_bytes()
            except OSError:
                record = None
            sha = verify_bank(blob, record, pub)
            print(f"{args.bank}: good signature by key {key_id(pub)[:16]} (sha256 {sha})")
    except BankSignatureError as exc:
        _err(f"{args.bank}: {exc}")
        return 2
    return 0


def add_parsers(sub) -> None:
    p = sub.add_parser("pki", help="a development PKI for the secure live system")
    p.add_argument("action", choices=("init", "issue"))
    p.add_argument("dir", help="the PKI folder (init: absent or empty)")
    p.add_argument("name", nargs="?", default=None, help="issue: the new certificate's CN")
    p.add_argument("--hosts", nargs="+", default=["127.0.0.1", "localhost"],
                   help="subject alternative names (IP addresses or DNS names)")
    p.add_argument("--role", default=None, choices=("remote", "edge", "cloud"),
                   help="issue: grant the new name this role in policy.json")
    p.add_argument("--sessions", default="*", help="issue: the sessions of the grant (a,b)")
    p.set_defaults(func=cmd_pki)

    b = sub.add_parser("bank", help="sign or verify a bank file (Ed25519)")
    b.add_argument("action", choices=("sign", "verify"))
    b.add_argument("bank", help="the bank file")
    b.add_argument("--pki", default=None, metavar="DIR",
                   help="take bank.key (sign) or bank.pub (verify) from this PKI folder")
    b.add_argument("--key", default=None, help="the key file instead (PEM)")
    b.add_argument("--sig", default=None, help="the signature file (default BANK.sig)")
    b.set_defaults(func=cmd_banksig)


__all__ = ["SECURE_ENDPOINT", "SecureSetupError", "add_parsers", "add_security_options",
           "bank_signature", "bank_signer", "bank_verifier", "live_pki", "secure_parts"]
