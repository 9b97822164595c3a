"""Delay line, inbox (latest value wins, sequence checks, delay statistics) and the codec."""

import numpy as np
import pytest

from dualtele.messages.codec import DecodeError, decode, encode
from dualtele.messages.types import MasterState, SlaveState
from dualtele.transport.delay import DelayLine
from dualtele.transport.inbox import Inbox

MS = 1_000_000


@pytest.mark.parametrize("d_ticks", [0, 1, 7, 400])
def test_delay_line_releases_at_t_plus_d_in_order(d_ticks):
    Ts = 1 * MS
    line = DelayLine(d_ticks * Ts)
    released = {}
    for k in range(1000):
        now = k * Ts
        line.push(now, k)                    # one message per tick, sent and arriving at k Ts
        for rel, item in line.pop_ready(now):
            released[item] = (k, rel)
    for item, (k, rel) in released.items():
        assert k == item + d_ticks           # released exactly d later, to the tick
        assert rel == (item + d_ticks) * Ts
    assert list(released) == sorted(released)   # in order
    assert len(released) == 1000 - d_ticks


def _m(seq, x=0.0, t_ns=0, sender="m1"):
    v = np.full(2, x)
    return MasterState(sender, seq, t_ns, v, v, v, v, v)


def test_codec_round_trip_and_rejections():
    m = MasterState("m2", 42, 123456789, np.array([1.0, 2.0]), np.array([3.0, 4.0]),
                    np.array([5.0, 6.0]), np.array([7.0, 8.0]), np.array([9.0, 10.0]))
    back = decode(encode(m))
    assert (back.sender, back.seq, back.t_send_ns) == ("m2", 42, 123456789)
    for f in MasterState.FIELDS:
        np.testing.assert_array_equal(getattr(back, f), getattr(m, f))
    s = SlaveState("slave", 7, 5, np.array([0.1, 0.2]), np.zeros(2), np.array([-1.0, 1.0]))
    assert decode(encode(s)).f_e.tolist() == [-1.0, 1.0]
    raw = bytearray(encode(m))
    for mutate, reason in [(lambda b: b[:-1], "size"), (lambda b: b"XXXX" + b[4:], "magic"),
                           (lambda b: b[:4] + bytes([9]) + b[5:], "version"),
                           (lambda b: b[:6] + bytes([3]) + b[7:], "sender")]:
        with pytest.raises(DecodeError) as e:
            decode(bytes(mutate(bytes(raw))))
        assert e.value.reason == reason
    bad = MasterState("m1", 1, 0, np.array([np.nan, 0.0]), np.zeros(2), np.zeros(2), np.zeros(2), np.zeros(2))
    with pytest.raises(DecodeError) as e:
        decode(encode(bad))
    assert e.value.reason == "nonfinite"


def test_inbox_latest_value_wins_and_never_falls_back():
    box = Inbox("slave", {"m1": 2 * MS, "m2": 0})
    assert box.poll(0) == {"m1": None, "m2": None}          # zeros before the first message
    box.deliver("m1", 0, encode(_m(1, 0.1, 0)))
    box.deliver("m1", 0, encode(_m(2, 0.2, 0)))
    assert box.poll(1 * MS)["m1"] is None                    # held for d = 2 ms
    got = box.poll(2 * MS)["m1"]
    assert got.seq == 2 and got.x[0] == 0.2                  # the newest released one
    box.deliver("m1", 3 * MS, encode(_m(2, 0.9)))            # duplicate
    box.deliver("m1", 3 * MS, encode(_m(1, 0.9)))            # older: reordered
    box.deliver("m1", 3 * MS, b"garbage")
    assert box.poll(10 * MS)["m1"].x[0] == 0.2
    ch = box.channels["m1"]
    assert ch.drops == {"duplicate": 1, "reordered": 1, "size": 1}
    assert ch.received == 5 and ch.accepted == 2
    assert ch.received == ch.accepted + sum(ch.drops.values())
    stats = box.delay_stats()["m1->slave"]
    # both accepted messages were stamped at 0 and released at 2 ms: exactly the channel delay
    assert stats["mean"] == stats["max"] == pytest.approx(0.002)
