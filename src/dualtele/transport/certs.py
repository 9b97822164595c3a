"""Certificates for `transport.security: mtls`: one CA per installation, one certificate per node.

`make_certs(DIR)` writes `ca.pem` (the CA's certificate; public), `ca.key` (the CA's private
key: keep it off the nodes' machines, it is needed only to make new certificates), and per
node `<node>.pem` / `<node>.key`, common name = the node (m1, m2, slave): the name the access
rules of docs/security.md bind to that node's keys. Copy to each machine `ca.pem` and that
machine's node pair only. Keys are ECDSA P-256; made with the `cryptography` library.
"""

from __future__ import annotations

import datetime
import os
from pathlib import Path

from dualtele.config import ConfigError
from dualtele.topology import NODES



def _write(path: Path, data: bytes, private: bool) -> None:
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600 if private else 0o644)
    with os.fdopen(fd, "wb") as fh:
        fh.write(data)


def make_certs(out: Path, days: int = 365, nodes=NODES, overwrite: bool = False) -> list[Path]:
    """Write a CA and one certificate per node into `out`; returns the files written."""
    out = Path(out)
    names = ["ca.pem", "ca.key"] + [f"{n}.{s}" for n in nodes for s in ("pem", "key")]
    clash = [n for n in names if (out / n).exists()]
    if clash and not overwrite:
        raise FileExistsError(f"{out}: already holds {clash[0]}; pass --overwrite to replace the certificates")
    out.mkdir(parents=True, exist_ok=True, mode=0o700)
    pems = cert_pems(days, nodes)
    for n in names:
        _write(out / n, pems[n], private=n.endswith(".key"))
    return [out / n for n in names]


def cert_pems(days: int = 365, nodes=NODES) -> dict[str, bytes]:
    """A CA and one certificate per node, in memory: file name -> PEM bytes (`launch` hands
    each node its own pair through a pipe: nothing on disk)."""
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

    now = datetime.datetime.now(datetime.timezone.utc)
    start, end = now - datetime.timedelta(minutes=5), now + datetime.timedelta(days=days)

    def name(cn: str) -> x509.Name:
        return x509.Name([x509.NameAttribute(NameOID.ORGANIZATION_NAME, "dualtele"),
                          x509.NameAttribute(NameOID.COMMON_NAME, cn)])

    def pem_key(k) -> bytes:
        return k.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                               serialization.NoEncryption())

    ca_key = ec.generate_private_key(ec.SECP256R1())
    ca = (x509.CertificateBuilder().subject_name(name("dualtele CA")).issuer_name(name("dualtele CA"))
          .public_key(ca_key.public_key()).serial_number(x509.random_serial_number())
          .not_valid_before(start).not_valid_after(end)
          .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
          .add_extension(x509.KeyUsage(digital_signature=True, key_cert_sign=True, crl_sign=True,
                                       content_commitment=False, key_encipherment=False, data_encipherment=False,
                                       key_agreement=False, encipher_only=False, decipher_only=False), critical=True)
          .add_extension(x509.SubjectKeyIdentifier.from_public_key(ca_key.public_key()), critical=False)
          .sign(ca_key, hashes.SHA256()))
    pems = {"ca.pem": ca.public_bytes(serialization.Encoding.PEM), "ca.key": pem_key(ca_key)}
    for n in nodes:
        k = ec.generate_private_key(ec.SECP256R1())
        c = (x509.CertificateBuilder().subject_name(name(n)).issuer_name(ca.subject).public_key(k.public_key())
             .serial_number(x509.random_serial_number()).not_valid_before(start).not_valid_after(end)
             .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
             # rustls wants a subject alternative name; addresses are not checked (see security.py)
             .add_extension(x509.SubjectAlternativeName([x509.DNSName(f"{n}.dualtele")]), critical=False)
             .add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH]),
                            critical=False)
             .add_extension(x509.AuthorityKeyIdentifier.from_issuer_public_key(ca_key.public_key()), critical=False)
             .sign(ca_key, hashes.SHA256()))
        pems[f"{n}.pem"] = c.public_bytes(serialization.Encoding.PEM)
        pems[f"{n}.key"] = pem_key(k)
    return pems


def check_node_certs(certs: Path, node: str) -> tuple[Path, Path, Path]:
    """The CA certificate, the node's certificate and key in `certs`, checked: present, the key
    private to its owner, the certificate valid now and issued to `node`."""
    certs = Path(certs)
    ca, crt, key = certs / "ca.pem", certs / f"{node}.pem", certs / f"{node}.key"
    for p in (ca, crt, key):
        if not p.is_file():
            raise ConfigError(f"transport.certs: {p}: missing (make the files with `dualtele certs make {certs}`)")
    if key.stat().st_mode & 0o077:
        raise ConfigError(f"transport.certs: {key}: readable by other users; `chmod 600 {key}`")
    try:
        ca_pem, crt_pem = ca.read_bytes(), crt.read_bytes()
    except OSError as e:
        raise ConfigError(f"transport.certs: {certs}: cannot read ({e.strerror})") from None
    check_node_pems(ca_pem, crt_pem, node, str(crt))
    return ca, crt, key


def check_node_pems(ca_pem: bytes, crt_pem: bytes, node: str, where: str) -> None:
    """The node's certificate (PEM) is one, issued to `node` and valid now; the CA's parses."""
    from cryptography import x509
    from cryptography.x509.oid import NameOID
    crt = where
    try:
        cert = x509.load_pem_x509_certificate(crt_pem)
        x509.load_pem_x509_certificate(ca_pem)
    except ValueError as e:
        raise ConfigError(f"transport.certs: {where}: unreadable certificate ({e})") from None
    cn = [a.value for a in cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)]
    if cn != [node]:
        raise ConfigError(f"transport.certs: {crt}: issued to {cn}, not to {node!r}")
    now = datetime.datetime.now(datetime.timezone.utc)
    if not cert.not_valid_before_utc <= now <= cert.not_valid_after_utc:
        raise ConfigError(f"transport.certs: {crt}: not valid now (valid {cert.not_valid_before_utc:%Y-%m-%d} "
                          f"to {cert.not_valid_after_utc:%Y-%m-%d}); make new ones with `dualtele certs make`")
