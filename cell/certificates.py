"""The keys of a cell: a CA, and a private key and certificate per identity (mutual TLS).

`issue` writes, into one directory:

- ``ca.pem`` (0644), the cell's certificate authority, which every host needs, and
  ``ca.key`` (0600), which signs the others and stays off the cell's hosts;
- ``<identity>.pem`` (0644) and ``<identity>.key`` (0600) for the router, the
  controller, the dashboard and every device of the cell description (``tracker-t1``,
  ``robot-r1``, ``plc-p1``, ``module-<id>``: `cell.protocol.access.identity`). The
  certificate's common name is the identity: the router's access control matches it.

Keys are ECDSA P-256, certificates X.509 v3 signed with SHA-256 (what rustls, under zenoh,
verifies). The router's certificate also names the hosts clients connect to (``hosts``),
since a client checks the router's name.
"""

from __future__ import annotations

import datetime
import ipaddress
import os
from collections.abc import Iterable, Sequence
from pathlib import Path

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

from cell.bus.config import key_files
from cell.protocol.access import ROUTER

__all__ = ["CA", "DEFAULT_DAYS", "DEFAULT_ROUTER_HOSTS", "KeysError", "issue"]

CA = "ca"
DEFAULT_DAYS = 825  # the longest life browsers accept for a leaf; a cell renews by re-running
DEFAULT_ROUTER_HOSTS = ("localhost", "127.0.0.1")
PUBLIC_MODE = 0o644
PRIVATE_MODE = 0o600


class KeysError(ValueError):
    """A keys directory that cannot be written or used; the message says what to do."""


def _name(common_name: str) -> x509.Name:
    return x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, common_name)])


def _alt_names(names: Iterable[str]) -> list[x509.GeneralName]:
    out: list[x509.GeneralName] = []
    for name in dict.fromkeys(names):
        try:
            out.append(x509.IPAddress(ipaddress.ip_address(name)))
        except ValueError:
            out.append(x509.DNSName(name))
    return out


def _pem_key(key: ec.EllipticCurvePrivateKey) -> bytes:
    return key.private_bytes(
        serialization.Encoding.PEM,
        serialization.PrivateFormat.PKCS8,
        serialization.NoEncryption(),
    )


def _write(path: Path, data: bytes, mode: int) -> None:
    """Write with ``mode`` from the start (a private key is never readable by others)."""
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, mode)
    with os.fdopen(fd, "wb") as file:
        file.write(data)
    os.chmod(path, mode)  # O_CREAT's mode is masked by the umask; an old file kept its own


def _certificate(
    subject: str,
    public_key: ec.EllipticCurvePublicKey,
    issuer: str,
    signer: ec.EllipticCurvePrivateKey,
    days: int,
    now: datetime.datetime,
    *,
    ca: bool,
    alt_names: Sequence[str] = (),
) -> x509.Certificate:
    builder = (
        x509.CertificateBuilder()
        .subject_name(_name(subject))
        .issuer_name(_name(issuer))
        .public_key(public_key)
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - datetime.timedelta(minutes=5))  # clocks of hosts differ a little
        .not_valid_after(now + datetime.timedelta(days=days))
        .add_extension(x509.BasicConstraints(ca=ca, path_length=0 if ca else None), critical=True)
        .add_extension(x509.SubjectKeyIdentifier.from_public_key(public_key), critical=False)
    )
    if ca:
        usage = x509.KeyUsage(
            digital_signature=True,
            key_cert_sign=True,
            crl_sign=True,
            content_commitment=False,
            key_encipherment=False,
            data_encipherment=False,
            key_agreement=False,
            encipher_only=False,
            decipher_only=False,
        )
        builder = builder.add_extension(usage, critical=True)
    else:
        usage = x509.KeyUsage(
            digital_signature=True,
            key_cert_sign=False,
            crl_sign=False,
            content_commitment=False,
            key_encipherment=False,
            data_encipherment=False,
            key_agreement=True,
            encipher_only=False,
            decipher_only=False,
        )
        eku = x509.ExtendedKeyUsage(
            [ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH]
        )
        builder = (
            builder.add_extension(usage, critical=True)
            .add_extension(eku, critical=False)
            .add_extension(
                x509.SubjectAlternativeName(_alt_names([subject, *alt_names])), critical=False
            )
            .add_extension(
                x509.AuthorityKeyIdentifier.from_issuer_public_key(signer.public_key()),
                critical=False,
            )
        )
    return builder.sign(signer, hashes.SHA256())


def issue(
    directory: Path,
    cell_id: str,
    names: Sequence[str],
    *,
    router_hosts: Sequence[str] = DEFAULT_ROUTER_HOSTS,
    days: int = DEFAULT_DAYS,
    force: bool = False,
    now: datetime.datetime | None = None,
) -> list[Path]:
    """Create the CA and a key and certificate for each of ``names`` in ``directory``.

    Refuses (`KeysError`) to overwrite any existing file unless ``force``: new keys
    lock out every host that still has the old ones. Returns the files written, the CA
    first. ``router_hosts`` are the names and addresses clients reach the router by.
    """
    if days < 1:
        raise KeysError(f"certificates must be valid for at least one day, not {days}")
    if not names:
        raise KeysError("no identity to issue a certificate for")
    if CA in names:
        raise KeysError(f"{CA!r} is the authority's file name, not an identity")
    paths = [directory / f"{CA}.pem", directory / f"{CA}.key"]
    for name in names:
        files = key_files(directory, name)
        paths += [files.certificate, files.private_key]
    existing = [str(p) for p in paths if p.exists()]
    if existing and not force:
        raise KeysError(
            f"{directory} already holds keys ({', '.join(existing[:3])}"
            f"{', ...' if len(existing) > 3 else ''}): new keys lock out every host that has "
            "the old ones; pass --force to replace them, or choose another --out"
        )
    try:
        directory.mkdir(parents=True, exist_ok=True)
        os.chmod(directory, 0o755)
    except OSError as exc:
        raise KeysError(f"cannot create the keys directory {directory}: {exc}") from None
    now = now or datetime.datetime.now(datetime.UTC)
    ca_name = f"cell {cell_id} CA"
    ca_key = ec.generate_private_key(ec.SECP256R1())
    ca_cert = _certificate(ca_name, ca_key.public_key(), ca_name, ca_key, days, now, ca=True)
    written: list[Path] = []
    try:
        _write(paths[0], ca_cert.public_bytes(serialization.Encoding.PEM), PUBLIC_MODE)
        _write(paths[1], _pem_key(ca_key), PRIVATE_MODE)
        written += paths[:2]
        for name in names:
            key = ec.generate_private_key(ec.SECP256R1())
            alt = router_hosts if name == ROUTER else ()
            cert = _certificate(
                name, key.public_key(), ca_name, ca_key, days, now, ca=False, alt_names=alt
            )
            files = key_files(directory, name)
            _write(files.certificate, cert.public_bytes(serialization.Encoding.PEM), PUBLIC_MODE)
            _write(files.private_key, _pem_key(key), PRIVATE_MODE)
            written += [files.certificate, files.private_key]
    except OSError as exc:
        raise KeysError(f"cannot write the keys into {directory}: {exc}") from None
    return written
