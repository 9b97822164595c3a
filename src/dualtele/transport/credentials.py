"""Where a node's credentials come from, checked before the node writes anything.

- A key file (`security: password`; `dualtele keys init`, or the default made on first use):
  refused unless a regular file, not a symbolic link (O_NOFOLLOW), owned by the current user
  and private to it; the checks are made on the opened descriptor.
- A certificate folder (`security: mtls`; `dualtele certs make`).
- A pipe from `dualtele launch` (environment DUALTELE_CREDENTIALS_FD): the run's fresh secret,
  or the node's own certificate and key and the CA's certificate, read once at the start.
  Nothing of a launched run's credentials is ever on disk, so nothing outlives the run, whoever
  dies first, and a recorded `config.yaml` names no credential of the run.

Every problem is one `ConfigError` naming the file (or the descriptor) and what to do.
"""

from __future__ import annotations

import errno
import json
import os
import pwd
import secrets
import stat
import tempfile
from dataclasses import dataclass
from pathlib import Path

from dualtele.config import ConfigError, Experiment, base_dir_of
from dualtele.topology import NODES
from dualtele.transport.certs import check_node_certs, check_node_pems

KEY_FILE_VERSION = 1
MAX_KEY_FILE = 4096            # a key file is ~90 bytes
CRED_FD_ENV = "DUALTELE_CREDENTIALS_FD"   # set by `launch`: a pipe holding the run's credentials
CRED_DIR_PREFIX = "dualtele-run-"         # older launchers' per-run credential folders


def default_key_path() -> Path:
    base = os.environ.get("XDG_CONFIG_HOME") or str(Path.home() / ".config")
    return Path(base) / "dualtele" / "keys.json"


def _key_text(secret: bytes) -> str:
    return json.dumps({"version": KEY_FILE_VERSION, "secret": secret.hex()}) + "\n"


def write_key_file(path: Path, secret: bytes | None = None, exist_ok: bool = False) -> bool:
    """Create a key file (mode 0600, atomically: a concurrent creator never sees half a file).
    Returns False if it already existed (and `exist_ok`), raises FileExistsError otherwise."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True, mode=0o700)
    text = _key_text(secret if secret is not None else secrets.token_bytes(32))
    fd, tmp = tempfile.mkstemp(prefix=".keys-", dir=path.parent)      # mkstemp: mode 0600
    try:
        with os.fdopen(fd, "w") as fh:
            fh.write(text)
        try:
            os.link(tmp, path)           # fails if the file exists: first creator wins
        except FileExistsError:
            if not exist_ok:
                raise
            return False
    finally:
        os.unlink(tmp)
    return True


def _parse_secret(text: bytes, where: str) -> bytes:
    try:
        d = json.loads(text)
        secret = bytes.fromhex(d["secret"])
        ok = d.get("version") == KEY_FILE_VERSION and len(secret) >= 16
    except (ValueError, KeyError, TypeError, AttributeError):
        ok = False
    if not ok:
        raise ConfigError(f"transport.keys: {where}: not a dualtele key file (make one with `dualtele keys init`)")
    return secret


def read_key_file(path: Path) -> bytes:
    """The secret in a key file, refused (one message each) unless it is a regular file, not a
    symbolic link (O_NOFOLLOW), owned by the current user and private to it (mode 0600);
    the checks are made on the opened descriptor, so the file cannot be swapped in between."""
    path = Path(path)
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK | os.O_CLOEXEC)
    except FileNotFoundError:
        raise ConfigError(f"transport.keys: {path}: no such key file (make one with `dualtele keys init {path}`)") from None
    except OSError as e:
        if e.errno == errno.ELOOP:
            raise ConfigError(f"transport.keys: {path}: is a symbolic link; key files are not read through links "
                              f"(name the file itself: {os.path.realpath(path)})") from None
        raise ConfigError(f"transport.keys: {path}: cannot read ({e.strerror})") from None
    try:
        st = os.fstat(fd)
        if stat.S_ISDIR(st.st_mode):
            raise ConfigError(f"transport.keys: {path}: is a folder, not a key file (make one with "
                              f"`dualtele keys init {path / 'keys.json'}`)")
        if not stat.S_ISREG(st.st_mode):
            raise ConfigError(f"transport.keys: {path}: not a regular file")
        if st.st_uid != os.geteuid():
            raise ConfigError(f"transport.keys: {path}: owned by {_user(st.st_uid)}, not by you ({_user(os.geteuid())}); "
                              f"use a key file of your own (`dualtele keys init`)")
        if st.st_mode & 0o077:
            raise ConfigError(f"transport.keys: {path}: readable by other users (mode {st.st_mode & 0o777:o}); "
                              f"`chmod 600 {path}`, or make a new one with `dualtele keys init --force {path}`")
        if st.st_size > MAX_KEY_FILE:
            raise ConfigError(f"transport.keys: {path}: not a dualtele key file ({st.st_size} bytes)")
        try:
            text = os.read(fd, MAX_KEY_FILE + 1)
        except OSError as e:
            raise ConfigError(f"transport.keys: {path}: cannot read ({e.strerror})") from None
    finally:
        os.close(fd)
    return _parse_secret(text, str(path))


def _user(uid: int) -> str:
    try:
        return f"{pwd.getpwuid(uid).pw_name} (uid {uid})"
    except (KeyError, ImportError):
        return f"uid {uid}"


def key_path(cfg: Experiment) -> Path:
    k = cfg.transport.keys
    if k is None:
        return default_key_path()
    if not k.strip():
        raise ConfigError("transport.keys: empty; name a key file (`dualtele keys init PATH`), or leave it unset "
                          "for the default (`launch`: a fresh secret per run)")
    p = Path(k).expanduser()
    p = p if p.is_absolute() or base_dir_of(cfg) is None else base_dir_of(cfg) / p
    if is_launch_secret(p):
        raise ConfigError(f"transport.keys: {p}: names the per-run secret of an earlier `launch` (a recorded "
                          f"config of an older version); remove transport.keys (`launch` makes a fresh secret "
                          f"per run) or make a key file with `dualtele keys init`")
    return p


def is_launch_secret(p: Path) -> bool:
    """A path in the temporary folder of an earlier launcher (older versions wrote the per-run
    secret there and named it in the run's config.yaml)."""
    parts = Path(p).parts
    tmp = Path(tempfile.gettempdir()).parts
    return len(parts) > len(tmp) and parts[:len(tmp)] == tmp and parts[len(tmp)].startswith(CRED_DIR_PREFIX)


def certs_path(cfg: Experiment) -> Path:
    c = cfg.transport.certs
    if c is None:
        raise ConfigError("transport.certs: security mtls needs the nodes' certificates: make them with "
                          "`dualtele certs make DIR` and set transport.certs=DIR (`launch` makes them per run)")
    if not c.strip():
        raise ConfigError("transport.certs: empty; name the folder made by `dualtele certs make DIR`")
    p = Path(c).expanduser()
    p = p if p.is_absolute() or base_dir_of(cfg) is None else base_dir_of(cfg) / p
    if is_launch_secret(p):
        raise ConfigError(f"transport.certs: {p}: names the per-run certificates of an earlier `launch`; remove "
                          f"transport.certs (`launch` makes them per run) or use `dualtele certs make DIR`")
    return p


def load_secret(cfg: Experiment, log=None) -> bytes:
    """The run's secret; the default key file is made on first use (one machine: no setup)."""
    path = key_path(cfg)
    if cfg.transport.keys is None and not os.path.lexists(path):
        if write_key_file(path, exist_ok=True) and log is not None:
            log(f"made the key file {path} (transport.keys; copy it to run nodes on other machines)")
    return read_key_file(path)


# ---------------------------------------------------------------- credentials handed over by `launch`
@dataclass(frozen=True)
class Credentials:
    """What a node's session needs: the run's secret (password), or its CA, certificate and
    private key (mtls: paths in a folder, or PEM text handed over by `launch`)."""
    mode: str
    secret: bytes | None = None
    certs: Path | None = None
    pems: dict | None = None          # {"ca", "cert", "key"}: PEM text (mtls from `launch`)


def launch_payload(mode: str, node: str, secret: bytes | None = None, pems: dict | None = None) -> bytes:
    """What `launch` writes into a node's credentials pipe: the run's secret, or that node's
    own certificate and key and the CA's certificate (never another node's key)."""
    if mode == "password":
        return _key_text(secret).encode()
    return json.dumps({"version": KEY_FILE_VERSION, "mtls": {
        "ca": pems["ca.pem"].decode(), "cert": pems[f"{node}.pem"].decode(),
        "key": pems[f"{node}.key"].decode()}}).encode()


def _read_pipe(fd: int) -> bytes:
    try:
        if not stat.S_ISFIFO(os.fstat(fd).st_mode):
            raise ConfigError(f"{CRED_FD_ENV}={fd}: not a pipe from `dualtele launch`")
        chunks = []
        while chunk := os.read(fd, 65536):
            chunks.append(chunk)
            if sum(map(len, chunks)) > 1 << 20:
                raise ConfigError(f"{CRED_FD_ENV}={fd}: more than 1 MiB: not from `dualtele launch`")
    except OSError as e:
        raise ConfigError(f"{CRED_FD_ENV}={fd}: cannot read the run's credentials ({e.strerror})") from None
    finally:
        try:
            os.close(fd)
        except OSError:
            pass
    return b"".join(chunks)


def node_credentials(cfg: Experiment, node: str, log=None) -> Credentials:
    """The credentials of `node` for this run, checked (one ConfigError each), before the node
    writes anything: from the pipe `launch` hands over (environment CRED_FD_ENV: read once,
    nothing on disk), else from `transport.keys` / `transport.certs`."""
    mode = cfg.transport.security
    fd = os.environ.pop(CRED_FD_ENV, None)
    if fd is not None:
        try:
            fdn = int(fd)
        except ValueError:
            raise ConfigError(f"{CRED_FD_ENV}={fd!r}: not a descriptor") from None
        raw = _read_pipe(fdn)
        if mode == "none":
            return Credentials(mode)
        if mode == "password":
            return Credentials(mode, secret=_parse_secret(raw, f"{CRED_FD_ENV}={fd}"))
        try:
            pems = json.loads(raw)["mtls"]
            pems = {k: pems[k] for k in ("ca", "cert", "key")}
        except (ValueError, KeyError, TypeError):
            raise ConfigError(f"{CRED_FD_ENV}={fd}: not the certificates of `dualtele launch`") from None
        check_node_pems(pems["ca"].encode(), pems["cert"].encode(), node, f"{CRED_FD_ENV}={fd}")
        return Credentials(mode, pems=pems)
    if mode == "password":
        return Credentials(mode, secret=load_secret(cfg, log))
    if mode == "mtls":
        certs = certs_path(cfg)
        check_node_certs(certs, node)
        return Credentials(mode, certs=certs)
    return Credentials(mode)


def check_credentials(cfg: Experiment, all_nodes: bool = False) -> str:
    """`validate` and `launch`: the key file or certificates the config names, checked as a
    node would (without making the default key file); the certificates of every node present
    in the folder (a machine holds only its own node's pair), of all three if `all_nodes`
    (`launch`). Returns what was checked."""
    mode = cfg.transport.security
    if mode == "password":
        if cfg.transport.keys is None:
            return "security password (`launch`: a fresh secret per run; `node`: the default key file)"
        path = key_path(cfg)
        read_key_file(path)
        return f"security password, key file {path}"
    if mode == "mtls":
        if cfg.transport.certs is None:
            return "security mtls (`launch`: fresh certificates per run; `node` needs transport.certs)"
        certs = certs_path(cfg)
        here = [n for n in NODES if any((certs / f"{n}.{x}").exists() for x in ("pem", "key"))]
        for n in (NODES if all_nodes else here or NODES[:1]):
            check_node_certs(certs, n)
        return f"security mtls, certificates in {certs}"
    return "security none (debugging only)"
