"""`cell keys init`: a CA and one key and certificate per identity of the cell."""

from __future__ import annotations

import ipaddress
import json
import stat
from pathlib import Path

import pytest
import zenoh
from cryptography import x509
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID
from typer.testing import CliRunner

from cell.bus.acl import access_control
from cell.celldesc import cell_devices, load_cell
from cell.certificates import KeysError, issue
from cell.cli import app
from cell.protocol.access import grants, identities

CELL = load_cell()
NAMES = identities(cell_devices(CELL))


def _cert(path: Path) -> x509.Certificate:
    return x509.load_pem_x509_certificate(path.read_bytes())


def _mode(path: Path) -> int:
    return stat.S_IMODE(path.stat().st_mode)


def _common_name(cert: x509.Certificate) -> str:
    return str(cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)[0].value)


def test_issue_signs_one_certificate_per_identity_with_the_cell_ca(tmp_path: Path) -> None:
    written = issue(tmp_path, CELL.id, NAMES, router_hosts=["cell-router", "10.1.2.3"])
    assert written[:2] == [tmp_path / "ca.pem", tmp_path / "ca.key"]
    ca = _cert(tmp_path / "ca.pem")
    assert ca.extensions.get_extension_for_class(x509.BasicConstraints).value.ca is True
    ca_key = ca.public_key()
    assert isinstance(ca_key, ec.EllipticCurvePublicKey)
    for name in NAMES:
        cert = _cert(tmp_path / f"{name}.pem")
        assert _common_name(cert) == name
        assert cert.issuer == ca.subject
        cert.verify_directly_issued_by(ca)  # raises when the signature does not hold
        usage = cert.extensions.get_extension_for_class(x509.ExtendedKeyUsage).value
        assert ExtendedKeyUsageOID.CLIENT_AUTH in usage
        assert ExtendedKeyUsageOID.SERVER_AUTH in usage
        assert _mode(tmp_path / f"{name}.key") == 0o600
        assert _mode(tmp_path / f"{name}.pem") == 0o644
    assert _mode(tmp_path / "ca.key") == 0o600
    names = _cert(tmp_path / "router.pem").extensions.get_extension_for_class(
        x509.SubjectAlternativeName
    )
    assert "cell-router" in names.value.get_values_for_type(x509.DNSName)
    assert ipaddress.ip_address("10.1.2.3") in names.value.get_values_for_type(x509.IPAddress)


def test_issue_refuses_to_overwrite_without_force(tmp_path: Path) -> None:
    issue(tmp_path, CELL.id, ["controller"])
    before = (tmp_path / "controller.pem").read_bytes()
    with pytest.raises(KeysError, match=r"already holds keys .*--force"):
        issue(tmp_path, CELL.id, ["controller"])
    assert (tmp_path / "controller.pem").read_bytes() == before
    issue(tmp_path, CELL.id, ["controller"], force=True)
    assert (tmp_path / "controller.pem").read_bytes() != before
    with pytest.raises(KeysError, match="at least one day"):
        issue(tmp_path / "other", CELL.id, ["controller"], days=0)


def test_cell_keys_init_writes_the_keys_and_a_router_config(tmp_path: Path) -> None:
    out = tmp_path / "keys"
    runner = CliRunner()
    result = runner.invoke(
        app,
        ["keys", "init", "--out", str(out), "--router-host", "10.9.8.7", "--installed-at", "/k"],
        prog_name="cell",
    )
    assert result.exit_code == 0, result.output
    for name in NAMES:
        assert f"{name}.pem, {name}.key" in result.output
        assert (out / f"{name}.key").is_file()
    assert "ca.key" in result.output
    assert "keep it here" in result.output
    config = zenoh.Config.from_file(str(out / "router.json5"))
    tls = json.loads(config.get_json("transport/link/tls"))
    assert tls["listen_certificate"] == "/k/router.pem"
    assert tls["root_ca_certificate"] == "/k/ca.pem"
    assert tls["enable_mtls"] is True
    acl = json.loads(config.get_json("access_control"))
    expected = access_control(CELL.id, grants(CELL.id, cell_devices(CELL), simulation=False))
    assert [p["id"] for p in acl["policies"]] == [p["id"] for p in expected["policies"]]
    assert acl["default_permission"] == "deny"
    again = runner.invoke(app, ["keys", "init", "--out", str(out)], prog_name="cell")
    assert again.exit_code == 1
    assert "already holds keys" in again.output


def test_cell_keys_init_reports_a_bad_cell_description(tmp_path: Path) -> None:
    result = CliRunner().invoke(
        app, ["keys", "init", "--out", str(tmp_path), "--cell", "nope.toml"], prog_name="cell"
    )
    assert result.exit_code == 2
    assert "nope.toml: no such cell description file" in result.output
