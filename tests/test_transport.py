"""Delay line, inbox (latest value wins, sequence checks, delay statistics) and the codec."""

import numpy as np
import pytest

from dualtele.config import Safety
from dualtele.messages.codec import DecodeError, decode, encode
from dualtele.messages.validate import limit_vectors
from dualtele.topology import payload_size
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
    return encode(sender, seq, t_ns, np.full(payload_size(sender), x))


def test_codec_round_trip_and_rejections():
    vals = np.arange(1.0, 11.0)
    raw = encode("m2", 42, 123456789, vals)
    back = decode(raw)
    assert (back.sender, back.seq, back.t_send_ns) == ("m2", 42, 123456789)
    np.testing.assert_array_equal(back.values, vals)
    assert back.field("x_meas").tolist() == [1.0, 2.0] and back.field("F_h_used").tolist() == [9.0, 10.0]
    s = decode(encode("slave", 7, 5, [0.1, 0.2, 0.0, 0.0, -1.0, 1.0]))
    assert s.field("F_e_used").tolist() == [-1.0, 1.0]
    for mutate, reason in [(lambda b: b[:-1], "size"), (lambda b: b"XXXX" + b[4:], "magic"),
                           (lambda b: b[:4] + bytes([9]) + b[5:], "version"),
                           (lambda b: b[:6] + bytes([3]) + b[7:], "sender")]:
        with pytest.raises(DecodeError) as e:
            decode(bytes(mutate(raw)))
        assert e.value.reason == reason
    with pytest.raises(DecodeError) as e:
        decode(encode("m1", 1, 0, [np.nan] + [0.0] * 9))
    assert e.value.reason == "nonfinite"


def test_inbox_latest_value_wins_and_never_falls_back():
    box = Inbox("slave", {"m1": 2 * MS, "m2": 0}, limit_vectors(Safety()))
    ch = box.channels["m1"]
    box.poll(0)
    assert ch.seq == 0 and not ch.block.any()                # zeros before the first message
    box.deliver("m1", 0, _m(1, 0.1, 0))
    box.deliver("m1", 0, _m(2, 0.2, 0))
    box.poll(1 * MS)
    assert ch.seq == 0                                       # held for d = 2 ms
    box.poll(2 * MS)
    assert ch.seq == 2 and ch.block[0] == 2 and ch.block[1] == 0.2     # the newest released one
    box.deliver("m1", 3 * MS, _m(2, 0.9))                    # duplicate
    box.deliver("m1", 3 * MS, _m(1, 0.9))                    # older: reordered
    box.deliver("m1", 3 * MS, b"garbage")
    box.poll(10 * MS)
    assert ch.block[1] == 0.2
    assert ch.drops == {"duplicate": 1, "reordered": 1, "size": 1}
    assert ch.received == 5 and ch.accepted == 2
    assert ch.received == ch.accepted + sum(ch.drops.values())
    stats = box.delay_stats()["m1->slave"]
    # both accepted messages were stamped at 0 and released at 2 ms: exactly the channel delay
    assert stats["mean"] == stats["max"] == pytest.approx(0.002)
    # the newest message of the poll that first used it, 2 ms after its send stamp
    assert stats["delivered"]["n"] == 1 and stats["delivered"]["min"] == stats["delivered"]["max"] == 2 * MS * 1e-9
