"""Bad messages: the decoder and the inbox never crash, never accept an invalid message, and
their counters add up (received = accepted + dropped, per reason). Property-based (hypothesis)
on the pure pieces, plus random and mutated payloads through a real Zenoh subscriber."""

from __future__ import annotations

import math
import struct
import time
from typing import NamedTuple

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from dualtele.config import Experiment, Safety
from dualtele.messages.codec import HEADER, VERSION, DecodeError, decode, encode, message_size
from dualtele.messages.validate import LIMIT_REASONS, limit_vectors, make_validator
from dualtele.topology import layout, payload_size, sent_signals
from dualtele.transport.inbox import Inbox

SAFETY = Safety()
VALIDATE = make_validator(SAFETY)
LIMITS = limit_vectors(SAFETY)
LIMIT = {"position": SAFETY.max_position, "velocity": SAFETY.max_velocity,
         "acceleration": SAFETY.max_acceleration, "force": SAFETY.max_force}
DECODE_REASONS = {"size", "magic", "version", "reserved", "kind", "sender", "nonfinite"}
SEQ_REASONS = {"duplicate", "reordered", "timestamp"}     # inbox checks: order, and a sane send stamp

floats = st.floats(allow_nan=True, allow_infinity=True, width=64)
small = st.floats(-0.5, 0.5, allow_nan=False)


class Msg(NamedTuple):
    sender: str
    seq: int
    t_send_ns: int
    values: np.ndarray


def enc(m) -> bytes:
    return encode(m.sender, m.seq, m.t_send_ns, m.values)


@st.composite
def messages(draw, sender=None, values=small):
    sender = sender or draw(st.sampled_from(["m1", "m2", "slave"]))
    seq = draw(st.integers(0, 2 ** 64 - 1))
    t = draw(st.integers(-2 ** 63, 2 ** 63 - 1))
    v = np.array([draw(values) for _ in range(payload_size(sender))], dtype=float)
    return Msg(sender, seq, t, v)


@st.composite
def mutated(draw):
    """A valid encoding with one of: flipped bytes, a field overwritten (NaN, inf, huge, any
    float), a header field changed, truncation or extension."""
    buf = bytearray(enc(draw(messages())))
    how = draw(st.sampled_from(["flip", "field", "header", "truncate", "extend"]))
    if how == "flip":
        for i in draw(st.lists(st.integers(0, len(buf) - 1), min_size=1, max_size=6)):
            buf[i] ^= draw(st.integers(1, 255))
    elif how == "field":
        i = draw(st.integers(0, (len(buf) - HEADER.size) // 8 - 1))
        struct.pack_into("<d", buf, HEADER.size + 8 * i,
                         draw(st.one_of(floats, st.sampled_from([math.nan, math.inf, -math.inf, 1e300]))))
    elif how == "header":
        off = draw(st.sampled_from([4, 5, 6, 7]))     # version, kind, sender, reserved
        buf[off] = draw(st.integers(0, 255))
    elif how == "truncate":
        del buf[draw(st.integers(0, len(buf) - 1)):]
    else:
        buf += draw(st.binary(min_size=1, max_size=16))
    return bytes(buf)


payloads = st.one_of(st.binary(max_size=200), mutated(), messages().map(enc))


def assert_valid(sender: str, values: np.ndarray) -> None:
    """What an accepted message must satisfy."""
    assert values.shape == (payload_size(sender),) and np.all(np.isfinite(values)), values


@settings(max_examples=400, deadline=None)
@given(payloads)
def test_decoder_never_crashes_and_round_trips(buf):
    try:
        m = decode(buf)
    except DecodeError as e:
        assert e.reason in DECODE_REASONS
        return
    assert_valid(m.sender, m.values)
    assert enc(m) == buf               # nothing accepted that the codec would not itself write
    assert len(buf) == message_size(m.sender)


@settings(max_examples=200, deadline=None)
@given(messages(values=floats))
def test_validator_rejects_every_absurd_or_nonfinite_field(m):
    buf = enc(m)
    try:
        m2 = decode(buf)
    except DecodeError as e:
        assert e.reason == "nonfinite"
        assert not np.all(np.isfinite(m.values))
        return
    reason = VALIDATE(m2)
    kinds = layout(m.sender).limits
    absurd = [i for i, v in enumerate(m.values) if abs(v) > LIMIT[kinds[i]]]
    assert (reason is None) == (not absurd)
    if reason is not None:
        assert reason == f"absurd_{kinds[absurd[0]]}"
    # the inbox's one-pass check (limits given to the codec) says the same
    try:
        decode(buf, LIMITS)
        assert reason is None
    except DecodeError as e:
        assert e.reason == reason


def test_each_limit_has_its_reason():
    for sender in ("m1", "slave"):
        i = 0
        for sig in sent_signals(sender):
            v = np.zeros(payload_size(sender))
            v[i + sig.width - 1] = -1.01 * LIMIT[sig.limit]
            assert VALIDATE(decode(encode(sender, 1, 0, v))) == f"absurd_{sig.limit}", sig.name
            i += sig.width
        assert VALIDATE(decode(encode(sender, 1, 0, np.zeros(payload_size(sender))))) is None
    assert [s.limit for s in sent_signals("m1")] == ["position", "velocity", "acceleration", "acceleration", "force"]


def check_inbox(inbox: Inbox) -> list:
    """Counters add up on every channel; returns nothing: assertion helper."""
    for p, ch in inbox.channels.items():
        assert ch.received == ch.accepted + sum(ch.drops.values()) + len(ch.line), (p, ch.received, ch.drops)
        assert set(ch.drops) <= DECODE_REASONS | SEQ_REASONS | set(LIMIT_REASONS), ch.drops


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.tuples(st.sampled_from(["m1", "m2"]), payloads), max_size=60))
def test_inbox_accepts_only_valid_in_order_messages(items):
    inbox = Inbox("slave", {"m1": 0, "m2": 2_000_000}, LIMITS)
    seen = {"m1": [], "m2": []}
    sent = {p: set() for p in seen}                 # (seq, payload) of every valid message on p's stream
    for peer, buf in items:
        try:
            m = decode(buf, LIMITS, peer)
            sent[peer].add((m.seq, m.values.tobytes()))
        except DecodeError:
            pass

    def note():
        for p, ch in inbox.channels.items():
            if ch.seq and (not seen[p] or seen[p][-1][0] != ch.seq):
                seen[p].append((ch.seq, ch.block[1:].copy()))
    for i, (peer, buf) in enumerate(items):
        inbox.deliver(peer, i * 1_000_000, buf)
        inbox.poll(i * 1_000_000)
        note()
        check_inbox(inbox)
    inbox.poll(10 ** 12)
    note()
    check_inbox(inbox)
    for p, ch in inbox.channels.items():
        assert len(ch.line) == 0
        for seq, values in seen[p]:
            assert (seq, values.tobytes()) in sent[p]     # wrong sender or invalid values never get through
            assert_valid(p, values)
            assert (np.abs(values) <= LIMITS[p]).all()
        seqs = [seq for seq, _ in seen[p]]
        assert seqs == sorted(set(seqs))              # strictly increasing: no replay, no reorder


def test_replay_and_reorder_are_dropped_and_counted():
    inbox = Inbox("m1", {"slave": 0}, LIMITS)
    z = np.zeros(payload_size("slave"))
    msgs = {s: encode("slave", s, s, z) for s in (1, 2, 3, 5)}
    for i, s in enumerate((1, 2, 2, 5, 3, 5, 1)):
        inbox.deliver("slave", i, msgs[s])
    inbox.poll(100)
    ch = inbox.channels["slave"]
    assert ch.seq == 5 and ch.accepted == 3
    assert ch.drops == {"duplicate": 2, "reordered": 2}
    # a master's message on the slave's channel: wrong sender
    inbox.deliver("slave", 200, encode("m2", 9, 0, np.zeros(payload_size("m2"))))
    inbox.poll(300)
    assert ch.drops["sender"] == 1 and ch.seq == 5
    check_inbox(inbox)


def test_wrong_version_is_a_reason():
    buf = bytearray(encode("slave", 1, 0, np.zeros(payload_size("slave"))))
    buf[4] = VERSION + 1
    with pytest.raises(DecodeError) as e:
        decode(bytes(buf))
    assert e.value.reason == "version"


# ------------------------------------------------------------------ through Zenoh
@pytest.mark.timeout(60)
def test_running_subscriber_survives_garbage():
    """The slave's real Zenoh subscriber (ZenohBus) gets 1500 random, mutated and valid
    payloads on m1's state key from a rogue session: every one is counted, none invalid
    is accepted, the accepted ones are in order."""
    import zenoh

    from mp_helpers import free_base_port, session_id
    from dualtele.runtime.loop import make_inbox
    from dualtele.transport.zenoh_bus import ZenohBus, prefix

    port = free_base_port()
    # security none: the rogue session has no credentials (with them it would get no link:
    # tests/test_security_attacks.py); the admission rule is off so that the verdicts match
    # the bare inbox's below (it has its own tests in tests/test_security_admission.py)
    cfg = Experiment.model_validate({"transport": {"session_id": session_id("fuzz"), "base_port": port,
                                                   "security": "none"}})
    from dualtele.messages.admission import NO_RULE
    inbox = make_inbox(cfg, "slave")
    inbox.rule = NO_RULE
    bus = ZenohBus(cfg, "slave", inbox)
    rogue = None
    try:
        bus.open()
        bus.epoch_ns = time.monotonic_ns()
        zc = zenoh.Config()
        zc.insert_json5("mode", '"peer"')
        zc.insert_json5("scouting/multicast/enabled", "false")
        zc.insert_json5("connect/endpoints", f'["tcp/127.0.0.1:{port + 2}"]')
        rogue = zenoh.open(zc)
        pub = rogue.declare_publisher(f"{prefix(cfg.transport)}/state/m1",
                                      congestion_control=zenoh.CongestionControl.BLOCK,
                                      reliability=zenoh.Reliability.RELIABLE)
        rng = np.random.default_rng(5)
        bufs = []
        z = np.zeros(payload_size("m1"))
        for i in range(1500):
            kind = i % 5
            if kind == 0:
                b = rng.bytes(int(rng.integers(0, 200)))
            elif kind in (1, 2):                          # a valid message, then one byte or field spoiled
                v = z.copy()
                v[:2] = rng.normal(0, 0.1, 2)
                b = bytearray(encode("m1", int(rng.integers(1, 10 ** 6)), i, v))
                if kind == 1:
                    b[int(rng.integers(0, len(b)))] ^= int(rng.integers(1, 256))
                else:
                    struct.pack_into("<d", b, HEADER.size + 8 * int(rng.integers(0, 10)),
                                     float(rng.choice([np.nan, np.inf, -1e9, 1e5])))
                b = bytes(b)
            elif kind == 3:                               # another node's message on m1's key
                b = encode("slave", i, i, np.zeros(payload_size("slave")))
            else:                                         # valid, seq sometimes going backwards
                b = encode("m1", int(rng.integers(1, 3000)), i, z)
            bufs.append(b)
        deadline = time.monotonic() + 20
        for b in bufs:
            pub.put(b)
        ch = inbox.channels["m1"]
        while ch.received < len(bufs) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert ch.received == len(bufs), f"only {ch.received} of {len(bufs)} arrived"
        inbox.poll(10 ** 18)
        check_inbox(inbox)
        # the same payloads in the same order through a bare inbox: identical verdicts (the
        # subscriber path adds nothing and loses nothing; the bare path is property-tested above)
        ref = make_inbox(cfg, "slave")
        ref.rule = NO_RULE
        for i, b in enumerate(bufs):
            ref.deliver("m1", i, b)
        ref.poll(10 ** 18)
        assert ch.drops == ref.channels["m1"].drops and ch.accepted == ref.channels["m1"].accepted
        assert ch.accepted >= 1 and sum(ch.drops.values()) > len(bufs) // 2
        assert ch.drops["sender"] >= 300 - 1          # every slave message on m1's key
        assert ch.seq > 0 and (np.abs(ch.block[1:]) <= LIMITS["m1"]).all()
        assert_valid("m1", ch.block[1:])
    finally:
        if rogue is not None:
            rogue.close()
        bus.close()
