"""Every scheme's laws, each behind one integer id, and the one compiled dispatch over them.

`LAWS` lists each scheme's (master law, slave law) (docs/schemes.md); `LAW_ID[name]` is a
law's id, `LAW` the same ids by name as a namedtuple (numba freezes it into the code).
`law_tick(law_id, p, s, coef, tm, ix, obs, tr, row, t, g, safe, hold_now)` runs the law of
that id on a node's blocks (a master's law ignores hold_now): the compiled node step calls
this, so every scheme runs through the same step. The node objects (nodes/node.py) call
their law's kernel directly, which compiles only the laws a run uses.
"""

from __future__ import annotations

from collections import namedtuple

from dualtele.jit import kernel
from dualtele.nodes import direct, master, slave, tdpa, wave
from dualtele.topology import SCHEMES

SCHEME_LAWS = {"paper": (master.MASTER, slave.SLAVE), "direct": (direct.MASTER, direct.SLAVE),
               "wave": (wave.MASTER, wave.SLAVE), "tdpa": (tdpa.MASTER, tdpa.SLAVE)}
LAWS = tuple(law for s in SCHEMES for law in SCHEME_LAWS[s])
LAW_ID = {law.name: i for i, law in enumerate(LAWS)}
LAW = namedtuple("LawIds", list(LAW_ID))(*range(len(LAWS)))


def laws(scheme: str):
    """(master Law, slave Law) of a scheme."""
    if scheme not in SCHEME_LAWS:
        raise ValueError(f"unknown scheme {scheme!r} (one of {', '.join(SCHEMES)})")
    return SCHEME_LAWS[scheme]


@kernel(inline=True)
def law_tick(law_id, p, s, coef, tm, ix, obs, tr, row, t, g, safe, hold_now):
    """The tick of law `law_id` (LAW) on a node's blocks."""
    if law_id == LAW.paper_master:
        master.master_tick(p, s, coef, tm, ix, obs, tr, row, t, g, safe)
    elif law_id == LAW.paper_slave:
        slave.slave_tick(p, s, coef, tm, ix, obs, tr, row, t, g, safe, hold_now)
    elif law_id == LAW.direct_master:
        direct.direct_master_tick(p, s, coef, tm, ix, obs, tr, row, t, g, safe)
    elif law_id == LAW.direct_slave:
        direct.direct_slave_tick(p, s, coef, tm, ix, obs, tr, row, t, g, safe, hold_now)
    elif law_id == LAW.wave_master:
        wave.wave_master_tick(p, s, coef, tm, ix, obs, tr, row, t, g, safe)
    elif law_id == LAW.wave_slave:
        wave.wave_slave_tick(p, s, coef, tm, ix, obs, tr, row, t, g, safe, hold_now)
    elif law_id == LAW.tdpa_master:
        tdpa.tdpa_master_tick(p, s, coef, tm, ix, obs, tr, row, t, g, safe)
    elif law_id == LAW.tdpa_slave:
        tdpa.tdpa_slave_tick(p, s, coef, tm, ix, obs, tr, row, t, g, safe, hold_now)
