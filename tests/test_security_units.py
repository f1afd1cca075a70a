"""Identity and access without processes: the PKI folder, the generated Zenoh configuration
and access rules, the signed envelopes (replays refused), the bank's signature, and the CLI's
one-line errors. The live refusals (real processes, a real router) are in test_security.py."""

from __future__ import annotations

import json
import stat

import pytest

pytest.importorskip("cryptography")

from teleseg.security.banksig import (  # noqa: E402
    BankSignatureError,
    load_private,
    load_public,
    sign_bank,
    verify_bank,
)
from teleseg.security.envelope import Envelope, EnvelopeError, Opener, Sealer  # noqa: E402
from teleseg.security.pki import NODE_NAMES, PKIError, init_pki, issue, load_pki  # noqa: E402
from teleseg.security.zenoh_config import acl, client_config, router_config  # noqa: E402


@pytest.fixture(scope="module")
def pki_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("pki") / "dev"
    init_pki(d)
    issue(d, "intruder")
    return d


def test_pki_init_writes_a_ca_and_one_certificate_per_node_with_private_files_0600(pki_dir):
    from cryptography import x509

    ca = x509.load_pem_x509_certificate((pki_dir / "ca.crt").read_bytes())
    for n in NODE_NAMES:
        c = x509.load_pem_x509_certificate((pki_dir / f"{n}.crt").read_bytes())
        c.verify_directly_issued_by(ca)
        san = c.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
        assert "localhost" in san.get_values_for_type(x509.DNSName)
        assert [str(a) for a in san.get_values_for_type(x509.IPAddress)] == ["127.0.0.1"]
        assert load_pki(pki_dir, n).name == n
    secret = ["ca.key", "bank.key", "users.txt"] + [f"{n}.key" for n in NODE_NAMES] + \
        [f"{n}.password" for n in NODE_NAMES]
    for f in secret:
        assert stat.S_IMODE((pki_dir / f).stat().st_mode) == 0o600, f
    assert stat.S_IMODE((pki_dir / "ca.crt").stat().st_mode) & 0o077 != 0o077


def _cli(capsys, *args):
    from teleseg.cli.main import main

    rc = main(list(args))
    out = capsys.readouterr()
    return rc, out.out, out.err


def test_pki_init_refuses_a_folder_that_is_not_empty_with_one_line_and_exit_2(pki_dir,
                                                                              capsys):
    before = sorted(p.name for p in pki_dir.iterdir())
    with pytest.raises(PKIError, match="not empty"):
        init_pki(pki_dir)
    rc, out, err = _cli(capsys, "pki", "init", str(pki_dir))
    assert rc == 2 and out == ""
    assert err.count("\n") == 1 and "not empty" in err, err
    assert sorted(p.name for p in pki_dir.iterdir()) == before  # nothing overwritten
    with pytest.raises(PKIError, match="exists already"):
        issue(pki_dir, "remote")


def test_load_pki_names_what_is_missing_or_wrong(tmp_path, pki_dir):
    with pytest.raises(PKIError, match="does not exist"):
        load_pki(tmp_path / "nope", "edge")
    with pytest.raises(PKIError, match="has no stranger.crt"):
        load_pki(pki_dir, "stranger")
    other = tmp_path / "other"
    init_pki(other)
    mixed = tmp_path / "mixed"
    mixed.mkdir()
    for f in ("ca.crt", "policy.json"):
        (mixed / f).write_bytes((pki_dir / f).read_bytes())
    for f in ("edge.crt", "edge.key"):
        (mixed / f).write_bytes((other / f).read_bytes())
    with pytest.raises(PKIError, match="not issued by"):
        load_pki(mixed, "edge")


def test_generated_configs_are_tls_only_mutual_and_deny_by_default(pki_dir):
    router = load_pki(pki_dir, "router")
    rc = router_config(router, "tls/127.0.0.1:7447")
    assert rc["transport"]["link"]["protocols"] == ["tls"]
    tls = rc["transport"]["link"]["tls"]
    assert tls["enable_mtls"] is True and tls["root_ca_certificate"].endswith("ca.crt")
    cc = client_config(load_pki(pki_dir, "remote"), "tls/127.0.0.1:7447")
    ctls = cc["transport"]["link"]["tls"]
    assert ctls["enable_mtls"] is True and ctls["connect_certificate"].endswith("remote.crt")
    a = rc["access_control"]
    assert a["enabled"] and a["default_permission"] == "deny"
    subjects = {s["id"]: s for s in a["subjects"]}
    assert {s["cert_common_names"][0] for s in subjects.values()} == {"remote", "edge", "cloud"}
    rules = {r["id"]: r for r in a["rules"]}

    def puts(name):
        pol = next(p for p in a["policies"] if p["subjects"] == [f"subject {name}"])
        return sorted(k for rid in pol["rules"] for k in rules[rid]["key_exprs"]
                      if "put" in rules[rid]["messages"] and rules[rid]["flows"] == ["ingress"])
    # (bank/use, bank/edge, teach/request: the console's record mode)
    assert puts("remote") == ["teleseg/*/bank/use", "teleseg/*/cmd", "teleseg/teach/request"]
    assert puts("edge") == ["teleseg/*/ack", "teleseg/*/bank/edge", "teleseg/*/report",
                            "teleseg/*/state"]
    # only the Cloud may serve the bank
    serving = {p["subjects"][0] for p in a["policies"] for rid in p["rules"]
               if "declare_queryable" in rules[rid]["messages"]
               and rules[rid]["flows"] == ["ingress"]
               and any(k.startswith("teleseg/bank") for k in rules[rid]["key_exprs"])}
    assert serving == {"subject cloud"}
    pw = router_config(router, "tls/127.0.0.1:7447", auth="password")
    assert pw["transport"]["link"]["tls"]["enable_mtls"] is False
    assert pw["transport"]["auth"]["usrpwd"]["dictionary_file"].endswith("users.txt")
    assert all("usernames" in s for s in pw["access_control"]["subjects"])
    with pytest.raises(ValueError, match="tls/HOST:PORT"):
        client_config(router, "tcp/127.0.0.1:7447")


def test_a_session_grant_limits_the_keys(tmp_path):
    d = tmp_path / "p"
    init_pki(d)
    issue(d, "remote-s1", role="remote", sessions=("s1",))
    a = acl(load_pki(d, "router"))
    keys = {k for r in a["rules"] if r["id"].startswith("remote-s1 ") for k in r["key_exprs"]}
    assert "teleseg/s1/cmd" in keys and not any(k.startswith("teleseg/*") for k in keys)


def test_envelopes_refuse_replays_forgeries_and_senders_without_the_role(pki_dir):
    key = "teleseg/s/cmd"
    remote = Sealer(load_pki(pki_dir, "remote"))
    edge = Opener(load_pki(pki_dir, "edge"))
    first, second = remote.seal(key, b'{"a":1}'), remote.seal(key, b'{"a":2}')
    assert edge.open(key, first) == b'{"a":1}'
    assert edge.open(key, second) == b'{"a":2}'
    for blob in (first, second):
        with pytest.raises(EnvelopeError, match="^replayed"):
            edge.open(key, blob)
    # a restarted Remote (a newer epoch) is taken; the old epoch's messages are not
    again = Sealer(load_pki(pki_dir, "remote"), epoch=remote.epoch + 1)
    assert edge.open(key, again.seal(key, b"x")) == b"x"
    old = remote.seal(key, b"late")
    with pytest.raises(EnvelopeError, match="^replayed.*older epoch"):
        edge.open(key, old)
    with pytest.raises(EnvelopeError, match="^unsigned"):
        edge.open(key, b'{"kind":"beat"}')
    tampered = bytearray(again.seal(key, b'{"go":1}'))
    tampered[-2] ^= 1
    with pytest.raises(EnvelopeError, match="^bad signature"):
        edge.open(key, bytes(tampered))
    with pytest.raises(EnvelopeError, match="^bad envelope"):
        edge.open("teleseg/other/cmd", again.seal(key, b"x"))  # moved to another session
    # the intruder's certificate is from the CA, but the policy gives it no role
    with pytest.raises(EnvelopeError, match="^not allowed"):
        edge.open(key, Sealer(load_pki(pki_dir, "intruder")).seal(key, b"x"))
    # the Edge may not command the robot either
    with pytest.raises(EnvelopeError, match="^not allowed"):
        edge.open(key, Sealer(load_pki(pki_dir, "edge")).seal(key, b"x"))
    env = Envelope(load_pki(pki_dir, "remote"))
    assert env.covers("teleseg/s/cmd") and env.covers("teleseg/s/ack")
    assert not env.covers("teleseg/s/clock") and not env.covers("teleseg/bank/" + "0" * 64)


def test_bank_signature_verifies_only_against_the_pinned_key(tmp_path, pki_dir):
    blob = b"TSBANK01 some bank bytes"
    rec = sign_bank(blob, load_private(pki_dir / "bank.key"))
    pub = load_public(pki_dir / "bank.pub")
    assert verify_bank(blob, rec, pub) == json.loads(rec)["sha256"]
    other = tmp_path / "o"
    init_pki(other)
    with pytest.raises(BankSignatureError, match="bad signature.*not signed by the pinned"):
        verify_bank(blob, sign_bank(blob, load_private(other / "bank.key")), pub)
    with pytest.raises(BankSignatureError, match="not this bank"):
        verify_bank(blob + b"!", rec, pub)
    with pytest.raises(BankSignatureError, match="not signed"):
        verify_bank(blob, None, pub)
    with pytest.raises(BankSignatureError, match="not an Ed25519"):
        load_private(pki_dir / "remote.key")


def test_cli_bank_sign_and_verify(tmp_path, pki_dir, capsys):
    from teleseg.cloud.bank import save_bank
    from teleseg.cloud.train import TrainConfig, train_bank
    from teleseg.data.dataset import Dataset
    from teleseg.data.sources import load_dataset

    ds = load_dataset("generated", dt=1 / 60)
    bank = train_bank(Dataset(ds.name, {L: ds[L] for L in "CO"}).split(6)[0],
                      TrainConfig(n_states=6, max_iter=5))
    path = tmp_path / "b.tsb"
    save_bank(bank, path)

    rc, out, err = _cli(capsys, "bank", "sign", str(path), "--pki", str(pki_dir))
    assert rc == 0 and (tmp_path / "b.tsb.sig").exists(), err
    rc, out, err = _cli(capsys, "bank", "verify", str(path), "--pki", str(pki_dir))
    assert rc == 0 and "good signature" in out
    other = tmp_path / "o"
    init_pki(other)
    rc, out, err = _cli(capsys, "bank", "verify", str(path), "--pki", str(other))
    assert rc == 2 and "bad signature" in err and err.count("\n") == 1


def test_secure_node_options_that_do_not_fit_are_one_line_errors(tmp_path, pki_dir, capsys):
    for args, says in [(["edge", "--pki", str(pki_dir), "--connect", "tcp/127.0.0.1:9"],
                        "tls/HOST:PORT"),
                       (["edge", "--pki", str(tmp_path / "none")], "does not exist"),
                       (["remote", "--pki", str(pki_dir), "--identity", "nobody"],
                        "has no nobody.crt"),
                       (["remote", "--pki", str(pki_dir), "--zenoh-config", "z.json5"],
                        "not both"),
                       (["live", "--pki", str(tmp_path / "none")], "does not exist")]:
        rc, out, err = _cli(capsys, *args)
        assert rc == 2 and says in err and err.count("\n") == 1, (args, err)
