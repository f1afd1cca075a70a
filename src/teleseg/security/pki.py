"""The folder of identities a secure deployment runs from (``--pki DIR``).

``teleseg pki init DIR`` writes a *development* one (:func:`init_pki`)::

    ca.crt  ca.key                the certificate authority (self-signed, ECDSA P-256)
    <name>.crt  <name>.key        one certificate per node: cloud, edge, remote, router
                                  (CN = the name; SAN 127.0.0.1 and localhost; client and
                                  server use)
    <name>.password               the node's password (user/password authentication)
    users.txt                     the router's user:password dictionary
    bank.key  bank.pub            the Ed25519 key the Cloud signs the bank with; the public
                                  half is what Edge and Remote pin
    policy.json                   which certificate (CN) or user plays which role, on which
                                  sessions (:class:`Policy`)

Every private key and password file is 0600. A production user brings their own CA: the same
file names, certificates issued by their CA (a node needs ``ca.crt``, its own
``<name>.crt``/``.key``, the certificates of the peers whose messages it checks, ``bank.pub``
and ``policy.json``; only the Cloud has ``bank.key``, only the router ``users.txt``).
:func:`issue` adds a certificate to a folder whose CA key is there.
"""

from __future__ import annotations

import datetime as _dt
import ipaddress
import json
import os
import secrets
from dataclasses import dataclass, field
from pathlib import Path

__all__ = ["NODE_NAMES", "ROLES", "PKI", "PKIError", "Policy", "init_pki", "issue", "load_pki"]

NODE_NAMES = ("cloud", "edge", "remote", "router")
ROLES = ("cloud", "edge", "remote", "router")
VALID_DAYS = 365


class PKIError(ValueError):
    """A PKI folder that cannot be created or used; the text names the file and the fault."""


def _crypto():
    try:
        from cryptography import x509
        from cryptography.hazmat.primitives import hashes, serialization
        from cryptography.hazmat.primitives.asymmetric import ec, ed25519
        from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID
    except ImportError:  # pragma: no cover - the extra is missing
        raise PKIError("the secure live system needs the cryptography package: pip install "
                       "'teleseg[live]'") from None
    return x509, hashes, serialization, ec, ed25519, ExtendedKeyUsageOID, NameOID


def _write_private(path: Path, data: bytes) -> None:
    """Create ``path`` with mode 0600 from the start (never readable by others)."""
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "wb") as f:
        f.write(data)
    os.chmod(path, 0o600)


def _write_public(path: Path, data: bytes) -> None:
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
    with os.fdopen(fd, "wb") as f:
        f.write(data)


def _name(cn: str):
    x509, *_, NameOID = _crypto()
    return x509.Name([x509.NameAttribute(NameOID.ORGANIZATION_NAME, "teleseg development"),
                      x509.NameAttribute(NameOID.COMMON_NAME, cn)])


def _key_pem(key) -> bytes:
    _, _, serialization, *_ = _crypto()
    return key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                             serialization.NoEncryption())


def _make_ca(cn: str):
    x509, hashes, serialization, ec, *_ = _crypto()
    key = ec.generate_private_key(ec.SECP256R1())
    now = _dt.datetime.now(_dt.UTC)
    cert = (x509.CertificateBuilder().subject_name(_name(cn)).issuer_name(_name(cn))
            .public_key(key.public_key()).serial_number(x509.random_serial_number())
            .not_valid_before(now - _dt.timedelta(minutes=5))
            .not_valid_after(now + _dt.timedelta(days=10 * VALID_DAYS))
            .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
            .add_extension(x509.KeyUsage(digital_signature=True, key_cert_sign=True,
                                         crl_sign=True, content_commitment=False,
                                         key_encipherment=False, data_encipherment=False,
                                         key_agreement=False, encipher_only=False,
                                         decipher_only=False), critical=True)
            .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()),
                           critical=False)
            .sign(key, hashes.SHA256()))
    return key, cert


def _make_leaf(ca_key, ca_cert, cn: str, hosts=("127.0.0.1", "localhost")):
    x509, hashes, serialization, ec, _, EKU, _ = _crypto()
    key = ec.generate_private_key(ec.SECP256R1())
    now = _dt.datetime.now(_dt.UTC)
    sans = []
    for h in hosts:
        try:
            sans.append(x509.IPAddress(ipaddress.ip_address(h)))
        except ValueError:
            sans.append(x509.DNSName(h))
    cert = (x509.CertificateBuilder().subject_name(_name(cn)).issuer_name(ca_cert.subject)
            .public_key(key.public_key()).serial_number(x509.random_serial_number())
            .not_valid_before(now - _dt.timedelta(minutes=5))
            .not_valid_after(now + _dt.timedelta(days=VALID_DAYS))
            .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
            .add_extension(x509.KeyUsage(digital_signature=True, key_cert_sign=False,
                                         crl_sign=False, content_commitment=False,
                                         key_encipherment=False, data_encipherment=False,
                                         key_agreement=False, encipher_only=False,
                                         decipher_only=False), critical=True)
            .add_extension(x509.ExtendedKeyUsage([EKU.SERVER_AUTH, EKU.CLIENT_AUTH]),
                           critical=False)
            .add_extension(x509.SubjectAlternativeName(sans), critical=False)
            .add_extension(x509.AuthorityKeyIdentifier.from_issuer_public_key(
                ca_key.public_key()), critical=False)
            .sign(ca_key, hashes.SHA256()))
    return key, cert


def _cert_pem(cert) -> bytes:
    _, _, serialization, *_ = _crypto()
    return cert.public_bytes(serialization.Encoding.PEM)


# ------------------------------------------------------------------------------------ policy
@dataclass
class Policy:
    """Who plays which role: ``nodes`` maps a certificate CN (or user name: the same name
    serves both) to ``{"role": ROLE, "sessions": [...]}``; a session is a name or ``*`` (every
    session). Roles: ``remote`` (puts commands on its sessions' ``cmd`` key, answers their
    clock), ``edge`` (puts state, ack, report), ``cloud`` (serves the bank), ``router``."""

    nodes: dict[str, dict] = field(default_factory=dict)

    @classmethod
    def default(cls) -> Policy:
        return cls({"remote": {"role": "remote", "sessions": ["*"]},
                    "edge": {"role": "edge", "sessions": ["*"]},
                    "cloud": {"role": "cloud"}, "router": {"role": "router"}})

    @classmethod
    def load(cls, path: Path) -> Policy:
        try:
            d = json.loads(Path(path).read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise PKIError(f"policy {path}: {exc}") from None
        nodes = d.get("nodes") if isinstance(d, dict) else None
        if not isinstance(nodes, dict):
            raise PKIError(f"policy {path}: needs an object 'nodes' (CN -> role, sessions)")
        from ..net.keys import check_session

        for name, v in nodes.items():
            if not isinstance(v, dict) or v.get("role") not in ROLES:
                raise PKIError(f"policy {path}: node {name!r} needs a role, one of {ROLES}")
            for s in v.get("sessions", []):
                if s != "*":
                    try:
                        check_session(s)
                    except ValueError as exc:
                        raise PKIError(f"policy {path}: node {name!r}: {exc}") from None
        return cls(nodes)

    def to_json(self) -> str:
        return json.dumps({"nodes": self.nodes}, indent=2) + "\n"

    def names(self, role: str) -> list[str]:
        return sorted(n for n, v in self.nodes.items() if v["role"] == role)

    def sessions(self, name: str) -> list[str]:
        return list(self.nodes.get(name, {}).get("sessions", []))

    def may(self, name: str, role: str, session: str | None = None) -> bool:
        """Does ``name`` play ``role`` (on ``session``)?"""
        v = self.nodes.get(name)
        if v is None or v["role"] != role:
            return False
        return session is None or any(s in ("*", session) for s in v.get("sessions", []))


# ------------------------------------------------------------------------------------ create
def init_pki(folder: str | Path, names=NODE_NAMES, hosts=("127.0.0.1", "localhost")) -> Path:
    """Write a development PKI into ``folder`` (created; it must be absent or empty)."""
    x509, hashes, serialization, ec, ed25519, *_ = _crypto()
    d = Path(folder)
    if d.exists() and (not d.is_dir() or any(d.iterdir())):
        raise PKIError(f"{d} is not empty: refusing to overwrite a PKI (use a new folder, or "
                       f"remove it first)")
    d.mkdir(parents=True, exist_ok=True)
    ca_key, ca_cert = _make_ca("teleseg development CA")
    _write_private(d / "ca.key", _key_pem(ca_key))
    _write_public(d / "ca.crt", _cert_pem(ca_cert))
    users = []
    for n in names:
        key, cert = _make_leaf(ca_key, ca_cert, n, hosts)
        _write_private(d / f"{n}.key", _key_pem(key))
        _write_public(d / f"{n}.crt", _cert_pem(cert))
        pw = secrets.token_urlsafe(24)
        _write_private(d / f"{n}.password", (pw + "\n").encode())
        users.append(f"{n}:{pw}")
    _write_private(d / "users.txt", ("\n".join(users) + "\n").encode())
    bk = ed25519.Ed25519PrivateKey.generate()
    _write_private(d / "bank.key", _key_pem(bk))
    _write_public(d / "bank.pub", bk.public_key().public_bytes(
        serialization.Encoding.PEM, serialization.PublicFormat.SubjectPublicKeyInfo))
    _write_public(d / "policy.json", Policy.default().to_json().encode())
    return d


def issue(folder: str | Path, name: str, hosts=("127.0.0.1", "localhost"),
          role: str | None = None, sessions=("*",)) -> Path:
    """Issue ``<name>.crt``/``.key`` from the folder's CA (whose key must be there); with
    ``role``, also grant it in ``policy.json``. Returns the certificate's path."""
    x509, hashes, serialization, *_ = _crypto()
    d = Path(folder)
    if (d / f"{name}.crt").exists() or (d / f"{name}.key").exists():
        raise PKIError(f"{d / name}.crt or .key exists already: refusing to overwrite it")
    ca_key = _load_key(d / "ca.key")
    ca_cert = _load_cert(d / "ca.crt")
    key, cert = _make_leaf(ca_key, ca_cert, name, hosts)
    _write_private(d / f"{name}.key", _key_pem(key))
    _write_public(d / f"{name}.crt", _cert_pem(cert))
    if role is not None:
        pol = Policy.load(d / "policy.json")
        pol.nodes[name] = {"role": role, "sessions": list(sessions)}
        (d / "policy.json").write_text(pol.to_json())
    return d / f"{name}.crt"


# -------------------------------------------------------------------------------------- load
def _read(path: Path) -> bytes:
    try:
        return Path(path).read_bytes()
    except OSError as exc:
        raise PKIError(f"{path}: {exc.strerror or exc}") from None


def _load_cert(path: Path):
    x509, *_ = _crypto()
    try:
        return x509.load_pem_x509_certificate(_read(path))
    except ValueError as exc:
        raise PKIError(f"{path}: not a PEM certificate ({exc})") from None


def _load_key(path: Path):
    _, _, serialization, *_ = _crypto()
    try:
        return serialization.load_pem_private_key(_read(path), password=None)
    except (ValueError, TypeError) as exc:
        raise PKIError(f"{path}: not an unencrypted PEM private key ({exc})") from None


def common_name(cert) -> str:
    _, *_, NameOID = _crypto()
    attrs = cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)
    if not attrs:
        raise PKIError("a certificate without a common name (CN)")
    return attrs[0].value


@dataclass
class PKI:
    """A loaded PKI folder, seen from the node ``name`` (its certificate and key)."""

    folder: Path
    name: str
    policy: Policy

    @property
    def ca(self) -> Path:
        return self.folder / "ca.crt"

    @property
    def cert(self) -> Path:
        return self.folder / f"{self.name}.crt"

    @property
    def key(self) -> Path:
        return self.folder / f"{self.name}.key"

    @property
    def users(self) -> Path:
        return self.folder / "users.txt"

    @property
    def bank_pub(self) -> Path:
        return self.folder / "bank.pub"

    @property
    def bank_key(self) -> Path:
        return self.folder / "bank.key"

    def password(self) -> str:
        p = self.folder / f"{self.name}.password"
        return _read(p).decode().strip()

    def private_key(self):
        return _load_key(self.key)

    def peer_certificates(self) -> dict:
        """Every ``*.crt`` of the folder issued by its CA (not the CA itself), by CN.
        A certificate the CA did not sign, or that is expired, is refused with its path."""
        ca = _load_cert(self.ca)
        now = _dt.datetime.now(_dt.UTC)
        out = {}
        for p in sorted(self.folder.glob("*.crt")):
            if p.name == "ca.crt":
                continue
            c = _load_cert(p)
            try:
                c.verify_directly_issued_by(ca)
            except Exception as exc:  # ValueError, TypeError or InvalidSignature
                raise PKIError(f"{p}: not issued by {self.ca} ({type(exc).__name__})") \
                    from None
            if not (c.not_valid_before_utc <= now <= c.not_valid_after_utc):
                raise PKIError(f"{p}: expired or not yet valid")
            out[common_name(c)] = c
        return out


def load_pki(folder: str | Path, name: str, need_key: bool = True) -> PKI:
    """The PKI ``folder`` as node ``name`` uses it; PKIError naming what is missing."""
    d = Path(folder)
    if not d.is_dir():
        raise PKIError(f"PKI folder {d} does not exist (create one with: teleseg pki init "
                       f"{d})")
    for f in ["ca.crt", "policy.json"] + ([f"{name}.crt", f"{name}.key"] if need_key else []):
        if not (d / f).is_file():
            raise PKIError(f"PKI folder {d} has no {f}")
    pki = PKI(d, name, Policy.load(d / "policy.json"))
    if need_key:
        cert = _load_cert(pki.cert)
        try:
            cert.verify_directly_issued_by(_load_cert(pki.ca))
        except Exception:
            raise PKIError(f"{pki.cert} was not issued by {pki.ca}") from None
        if common_name(cert) != name:
            raise PKIError(f"{pki.cert}: its CN is {common_name(cert)!r}, not {name!r}")
        pki.private_key()
    return pki
