"""The key set: what `init_keys` writes, what `load_identity` refuses and why."""

import datetime as dt
import ipaddress
import shutil
import stat

import pytest
from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

from coordinator.certificates import (
    KeysError,
    add_agents,
    init_keys,
    issue,
    load_identity,
    load_keys,
)

IDENTITIES = ["router", "coordinator", "world", "deploy", "cf1", "cf2"]


@pytest.fixture(scope="module")
def master(tmp_path_factory):
    """One key set made once (key generation is the slow part); tests copy it to break it."""
    d = tmp_path_factory.mktemp("master") / "keys"
    init_keys(d, ["cf1", "cf2"], hosts=["10.1.2.3", "router.lab", "::1"], days=30)
    other = tmp_path_factory.mktemp("other") / "keys"
    init_keys(other, ["cf1"])
    return d, other


@pytest.fixture
def ks(master, tmp_path):
    d = tmp_path / "keys"
    shutil.copytree(master[0], d)
    return d


def mode(p):
    return stat.S_IMODE(p.stat().st_mode)


def cert(p):
    return x509.load_pem_x509_certificate(p.read_bytes())


def test_init_writes_a_ca_and_one_certificate_per_identity(master):
    d, _ = master
    assert sorted(p.name for p in d.iterdir()) == sorted(
        [f"{n}.{ext}" for n in ["ca", *IDENTITIES] for ext in ("pem", "key")]
    )
    assert mode(d) == 0o700
    for p in d.glob("*.key"):
        assert mode(p) == 0o600, p
    ca = cert(d / "ca.pem")
    for name in IDENTITIES:
        c = cert(d / f"{name}.pem")
        assert c.subject.get_attributes_for_oid(NameOID.COMMON_NAME)[0].value == name
        c.verify_directly_issued_by(ca)
        assert c.not_valid_after_utc - dt.datetime.now(dt.UTC) < dt.timedelta(days=31)
        eku = list(c.extensions.get_extension_for_class(x509.ExtendedKeyUsage).value)
        if name == "router":
            assert eku == [ExtendedKeyUsageOID.SERVER_AUTH]
        else:
            assert eku == [ExtendedKeyUsageOID.CLIENT_AUTH]
            with pytest.raises(x509.ExtensionNotFound):
                c.extensions.get_extension_for_class(x509.SubjectAlternativeName)


def test_the_router_certificate_names_loopback_and_the_given_hosts(master):
    san = cert(master[0] / "router.pem").extensions.get_extension_for_class(
        x509.SubjectAlternativeName
    )
    assert san.value.get_values_for_type(x509.IPAddress) == [
        ipaddress.ip_address("127.0.0.1"),
        ipaddress.ip_address("10.1.2.3"),
        ipaddress.ip_address("::1"),
    ]
    assert san.value.get_values_for_type(x509.DNSName) == ["localhost", "router.lab"]


def test_load_identity_returns_the_checked_paths(master):
    d, _ = master
    for name in IDENTITIES:
        ident = load_identity(d, name)
        assert (ident.ca, ident.cert, ident.key) == (
            d / "ca.pem",
            d / f"{name}.pem",
            d / f"{name}.key",
        )
    keyset = load_keys(d)
    assert keyset.agents == ["cf1", "cf2"]
    assert sorted(keyset.identities) == sorted(IDENTITIES)


def test_an_identity_needs_only_the_ca_certificate_and_its_own_files(master, tmp_path):
    d = tmp_path / "cf1-host"
    d.mkdir(mode=0o700)
    for f in ("ca.pem", "cf1.pem", "cf1.key"):
        shutil.copy2(master[0] / f, d / f)
    assert load_identity(d, "cf1").cert == d / "cf1.pem"
    with pytest.raises(KeysError, match=r"cf2\.pem: missing"):
        load_identity(d, "cf2")


def test_init_refuses_to_overwrite_unless_forced(ks):
    before = (ks / "ca.pem").read_bytes()
    with pytest.raises(KeysError, match=r"a key set already exists .*force=True") as e:
        init_keys(ks, ["cf1"])
    assert e.value.path == ks
    assert (ks / "ca.pem").read_bytes() == before
    init_keys(ks, ["cf3"], force=True)
    assert (ks / "ca.pem").read_bytes() != before
    assert load_keys(ks).agents == ["cf3"]  # the old agents went with the old CA


def test_add_agents_uses_the_existing_ca(ks):
    ca = (ks / "ca.pem").read_bytes()
    keyset = add_agents(ks, ["cf3", "cf4"])
    assert keyset.agents == ["cf1", "cf2", "cf3", "cf4"]
    assert (ks / "ca.pem").read_bytes() == ca
    assert mode(ks / "cf3.key") == 0o600
    with pytest.raises(KeysError, match=r"cf3\.pem: agent 'cf3' already has a certificate"):
        add_agents(ks, ["cf3"])
    old = (ks / "cf3.pem").read_bytes()
    add_agents(ks, ["cf3"], force=True)
    assert (ks / "cf3.pem").read_bytes() != old


def test_issue_reissues_the_router_with_new_hosts(ks):
    issue(ks, "router", hosts=["192.168.1.20"])
    san = cert(ks / "router.pem").extensions.get_extension_for_class(x509.SubjectAlternativeName)
    assert ipaddress.ip_address("192.168.1.20") in san.value.get_values_for_type(x509.IPAddress)
    with pytest.raises(KeysError, match=r"hosts .* given for a client identity"):
        issue(ks, "cf1", hosts=["10.0.0.1"])


@pytest.mark.parametrize(
    ("agents", "message"),
    [
        (["world"], "agent id 'world' is reserved"),
        (["CA"], "agent id 'CA' is reserved"),
        (["cf1", "CF1"], "given twice"),
        (["1cf"], "invalid"),
        (["cf/1"], "invalid"),
        ("cf1", "got the string"),
    ],
)
def test_bad_agent_ids_are_refused(tmp_path, agents, message):
    with pytest.raises(KeysError, match=message):
        init_keys(tmp_path / "keys", agents)
    assert not (tmp_path / "keys").exists() or not any((tmp_path / "keys").iterdir())


@pytest.mark.parametrize(
    ("kw", "message"),
    [
        ({"hosts": ["bad host"]}, "host 'bad host' is neither an IP address nor a DNS name"),
        ({"hosts": ["*.lab"]}, "no wildcards"),
        ({"hosts": "router.lab"}, "got the string"),
        ({"days": 0}, "days must be an integer from 1 to 36500, got 0"),
    ],
)
def test_bad_arguments_are_refused(tmp_path, kw, message):
    with pytest.raises(KeysError, match=message):
        init_keys(tmp_path / "keys", ["cf1"], **kw)


def test_an_open_directory_with_other_files_is_refused(tmp_path):
    d = tmp_path / "shared"
    d.mkdir()
    d.chmod(0o755)
    (d / "notes.txt").write_text("x")
    with pytest.raises(KeysError, match="directory permissions 0755 let group/others in"):
        init_keys(d, ["cf1"])
    e = tmp_path / "empty"
    e.mkdir()
    e.chmod(0o755)
    init_keys(e, ["cf1"])
    assert mode(e) == 0o700


# --- what load_identity refuses -----------------------------------------------------------------


@pytest.mark.parametrize("perm", [0o640, 0o604, 0o660])
def test_a_key_readable_by_others_is_refused(ks, perm):
    (ks / "cf1.key").chmod(perm)
    with pytest.raises(KeysError, match=rf"permissions {perm:04o} are too open.*chmod 600") as e:
        load_identity(ks, "cf1")
    assert e.value.path == ks / "cf1.key"


def test_an_open_ca_key_is_refused_when_issuing(ks):
    (ks / "ca.key").chmod(0o644)
    with pytest.raises(KeysError, match=r"ca\.key: permissions 0644 are too open"):
        add_agents(ks, ["cf3"])


@pytest.mark.parametrize("missing", ["ca.pem", "cf1.pem", "cf1.key"])
def test_missing_files_are_named(ks, missing):
    (ks / missing).unlink()
    with pytest.raises(KeysError, match="missing") as e:
        load_identity(ks, "cf1")
    assert e.value.path == ks / missing


@pytest.mark.parametrize("name", ["ca", "CA", "../cf1", ""])
def test_only_identities_are_loaded(master, name):
    with pytest.raises(KeysError, match="not an identity"):
        load_identity(master[0], name)


def test_a_missing_directory_is_named(tmp_path):
    with pytest.raises(KeysError, match="no such key directory"):
        load_identity(tmp_path / "nowhere", "cf1")


def test_a_certificate_of_another_ca_is_refused(ks, master):
    shutil.copy2(master[1] / "cf1.pem", ks / "cf1.pem")
    shutil.copy2(master[1] / "cf1.key", ks / "cf1.key")
    with pytest.raises(KeysError, match=r"cf1\.pem: not signed by the CA in .*ca\.pem"):
        load_identity(ks, "cf1")


def test_a_key_that_does_not_match_its_certificate_is_refused(ks):
    shutil.copy2(ks / "cf2.key", ks / "cf1.key")
    with pytest.raises(KeysError, match=r"cf1\.key: this private key does not match .*cf1\.pem"):
        load_identity(ks, "cf1")


def test_a_certificate_under_another_name_is_refused(ks):
    shutil.copy2(ks / "cf2.pem", ks / "cf1.pem")
    shutil.copy2(ks / "cf2.key", ks / "cf1.key")
    with pytest.raises(KeysError, match="subject CN is 'cf2', expected 'cf1'"):
        load_identity(ks, "cf1")


def sign(ks, name, *, start, end, usage=ExtendedKeyUsageOID.CLIENT_AUTH):
    """A certificate signed by the key set's CA with any dates and usage (the test's forger)."""
    ca_key = serialization.load_pem_private_key((ks / "ca.key").read_bytes(), None)
    ca = cert(ks / "ca.pem")
    key = ec.generate_private_key(ec.SECP256R1())
    c = (
        x509.CertificateBuilder()
        .subject_name(x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, name)]))
        .issuer_name(ca.subject)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(start)
        .not_valid_after(end)
        .add_extension(x509.ExtendedKeyUsage([usage]), critical=False)
        .sign(ca_key, hashes.SHA256())
    )
    (ks / f"{name}.pem").write_bytes(c.public_bytes(serialization.Encoding.PEM))
    (ks / f"{name}.key").write_bytes(
        key.private_bytes(
            serialization.Encoding.PEM,
            serialization.PrivateFormat.PKCS8,
            serialization.NoEncryption(),
        )
    )


def test_an_expired_certificate_is_refused(ks):
    now = dt.datetime.now(dt.UTC)
    sign(ks, "cf1", start=now - dt.timedelta(days=10), end=now - dt.timedelta(days=1))
    with pytest.raises(KeysError, match=r"cf1\.pem: expired on \d{4}-\d\d-\d\d"):
        load_identity(ks, "cf1")


def test_a_certificate_not_yet_valid_is_refused(ks):
    now = dt.datetime.now(dt.UTC)
    sign(ks, "cf1", start=now + dt.timedelta(days=1), end=now + dt.timedelta(days=10))
    with pytest.raises(KeysError, match=r"not valid before .*check the clock"):
        load_identity(ks, "cf1")


def test_a_client_certificate_cannot_be_the_router(ks):
    now = dt.datetime.now(dt.UTC)
    sign(ks, "router", start=now, end=now + dt.timedelta(days=1))
    with pytest.raises(
        KeysError, match=r"router\.pem: extended key usage \['clientAuth'\] lacks serverAuth"
    ):
        load_identity(ks, "router")
    sign(
        ks, "cf1", start=now, end=now + dt.timedelta(days=1), usage=ExtendedKeyUsageOID.SERVER_AUTH
    )
    with pytest.raises(KeysError, match="lacks clientAuth: not a client certificate"):
        load_identity(ks, "cf1")


def test_garbage_and_encrypted_files_are_refused(ks):
    (ks / "cf1.pem").write_text("not a certificate")
    with pytest.raises(KeysError, match=r"cf1\.pem: not a PEM certificate"):
        load_identity(ks, "cf1")
    key = serialization.load_pem_private_key((ks / "cf2.key").read_bytes(), None)
    (ks / "cf2.key").write_bytes(
        key.private_bytes(
            serialization.Encoding.PEM,
            serialization.PrivateFormat.PKCS8,
            serialization.BestAvailableEncryption(b"secret"),
        )
    )
    with pytest.raises(KeysError, match="encrypted; Zenoh needs an unencrypted PEM key"):
        load_identity(ks, "cf2")


def test_a_leaf_certificate_in_place_of_the_ca_is_refused(ks):
    shutil.copy2(ks / "world.pem", ks / "ca.pem")
    with pytest.raises(KeysError, match=r"ca\.pem: not a CA certificate"):
        load_identity(ks, "cf1")


def test_a_stray_key_is_reported_by_load_keys(ks):
    shutil.copy2(ks / "cf1.key", ks / "cf9.key")
    with pytest.raises(KeysError, match=r"cf9\.key: key without its certificate cf9\.pem"):
        load_keys(ks)


def test_the_error_names_the_file_and_the_problem(ks):
    (ks / "cf1.key").unlink()
    with pytest.raises(KeysError) as e:
        load_identity(ks, "cf1")
    assert str(e.value) == f"{ks / 'cf1.key'}: missing (no such file)"
    assert e.value.problem == "missing (no such file)"
