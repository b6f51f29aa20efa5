"""The key set of a secure bus: one CA and a certificate and private key per identity.

    DIR/ca.pem  DIR/ca.key                 the CA (ca.key stays on the machine that issues)
    DIR/router.pem  DIR/router.key         the router's TLS server certificate
    DIR/coordinator.pem  .key              the operator CLI (the only identity that sends commands)
    DIR/world.pem  .key                    the world process
    DIR/deploy.pem  .key                   the Crazyflie bridge
    DIR/<agent id>.pem  .key               one per agent (cf1, cf2, ...)

Every certificate's subject CN is its identity: the router's access control
(`runtime.security.acl_rules`) matches clients on that CN. Keys are ECDSA P-256, PKCS#8
PEM, unencrypted (Zenoh cannot read a passphrase), mode 0600 in a 0700 directory.

**The router has its own identity, ``router``.** The router runs inside the coordinator's
process (`coordinator bus`, `coordinator launch`), but its certificate is the only *server*
certificate: it alone carries subject alternative names (``IP:127.0.0.1``, ``DNS:localhost`` and
the ``hosts`` given to `init_keys`) and the extended key usage *serverAuth* only. The client
certificates carry no SAN and *clientAuth* only. So a stolen agent key cannot be used to pose
as the router (clients check the router's name and usage), and the router's key cannot be used
to join as a client (the router checks the usage, and ``router`` is in no ACL subject, so it
could do nothing anyway). Processes on the router host need nothing more than their own client
identity; the router host's name or address goes into the router certificate with ``hosts``.

Copy to each machine only ``ca.pem`` and that machine's own ``NAME.pem`` and ``NAME.key``;
``ca.key`` never leaves the machine where `init_keys` ran.

Needs the ``cryptography`` package (>= 42).
"""

from __future__ import annotations

import datetime as dt
import ipaddress
import os
import re
import stat
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from bus_schemas.ids import InvalidAgentIdError, validate_agent_id

try:  # optional dependency: a clear error when it is needed, not when this module is imported
    from cryptography import x509
    from cryptography.exceptions import InvalidSignature
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID
except ImportError:  # pragma: no cover - exercised only without the package
    x509 = None  # type: ignore[assignment]

CA = "ca"
ROUTER = "router"
COORDINATOR = "coordinator"
WORLD = "world"
DEPLOY = "deploy"
SERVICES = (COORDINATOR, WORLD, DEPLOY)
"""The client identities that are not agents."""
RESERVED = frozenset({CA, ROUTER, *SERVICES})
"""Names an agent id may not take (compared case-insensitively: the files must not collide)."""
DEFAULT_HOSTS = ("127.0.0.1", "localhost")
"""Always in the router certificate's SAN."""

_DNS_LABEL = re.compile(r"^(?!-)[A-Za-z0-9-]{1,63}(?<!-)$")


class KeysError(Exception):
    """A key set file is missing or wrong. ``path`` is the file, ``problem`` says what is wrong."""

    def __init__(self, path: Path | str, problem: str) -> None:
        self.path = Path(path)
        self.problem = problem
        super().__init__(f"{self.path}: {problem}")


@dataclass(frozen=True)
class Identity:
    """The checked files of one identity: the CA certificate, its certificate and its key."""

    name: str
    ca: Path
    cert: Path
    key: Path
    not_after: dt.datetime


@dataclass(frozen=True)
class KeySet:
    """A checked key set: the CA and every identity found in ``dir``."""

    dir: Path
    ca: Path
    ca_key: Path
    identities: dict[str, Identity] = field(default_factory=dict)

    @property
    def agents(self) -> list[str]:
        """The agent ids that have a certificate, sorted (what the router's ACL must list)."""
        return sorted(n for n in self.identities if n not in RESERVED)

    def identity(self, name: str) -> Identity:
        try:
            return self.identities[name]
        except KeyError:
            raise KeysError(self.dir / f"{name}.pem", "no such identity in the key set") from None


# --- public API ---------------------------------------------------------------------------------


def init_keys(
    dir: Path | str,
    agents: Sequence[str],
    *,
    hosts: Sequence[str] = (),
    days: int = 365,
    force: bool = False,
) -> KeySet:
    """Create a CA and the certificates of ``router``, ``coordinator``, ``world``, ``deploy`` and
    every agent in ``dir``.

    Args:
        agents: agent ids (`bus_schemas.ids.validate_agent_id`; not a reserved name).
        hosts: extra names or IP addresses under which clients reach the router (its SAN always
            has 127.0.0.1 and localhost).
        days: validity of every certificate (the CA's too).
        force: replace an existing key set (a new CA: every old certificate stops working).

    Raises:
        KeysError: a key set exists and ``force`` is false, or an argument is invalid.
    """
    _need_crypto()
    root = Path(dir)
    ids = _check_agents(root, agents)
    sans = _parse_hosts(root, hosts)
    days = _check_days(root, days)
    _prepare_dir(root)
    existing = sorted(p.name for pat in ("*.pem", "*.key") for p in root.glob(pat))
    if existing and not force:
        shown = ", ".join(existing[:4]) + (", ..." if len(existing) > 4 else "")
        raise KeysError(
            root,
            f"a key set already exists ({shown}); pass force=True to replace it (a new CA: "
            "every issued certificate stops working) or use add_agents",
        )
    for p in existing:
        (root / p).unlink()
    ca_key = ec.generate_private_key(ec.SECP256R1())
    ca_cert = _make_ca(ca_key, days)
    _write_key(root / f"{CA}.key", ca_key)
    _write_cert(root / f"{CA}.pem", ca_cert)
    _issue(root, ROUTER, ca_key, ca_cert, days, server_sans=sans)
    for name in (*SERVICES, *ids):
        _issue(root, name, ca_key, ca_cert, days)
    return load_keys(root)


def add_agents(
    dir: Path | str, agents: Sequence[str], *, days: int = 365, force: bool = False
) -> KeySet:
    """Issue certificates for more agents with the existing CA of ``dir``.

    The router reads its ACL when it opens: restart it with the new agent list.

    Raises:
        KeysError: the CA is missing or broken, an agent already has a certificate (unless
            ``force``, which re-issues it), or an agent id is invalid.
    """
    _need_crypto()
    root = Path(dir)
    ids = _check_agents(root, agents)
    days = _check_days(root, days)
    ca_key, ca_cert = _load_ca_for_signing(root)
    if not force:
        for name in ids:
            if (root / f"{name}.pem").exists() or (root / f"{name}.key").exists():
                raise KeysError(
                    root / f"{name}.pem",
                    f"agent {name!r} already has a certificate; pass force=True to re-issue it",
                )
    for name in ids:
        _issue(root, name, ca_key, ca_cert, days)
    return load_keys(root)


def issue(dir: Path | str, name: str, *, hosts: Sequence[str] = (), days: int = 365) -> Identity:
    """(Re-)issue one identity's certificate and key with the existing CA, e.g. the router's with
    new ``hosts``, or one that expired. The old files of ``name`` are replaced.

    Raises:
        KeysError: the CA is missing or broken, ``name`` is not an identity, or ``hosts`` is given
            for a client identity.
    """
    _need_crypto()
    root = Path(dir)
    if name not in (ROUTER, *SERVICES):
        _check_agents(root, [name])
    if hosts and name != ROUTER:
        raise KeysError(root / f"{name}.pem", f"hosts {list(hosts)} given for a client identity")
    sans = _parse_hosts(root, hosts) if name == ROUTER else None
    days = _check_days(root, days)
    ca_key, ca_cert = _load_ca_for_signing(root)
    _issue(root, name, ca_key, ca_cert, days, server_sans=sans)
    return load_identity(root, name)


def load_identity(dir: Path | str, name: str) -> Identity:
    """The paths of ``name``'s files after checking them: all present, the key readable by its
    owner only, the CA a valid CA certificate, the certificate signed by that CA, currently
    valid, with CN ``name`` and the right usage (server for ``router``, client otherwise), and
    the key the certificate's key. Needs ``ca.pem``, ``NAME.pem`` and ``NAME.key`` only.

    Raises:
        KeysError: naming the file and what is wrong with it.
    """
    _need_crypto()
    root = Path(dir)
    if not root.is_dir():
        raise KeysError(root, "no such key directory (create one with init_keys)")
    if not isinstance(name, str) or name.lower() == CA:
        raise KeysError(root / f"{name}.pem", f"{name!r} is not an identity (the CA is 'ca')")
    if name not in RESERVED:
        try:
            validate_agent_id(name)
        except InvalidAgentIdError as e:
            raise KeysError(root / f"{name}.pem", f"not an identity: {e}") from None
    ca_path, cert_path, key_path = root / f"{CA}.pem", root / f"{name}.pem", root / f"{name}.key"
    ca_cert = _read_cert(ca_path)
    _check_ca(ca_path, ca_cert)
    cert = _read_cert(cert_path)
    _check_signed(cert_path, cert, ca_path, ca_cert)
    _check_validity(cert_path, cert)
    cn = _common_name(cert)
    if cn != name:
        raise KeysError(cert_path, f"subject CN is {cn!r}, expected {name!r}")
    _check_usage(cert_path, cert, server=name == ROUTER)
    key = _read_key(key_path)
    if _spki(key.public_key()) != _spki(cert.public_key()):
        raise KeysError(key_path, f"this private key does not match the certificate {cert_path}")
    return Identity(name, ca_path, cert_path, key_path, cert.not_valid_after_utc)


def load_keys(dir: Path | str) -> KeySet:
    """Check every identity in ``dir`` (`load_identity`) and the CA key, if present.

    Raises:
        KeysError: the first problem found.
    """
    _need_crypto()
    root = Path(dir)
    if not root.is_dir():
        raise KeysError(root, "no such key directory (create one with init_keys)")
    names = sorted(p.stem for p in root.glob("*.pem") if p.stem != CA)
    ids = {name: load_identity(root, name) for name in names}
    for p in root.glob("*.key"):
        if not (root / f"{p.stem}.pem").exists():
            raise KeysError(p, f"key without its certificate {p.stem}.pem")
    ca_key = root / f"{CA}.key"
    if ca_key.exists():
        _load_ca_for_signing(root)
    return KeySet(root, root / f"{CA}.pem", ca_key, ids)


# --- checks -------------------------------------------------------------------------------------


def _need_crypto() -> None:
    if x509 is None:
        raise ImportError(
            "coordinator.certificates needs the 'cryptography' package: "
            "pip install 'cryptography>=42'"
        )


def _check_agents(root: Path, agents: Iterable[str]) -> list[str]:
    if isinstance(agents, str):
        raise KeysError(root, f"agents must be a list of ids, got the string {agents!r}")
    out: list[str] = []
    seen: dict[str, str] = {}
    for a in agents:
        try:
            validate_agent_id(a)
        except InvalidAgentIdError as e:
            raise KeysError(root / f"{a}.pem", str(e)) from None
        low = a.lower()
        if low in RESERVED:
            raise KeysError(
                root / f"{a}.pem",
                f"agent id {a!r} is reserved ({', '.join(sorted(RESERVED))}): it would take that "
                "identity's certificate or rights",
            )
        if low in seen:
            raise KeysError(
                root / f"{a}.pem",
                f"agent id {a!r} given twice (or as {seen[low]!r}: file names differ only in case)",
            )
        seen[low] = a
        out.append(a)
    return out


def _check_days(root: Path, days: int) -> int:
    if isinstance(days, bool) or not isinstance(days, int) or not 1 <= days <= 36500:
        raise KeysError(root, f"days must be an integer from 1 to 36500, got {days!r}")
    return days


def _parse_hosts(root: Path, hosts: Sequence[str]) -> list[x509.GeneralName]:
    if isinstance(hosts, str):
        raise KeysError(
            root, f"hosts must be a list of names or addresses, got the string {hosts!r}"
        )
    names: list[x509.GeneralName] = []
    seen: set[str] = set()
    for h in (*DEFAULT_HOSTS, *hosts):
        text = str(h).strip()
        try:
            ip = ipaddress.ip_address(text.strip("[]"))
        except ValueError:
            labels = text.rstrip(".").split(".")
            if not text or not all(_DNS_LABEL.match(label) for label in labels):
                raise KeysError(
                    root / f"{ROUTER}.pem",
                    f"host {h!r} is neither an IP address nor a DNS name (letters, digits, '-', "
                    "dots; no wildcards)",
                ) from None
            key, gn = text.lower().rstrip("."), x509.DNSName(text.lower().rstrip("."))
        else:
            key, gn = str(ip), x509.IPAddress(ip)
        if key not in seen:
            seen.add(key)
            names.append(gn)
    return names


def _prepare_dir(root: Path) -> None:
    if root.exists() and not root.is_dir():
        raise KeysError(root, "exists and is not a directory")
    created = not root.exists()
    root.mkdir(parents=True, exist_ok=True)
    mode = stat.S_IMODE(root.stat().st_mode)
    if mode & 0o077:
        if created or not any(root.iterdir()):
            root.chmod(0o700)
        else:
            raise KeysError(
                root,
                f"directory permissions {mode:04o} let group/others in, and it holds other files; "
                "chmod 700 it or choose a new directory",
            )


def _check_private(path: Path) -> None:
    if not path.is_file():
        raise KeysError(path, "missing (no such file)")
    mode = stat.S_IMODE(path.stat().st_mode)
    if mode & 0o077:
        raise KeysError(
            path,
            f"permissions {mode:04o} are too open: group/others can access this private key "
            f"(run: chmod 600 {path})",
        )


def _read_cert(path: Path) -> x509.Certificate:
    if not path.is_file():
        raise KeysError(path, "missing (no such file)")
    try:
        return x509.load_pem_x509_certificate(path.read_bytes())
    except ValueError as e:
        raise KeysError(path, f"not a PEM certificate ({e})") from None


def _read_key(path: Path) -> ec.EllipticCurvePrivateKey:
    _check_private(path)
    try:
        key = serialization.load_pem_private_key(path.read_bytes(), password=None)
    except TypeError:
        raise KeysError(path, "the key is encrypted; Zenoh needs an unencrypted PEM key") from None
    except ValueError as e:
        raise KeysError(path, f"not a PEM private key ({e})") from None
    return key  # type: ignore[return-value]


def _check_ca(path: Path, cert: x509.Certificate) -> None:
    try:
        bc = cert.extensions.get_extension_for_class(x509.BasicConstraints).value
    except x509.ExtensionNotFound:
        bc = None
    if bc is None or not bc.ca:
        raise KeysError(path, "not a CA certificate (no BasicConstraints CA:TRUE)")
    try:
        cert.verify_directly_issued_by(cert)
    except (ValueError, TypeError, InvalidSignature):
        raise KeysError(path, "the CA certificate is not self-signed") from None
    _check_validity(path, cert)


def _check_signed(
    path: Path, cert: x509.Certificate, ca_path: Path, ca_cert: x509.Certificate
) -> None:
    try:
        cert.verify_directly_issued_by(ca_cert)
    except (ValueError, TypeError, InvalidSignature):
        raise KeysError(
            path,
            f"not signed by the CA in {ca_path} (issuer {cert.issuer.rfc4514_string()!r}, "
            f"CA {ca_cert.subject.rfc4514_string()!r}): it comes from another key set",
        ) from None


def _check_validity(path: Path, cert: x509.Certificate) -> None:
    now = dt.datetime.now(dt.UTC)
    if cert.not_valid_after_utc <= now:
        raise KeysError(
            path, f"expired on {cert.not_valid_after_utc:%Y-%m-%d %H:%M} UTC; issue a new one"
        )
    if cert.not_valid_before_utc > now:
        raise KeysError(
            path,
            f"not valid before {cert.not_valid_before_utc:%Y-%m-%d %H:%M} UTC (check the clock)",
        )


def _common_name(cert: x509.Certificate) -> str | None:
    attrs = cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)
    return str(attrs[0].value) if attrs else None


def _check_usage(path: Path, cert: x509.Certificate, *, server: bool) -> None:
    want = ExtendedKeyUsageOID.SERVER_AUTH if server else ExtendedKeyUsageOID.CLIENT_AUTH
    try:
        eku = list(cert.extensions.get_extension_for_class(x509.ExtendedKeyUsage).value)
    except x509.ExtensionNotFound:
        eku = []
    if want not in eku:
        names = [_USAGE.get(u, u.dotted_string) for u in eku]
        raise KeysError(
            path,
            f"extended key usage {names} lacks {_USAGE[want]}: not a "
            f"{'server (router)' if server else 'client'} certificate",
        )


_USAGE = (
    {ExtendedKeyUsageOID.SERVER_AUTH: "serverAuth", ExtendedKeyUsageOID.CLIENT_AUTH: "clientAuth"}
    if x509 is not None
    else {}
)


def _spki(public_key) -> bytes:
    return public_key.public_bytes(
        serialization.Encoding.DER, serialization.PublicFormat.SubjectPublicKeyInfo
    )


def _load_ca_for_signing(root: Path) -> tuple[ec.EllipticCurvePrivateKey, x509.Certificate]:
    if not root.is_dir():
        raise KeysError(root, "no such key directory (create one with init_keys)")
    ca_path, key_path = root / f"{CA}.pem", root / f"{CA}.key"
    ca_cert = _read_cert(ca_path)
    _check_ca(ca_path, ca_cert)
    ca_key = _read_key(key_path)
    if _spki(ca_key.public_key()) != _spki(ca_cert.public_key()):
        raise KeysError(key_path, f"this private key does not match the CA certificate {ca_path}")
    return ca_key, ca_cert


# --- issuing ------------------------------------------------------------------------------------


def _validity(
    builder: x509.CertificateBuilder, days: int, cap: dt.datetime | None = None
) -> x509.CertificateBuilder:
    """From an hour ago (clocks a little behind the issuer's) for ``days``, never past ``cap``
    (a certificate that outlives its CA is refused anyway)."""
    now = dt.datetime.now(dt.UTC)
    end = now + dt.timedelta(days=days)
    if cap is not None:
        end = min(end, cap)
    return builder.not_valid_before(now - dt.timedelta(hours=1)).not_valid_after(end)


def _make_ca(key: ec.EllipticCurvePrivateKey, days: int) -> x509.Certificate:
    name = x509.Name(
        [
            x509.NameAttribute(NameOID.COMMON_NAME, "ibr bus CA"),
            x509.NameAttribute(NameOID.SERIAL_NUMBER, f"{x509.random_serial_number():x}"[:32]),
        ]
    )
    b = (
        x509.CertificateBuilder()
        .subject_name(name)
        .issuer_name(name)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
        .add_extension(
            x509.KeyUsage(
                digital_signature=True,
                content_commitment=False,
                key_encipherment=False,
                data_encipherment=False,
                key_agreement=False,
                key_cert_sign=True,
                crl_sign=True,
                encipher_only=False,
                decipher_only=False,
            ),
            critical=True,
        )
        .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()), critical=False)
    )
    return _validity(b, days).sign(key, hashes.SHA256())


def _issue(
    root: Path,
    name: str,
    ca_key: ec.EllipticCurvePrivateKey,
    ca_cert: x509.Certificate,
    days: int,
    *,
    server_sans: list[x509.GeneralName] | None = None,
) -> None:
    key = ec.generate_private_key(ec.SECP256R1())
    server = name == ROUTER
    usage = ExtendedKeyUsageOID.SERVER_AUTH if server else ExtendedKeyUsageOID.CLIENT_AUTH
    b = (
        x509.CertificateBuilder()
        .subject_name(x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, name)]))
        .issuer_name(ca_cert.subject)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
        .add_extension(
            x509.KeyUsage(
                digital_signature=True,
                content_commitment=False,
                key_encipherment=False,
                data_encipherment=False,
                key_agreement=False,
                key_cert_sign=False,
                crl_sign=False,
                encipher_only=False,
                decipher_only=False,
            ),
            critical=True,
        )
        .add_extension(x509.ExtendedKeyUsage([usage]), critical=False)
        .add_extension(
            x509.AuthorityKeyIdentifier.from_issuer_public_key(ca_key.public_key()), critical=False
        )
    )
    if server:
        b = b.add_extension(
            x509.SubjectAlternativeName(server_sans or _parse_hosts(root, ())), critical=False
        )
    cert = _validity(b, days, ca_cert.not_valid_after_utc).sign(ca_key, hashes.SHA256())
    _write_key(root / f"{name}.key", key)
    _write_cert(root / f"{name}.pem", cert)


def _write_key(path: Path, key: ec.EllipticCurvePrivateKey) -> None:
    data = key.private_bytes(
        serialization.Encoding.PEM,
        serialization.PrivateFormat.PKCS8,
        serialization.NoEncryption(),
    )
    _write(path, data, 0o600)


def _write_cert(path: Path, cert: x509.Certificate) -> None:
    _write(path, cert.public_bytes(serialization.Encoding.PEM), 0o644)


def _write(path: Path, data: bytes, mode: int) -> None:
    """Write through a temporary file created with ``mode`` (never wider), then rename."""
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.unlink(missing_ok=True)
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, mode)
    os.fchmod(fd, mode)  # the umask may have narrowed it; never widen beyond ``mode``
    with os.fdopen(fd, "wb") as f:
        f.write(data)
    os.replace(tmp, path)
