"""Certificates for one run's TLS links: a CA made for the run, and one certificate per node.

`foresight launch --tls` makes them under runs/<run>/secrets/tls/ (private keys mode 0600):
the router's certificate names 127.0.0.1 and localhost (the nodes check it: Zenoh's
`verify_name_on_connect` stays on), every other node's is a client certificate whose common
name is its user name (foresight/bus/auth.py), so the router can require one (mutual TLS). The
CA's key signs them and is then thrown away: nothing can sign another one for this run.

Uses the `cryptography` package (pure data in, PEM files out); foresight.bus.config turns the
paths into Zenoh's `transport/link/tls` settings.
"""

from __future__ import annotations

import datetime
import ipaddress
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

from .auth import write_private

__all__ = ["ROUTER", "RunCertificates", "make_certificates"]

ROUTER = "router"
_DAYS = 7  # a run's certificates are good for a week: nothing outlives a run by much


@dataclass(frozen=True)
class RunCertificates:
    """Where the PEM files of a run are: ca.pem, and <name>.pem / <name>.key per node."""

    directory: Path

    @property
    def ca(self) -> Path:
        """The run's CA certificate."""
        return self.directory / "ca.pem"

    def cert(self, name: str) -> Path:
        """Node `name`'s certificate."""
        return self.directory / f"{name}.pem"

    def key(self, name: str) -> Path:
        """Node `name`'s private key (mode 0600)."""
        return self.directory / f"{name}.key"

    def files(self, name: str) -> tuple[str, str, str]:
        """(CA, certificate, key) of node `name`: BusConfig's tls_ca, tls_cert, tls_key."""
        return str(self.ca), str(self.cert(name)), str(self.key(name))


def _name(cn: str) -> x509.Name:
    return x509.Name([x509.NameAttribute(NameOID.ORGANIZATION_NAME, "foresight run"),
                      x509.NameAttribute(NameOID.COMMON_NAME, cn)])


def _pem_key(key: ec.EllipticCurvePrivateKey) -> str:
    return key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                             serialization.NoEncryption()).decode()


def make_certificates(directory: Path, names: Iterable[str], run: str = "") -> RunCertificates:
    """A fresh CA and a certificate for the router and for each of `names` (client certificates
    with that common name), written under `directory` (mode 0700)."""
    out = RunCertificates(Path(directory))
    out.directory.mkdir(mode=0o700, parents=True, exist_ok=True)
    now = datetime.datetime.now(datetime.UTC)
    start, end = now - datetime.timedelta(minutes=5), now + datetime.timedelta(days=_DAYS)
    ca_key = ec.generate_private_key(ec.SECP256R1())
    ca_name = _name(f"foresight CA {run}".strip())
    ca = (x509.CertificateBuilder().subject_name(ca_name).issuer_name(ca_name).public_key(ca_key.public_key())
          .serial_number(x509.random_serial_number()).not_valid_before(start).not_valid_after(end)
          .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
          .add_extension(x509.KeyUsage(digital_signature=True, key_cert_sign=True, crl_sign=True,
                                       content_commitment=False, key_encipherment=False, data_encipherment=False,
                                       key_agreement=False, encipher_only=False, decipher_only=False), critical=True)
          .sign(ca_key, hashes.SHA256()))
    out.ca.write_bytes(ca.public_bytes(serialization.Encoding.PEM))
    for name in [ROUTER, *names]:
        key = ec.generate_private_key(ec.SECP256R1())
        b = (x509.CertificateBuilder().subject_name(_name(name)).issuer_name(ca_name).public_key(key.public_key())
             .serial_number(x509.random_serial_number()).not_valid_before(start).not_valid_after(end)
             .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True))
        if name == ROUTER:
            b = b.add_extension(x509.SubjectAlternativeName([x509.IPAddress(ipaddress.ip_address("127.0.0.1")),
                                                             x509.DNSName("localhost")]), critical=False)
            usage = [ExtendedKeyUsageOID.SERVER_AUTH]
        else:
            b = b.add_extension(x509.SubjectAlternativeName([x509.DNSName(name)]), critical=False)
            usage = [ExtendedKeyUsageOID.CLIENT_AUTH]
        cert = b.add_extension(x509.ExtendedKeyUsage(usage), critical=False).sign(ca_key, hashes.SHA256())
        out.cert(name).write_bytes(cert.public_bytes(serialization.Encoding.PEM))
        write_private(out.key(name), _pem_key(key))
    return out
