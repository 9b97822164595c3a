"""Who may join a run: the run's credentials and what they turn into in a Zenoh session.

Three modes (`transport.security`; threat model in docs/security.md):

- ``password`` (default). One secret per run: `launch` makes it for each run, the nodes of
  the three-terminal flow read a key file (`dualtele keys init`, or made on first use at the
  default path). From it every node derives (a) a Zenoh user/password login, so that a
  session without the secret cannot open a link to a node that listens, and (b) one MAC key
  per key expression and sender, so that every state and control message carries a tag
  (keyed BLAKE2b, 16 bytes, in the Zenoh attachment) that only holders of the secret can
  make, bound to the node and key it was sent for. The tags also cover the one direction the
  login does not: a node that *connects* (rather than accepts) learns nothing of who listens.
- ``mtls``. TLS links with one certificate per node, signed by the run's CA
  (`dualtele certs make DIR`, or made per run by `launch`), and Zenoh access rules keyed by the
  certificate's common name: each node may put, and declare its liveliness token, only on its
  own keys. For several machines: a node holds only its own private key.
- ``none``. No authentication: debugging only; the node warns at start.

Where the credentials come from (key files, certificate folders, `launch`'s pipe):
transport/credentials.py. Pure helpers, except the login dictionary (an anonymous memory file).
"""

from __future__ import annotations

import base64
import hashlib
import hmac
import os
from dataclasses import dataclass, field

from dualtele.topology import NODES
from dualtele.transport.certs import check_node_certs
from dualtele.transport.credentials import (CRED_FD_ENV, Credentials, certs_path, check_credentials,  # noqa: F401
                                            default_key_path, key_path, load_secret, node_credentials,
                                            read_key_file, write_key_file)

TAG_SIZE = 16
WARN_NONE = ("transport.security is none: any process that reaches this node's ports can join the "
             "run and command the robots (debugging only; see docs/security.md)")


# ---------------------------------------------------------------- derivations
def _derive(secret: bytes, label: str) -> bytes:
    return hmac.digest(secret, label.encode(), "sha256")


def node_password(secret: bytes, node: str) -> str:
    return _derive(secret, f"dualtele/usrpwd/{node}").hex()


def run_secret(secret: bytes, run_id: str) -> bytes:
    """The key of one run: the secret mixed with the run id all three nodes agreed at the
    start (transport/rendezvous.py; fresh nonces of all three), so that no tag made in one
    run checks in another that uses the same key file."""
    return _derive(secret, f"dualtele/run/{run_id}")


@dataclass
class Tagger:
    """Per-message tags: MAC keys derived per (sender, key expression) from a secret (the key
    file's for the start agreement, `run_secret` for everything after it)."""
    secret: bytes
    _keys: dict = field(default_factory=dict)

    def key(self, sender: str, key_expr: str) -> bytes:
        k = self._keys.get((sender, key_expr))
        if k is None:
            k = self._keys[(sender, key_expr)] = _derive(self.secret, f"dualtele/tag/{sender}/{key_expr}")
        return k

    def tag(self, sender: str, key_expr: str, payload: bytes) -> bytes:
        return hashlib.blake2b(payload, key=self.key(sender, key_expr), digest_size=TAG_SIZE).digest()

    def check(self, sender: str, key_expr: str, payload: bytes, tag: bytes | None) -> bool:
        return tag is not None and hmac.compare_digest(tag, self.tag(sender, key_expr, payload))

    def for_run(self, run_id: str) -> "Tagger":
        return Tagger(run_secret(self.secret, run_id))


# ---------------------------------------------------------------- Zenoh settings
def memfd(name: str, data: bytes, hold: list[int]) -> str:
    """A path to `data` that is never on disk (an anonymous memory file of this process);
    its descriptor goes to `hold`, for the caller to close once Zenoh has read it."""
    fd = os.memfd_create(name, os.MFD_CLOEXEC)
    hold.append(fd)
    os.write(fd, data)
    return f"/proc/self/fd/{fd}"


def usrpwd_settings(secret: bytes, node: str, hold: list[int]) -> dict:
    """transport/auth/usrpwd of a node: its own login and the dictionary of all three, in an
    anonymous memory file (Zenoh reads it when the session opens; nothing on disk)."""
    text = "".join(f"{n}:{node_password(secret, n)}\n" for n in NODES).encode()
    return {"user": node, "password": node_password(secret, node),
            "dictionary_file": memfd("dualtele-usrpwd", text, hold)}


def tls_settings(creds: Credentials, node: str) -> dict:
    """transport/link/tls of a node: its certificate for both link directions, the run's CA,
    client certificates required (mTLS): files of a certificate folder, or the PEM text
    `launch` handed over (given to Zenoh inline, base64: nothing on disk). Names are not
    checked against addresses: every certificate the CA signed is one of the three nodes, and
    the access rules bind each common name to its keys."""
    common = {"enable_mtls": True, "verify_name_on_connect": False}
    if creds.pems is not None:
        b64 = {k: base64.b64encode(v.encode()).decode() for k, v in creds.pems.items()}
        return {"root_ca_certificate_base64": b64["ca"], "listen_certificate_base64": b64["cert"],
                "listen_private_key_base64": b64["key"], "connect_certificate_base64": b64["cert"],
                "connect_private_key_base64": b64["key"], **common}
    ca, crt, key = check_node_certs(creds.certs, node)
    return {"root_ca_certificate": str(ca), "listen_certificate": str(crt), "listen_private_key": str(key),
            "connect_certificate": str(crt), "connect_private_key": str(key), **common}


def access_rules(pre: str) -> dict:
    """Zenoh access control for mtls: deny by default; each node (by certificate common name)
    may put on its own state and control keys and declare only its own liveliness token;
    all three may subscribe and receive."""
    msgs_in = ["declare_subscriber", "declare_liveliness_subscriber", "liveliness_query", "reply"]
    rules = [{"id": "listen", "messages": msgs_in, "flows": ["ingress"], "permission": "allow",
              "key_exprs": [f"{pre}/**"]},
             {"id": "send", "messages": ["put", "declare_subscriber", "declare_liveliness_subscriber",
                                         "liveliness_token", "liveliness_query", "reply"],
              "flows": ["egress"], "permission": "allow", "key_exprs": [f"{pre}/**"]}]
    subjects, policies = [], []
    for n in NODES:
        own = [f"{pre}/state/{n}", f"{pre}/ctl/ready/{n}", f"{pre}/ctl/done/{n}", f"{pre}/ctl/stop/{n}"]
        if n == "slave":
            own.append(f"{pre}/ctl/start")
        rules.append({"id": f"put-{n}", "messages": ["put"], "flows": ["ingress"], "permission": "allow",
                      "key_exprs": own})
        rules.append({"id": f"token-{n}", "messages": ["liveliness_token"], "flows": ["ingress"],
                      "permission": "allow", "key_exprs": [f"{pre}/alive/{n}"]})
        subjects.append({"id": f"node-{n}", "cert_common_names": [n]})
        policies.append({"id": f"policy-{n}", "rules": ["listen", "send", f"put-{n}", f"token-{n}"],
                         "subjects": [f"node-{n}"]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects,
            "policies": policies}
