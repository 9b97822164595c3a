"""The schema blocks of the three-process runtime: transport (with its security), Rerun
logging, safety; part of the one experiment schema (dualtele/config/)."""

from __future__ import annotations

import re
from typing import Literal

from pydantic import Field, field_validator, model_validator

from dualtele.config.base import Q, Strict


ENDPOINT_PROTOCOLS = ("tcp", "udp", "tls", "quic", "ws", "unixsock-stream")
_HOST_PORT = re.compile(r"^(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9_.-]+):([0-9]{1,5})$")


def endpoint_problem(e: str) -> str | None:
    """Why `e` is not a Zenoh endpoint `<protocol>/<host>:<port>` (None if it is one)."""
    proto, sep, rest = e.partition("/")
    if not sep or proto not in ENDPOINT_PROTOCOLS:
        return f"{e!r}: not an endpoint <protocol>/<address> with protocol one of {', '.join(ENDPOINT_PROTOCOLS)}"
    addr = rest.split("?", 1)[0].split("#", 1)[0]
    if proto == "unixsock-stream":
        return None if addr else f"{e!r}: no socket path"
    m = _HOST_PORT.match(addr)
    if m is None or not 0 <= int(m.group(2)) <= 65535:
        return f"{e!r}: the address must be <host>:<port> with a port in 0..65535"
    return None


def _check_endpoints(v: list[str] | None) -> list[str] | None:
    for e in v or ():
        if why := endpoint_problem(e):
            raise ValueError(why)
    return v


class NodeEndpoints(Strict):
    """Zenoh listen endpoints per node; None: derived (`tcp/<host>:<base_port + index>`, or `tls/...`
    with `security: mtls`)."""
    m1: list[str] | None = Q(None, "-", "master 1's listen endpoints, e.g. [tcp/10.0.0.1:7461]")
    m2: list[str] | None = Q(None, "-", "master 2's listen endpoints")
    slave: list[str] | None = Q(None, "-", "the slave's listen endpoints")

    _endpoints = field_validator("m1", "m2", "slave")(classmethod(lambda cls, v: _check_endpoints(v)))


class Transport(Strict):
    """How the three node processes meet over Zenoh (see docs/multiprocess.md)."""
    session_id: str = Q("dualtele", "-", "run/session id: every key expression lives under dualtele/<session_id>/",
                        min_length=1, max_length=64, pattern=r"^[A-Za-z0-9_.-]+$")
    mode: Literal["peer", "client"] = Q("peer", "-", "Zenoh mode: peer (peer-to-peer) or client (through a router in `connect`)")
    host: str = Q("127.0.0.1", "-", "address of the derived listen endpoints (loopback unless you change it)")
    base_port: int = Q(7461, "-", "TCP port of m1's derived endpoint; m2 uses +1, slave +2", ge=1, le=65533)
    listen: NodeEndpoints = Field(default_factory=NodeEndpoints, description="listen endpoints per node")
    connect: list[str] | None = Q(None, "-", "endpoints every node connects to (e.g. a router); None: the other two nodes' listen endpoints")
    security: Literal["password", "mtls", "none"] = Q(
        "password", "-", "who may join (docs/security.md). password: every link logs in with the run's secret and "
        "every message carries a tag made with it (`launch` makes a secret per run; `node` reads `keys`); "
        "mtls: TLS links with one certificate per node and access rules that let each node put only on its own "
        "keys (for several machines: `dualtele certs make DIR`); none: anyone who reaches the ports can command "
        "the robots (debugging only; warned at start)")
    keys: str | None = Q(None, "-", "password: the key file (`dualtele keys init`; relative to the config file); "
                         "None: $XDG_CONFIG_HOME/dualtele/keys.json (~/.config/...), made on first use")
    certs: str | None = Q(None, "-", "mtls: folder with ca.pem and <node>.pem / <node>.key (`dualtele certs make DIR`; "
                          "relative to the config file); None: `launch` makes one per run, `node` refuses to start")
    zenoh_config: str | None = Q(None, "-", "Zenoh JSON5 config file used as the base (relative to the config file); "
                                 "then only the transport keys written in the experiment file are applied on top")
    multicast_scouting: bool = Q(False, "-", "Zenoh multicast scouting (off: only the configured endpoints)")
    lease: float = Q(1.0, "s", "Zenoh link lease: a silent peer is declared gone after this", gt=0, le=60)
    start_timeout: float = Q(30.0, "s", "how long a node waits for its peers before giving up", gt=0, le=3600)
    start_lead: float = Q(0.5, "s", "delay between the start agreement and t = 0", ge=0.05, le=10)
    congestion: Literal["drop", "block"] = Q("drop", "-", "state publishers on a full queue: drop (never block the loop) or block")
    priority: Literal["real_time", "interactive_high", "data_high", "data"] = Q("real_time", "-", "Zenoh priority of the state stream")
    express: bool = Q(False, "-", "Zenoh express (no batching) for the state stream")
    publisher: Literal["thread", "inline"] = Q(
        "thread", "-", "thread: the loop hands each message to a thread of its own that calls Zenoh's put "
        "(the put, 30-40 us at 1 kHz, leaves the loop's tick; a queue of more than 64 unsent messages "
        "drops the newest, counted); inline: the loop calls put itself")
    impairment: Literal["shim", "netem"] = Q(
        "shim", "-", "where the `network`/`delays` channel models act: shim (the receiver's delay line, "
        "everywhere) or netem (Linux tc netem qdiscs on veth links between three network namespaces, made by "
        "`launch`; needs root and a kernel with sch_netem; the shim then adds nothing; docs/network.md)")

    _connect = field_validator("connect")(classmethod(lambda cls, v: _check_endpoints(v)))

    @model_validator(mode="after")
    def _tls_links(self) -> "Transport":
        if self.security == "mtls":
            given = [e for n in ("m1", "m2", "slave") for e in getattr(self.listen, n) or ()] + list(self.connect or ())
            plain = [e for e in given if not e.startswith(("tls/", "quic/"))]
            if plain:
                raise ValueError(f"security mtls needs tls/ (or quic/) endpoints, got {plain}")
        return self


class RerunCfg(Strict):
    """Live plots and recordings in Rerun (see docs/rerun.md). Every node logs under its own
    entity path (`m1/...`, `m2/...`, `slave/...`); the nodes of one run share one recording id."""
    mode: Literal["off", "save", "connect", "spawn"] = Q(
        "off", "-", "off: no Rerun at all (the default: costs nothing, never opens a window); save: one "
        "<node>.rrd per node in the run folder; connect: stream to a running viewer at `address`; "
        "spawn: start a local viewer (needs a display) and stream to it")
    address: str = Q("rerun+http://127.0.0.1:9876/proxy", "-", "connect: the viewer's gRPC address")
    port: int = Q(9876, "-", "spawn: port of the viewer started", ge=1, le=65535)
    rate: float = Q(0.0, "Hz", "log at most this many samples a second per signal (decimating the "
                    "recorded rows); 0: every recorded row", ge=0)
    flush_every: float | None = Q(None, "s", "rows are buffered and sent in batches covering this much "
                                  "experiment time (live views lag by up to this much); None: 1 s in save "
                                  "mode (the SDK's cost per call halves from 0.25 s), 0.25 s in the live modes",
                                  gt=0, le=10)
    per_send: int = Q(4, "-", "sender inline: signals sent together in one call; the groups' batches go out "
                      "on different ticks, so no tick pays for more than one call (the thread sender sends "
                      "all of a node's signals in one call)", ge=1, le=1000)
    sender: Literal["thread", "inline"] = Q(
        "thread", "-", "thread: a node's batches are sent by a thread of its own (the loop only copies rows); "
        "inline: by the loop itself, staggered so that a tick carries at most one send")
    signals: Literal["plots", "all"] = Q(
        "plots", "-", "plots: the signals of the paper-style views (positions, forces, S, delays, loop "
        "period); all: every column of the node's time series as well")


class Safety(Strict):
    """Faults and bad input (see docs/faults.md): which messages are absurd, when a peer's data
    counts as stale, and how the devices go safe and come back."""
    max_position: float = Q(1.0, "m", "a received position beyond this (any axis) is absurd: dropped, counted", gt=0)
    max_velocity: float = Q(20.0, "m/s", "a received velocity beyond this is absurd", gt=0)
    max_acceleration: float = Q(1e4, "m/s^2", "a received (measured or model) acceleration beyond this is absurd", gt=0)
    max_force: float = Q(1000.0, "N", "a received force beyond this is absurd", gt=0)
    stale_gap: float = Q(0.2, "s", "a peer's data is stale when no new message has arrived (or been released by the "
                         "delay shim) for this long: an arrival gap, never a message age (the delay is unknown)", gt=0, le=10)
    future_stamp: float = Q(0.1, "s", "a received send stamp further ahead of the receiver's clock than this is "
                            "implausible: dropped, counted (`future_stamp`); covers the clock offset between hosts", gt=0, le=10)
    seq_slack: float = Q(1.0, "s", "a received sequence number may lead the ticks elapsed since the last accepted "
                         "message (and since t = 0) by this much time; beyond: dropped, counted (`seq_jump`)", gt=0, le=60)
    first_message_timeout: float = Q(
        2.0, "s", "a peer from which nothing has been released and accepted this long after t = 0 (a channel that "
        "never delivers) counts as lost: held safe `lost_hold`, then the run stops; above the longest channel delay "
        "plus its jitter and the start's (docs/faults.md)", gt=0, le=600)
    on_stale: Literal["resume", "stop"] = Q(
        "resume", "-", "stale data: resume (go safe, ramp back in when fresh data flows again) or stop the run")
    lost_hold: float = Q(0.3, "s", "after a peer is gone (liveliness token dropped) a node stays safe this long "
                         "(recording) and then stops, naming the lost peer", ge=0, le=10)
    master_damping: float = Q(2.0, "N s/m", "damping a master adds in safe mode (the reflected force ramps to zero)", ge=0)
    hold_stiffness: float = Q(100.0, "1/s^2", "slave hold in safe mode: acceleration per metre of drift from the hold point", ge=0)
    hold_damping: float = Q(20.0, "1/s", "slave hold in safe mode: acceleration per m/s of tip velocity", ge=0)
    ramp_out: float = Q(0.05, "s", "going safe: the law fades into the safe behaviour over this time", ge=0, le=5)
    ramp_in: float = Q(0.1, "s", "after the start and after a safe episode the law fades back in over this time", ge=0, le=5)
    stop_ramp: float = Q(0.1, "s", "a node process that stops before its last tick (Ctrl-C, a stop request, a lost peer or "
                         "launcher, a full disk) keeps ticking this long: the law fades into the safe behaviour (a master's "
                         "damping, the slave's damped hold) and the whole force / torque command fades linearly to zero; "
                         "the last command, recorded, is zero, and the devices are then disabled", ge=0, le=2)
