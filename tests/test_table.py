"""The address table (runtime/table.py) and the node step called through it (runtime/step.py
`node_step_at`): the same transition as `node_step` over the arrays themselves."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import CONFIGS
from dualtele.config import load_config
from dualtele.runtime.lockstep import build_loops
from dualtele.runtime.step import for_scheme, node_step
from dualtele.runtime.table import AddressTable, view2, view3
from dualtele.topology import NODES
from dualtele.transport.memory import MemoryBus


def test_views_write_through_to_the_arrays():
    a = np.arange(6.0).reshape(2, 3)
    b = np.zeros((2, 3, 4), np.uint8)
    t = AddressTable((("a", np.float64, 2), ("b", np.uint8, 3)), [a, b])
    view2(t.tab, 0, np.float64)[1, 2] = -7.5
    view3(t.tab, 1, np.uint8)[1, 2, 3] = 200
    assert a[1, 2] == -7.5 and b[1, 2, 3] == 200 and b.sum() == 200


@pytest.mark.parametrize("arr, why", [(np.zeros((3, 2)).T, "C-contiguous"), (np.zeros((2, 3), np.int64), "float64"),
                                      (np.zeros(6), "2-d")])
def test_an_array_off_its_declaration_is_refused_by_name(arr, why):
    with pytest.raises(TypeError, match=f"'x'.*{why}"):
        AddressTable((("x", np.float64, 2),), [arr])


def _copies(a, lp):
    ch = [x.copy() for x in a.channels()]
    return (a.ni.copy(), lp.row.copy(), tuple(x.copy() for x in a.law), ch, tuple(x.copy() for x in a.grd),
            a.pub.copy())


@pytest.mark.parametrize("scheme", ["paper", "wave"])
def test_the_step_through_the_table_is_the_step_over_the_arrays(scheme):
    """Every 50th tick of a lock-step run, each node's step both ways from the same state:
    the same verdict, signal vector, counters, guard state, publish block and channel arrays."""
    cfg = load_config(CONFIGS / "paper/exp1.yaml", ["timing.duration=3", f"scheme={scheme}"])
    bus = MemoryBus()
    loops = build_loops(cfg, bus.publish, None)
    bus.attach({x: lp.inbox for x, lp in loops.items()})
    ts = int(round(cfg.timing.Ts * 1e9))
    step = for_scheme(node_step, cfg.scheme)          # the step bound to the scheme's laws
    checked = 0
    for k in range(300):
        for x in NODES:
            lp = loops[x]
            if k % 50 == 49:
                a = lp.arrays
                obs, tr = lp.core.sense()
                ni, row, law, ch, grd, pub = _copies(a, lp)
                want = step(k * ts, ni, row, law, (obs.copy(), tr.copy()), tuple(ch), grd, pub, a.chk,
                                 tuple(x.copy() for x in a.lk))
                got = a.step(k * ts, obs, tr)
                assert got == want
                for mine, theirs in [(lp.row, row), (a.ni, ni), (a.pub, pub), *zip(a.grd, grd),
                                     *zip(a.channels(), ch), *zip(a.law, law)]:
                    np.testing.assert_array_equal(mine, theirs)
                checked += 1
                a.step = lambda *args, _v=got: _v        # this tick's step is done: the loop's rest runs on
                lp.step(k * ts)
                del a.step
            else:
                lp.step(k * ts)
        bus.flush()
    assert checked == 18
