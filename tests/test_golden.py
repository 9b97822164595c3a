"""The per-tick path reproduces the golden outputs of the paper's configurations.

`tests/golden/*.npz` hold every recorded column of the three nodes as the runner produced
them before the per-tick path was compiled (`tests/golden/generate.py`), and one run at
alpha = 0.8 (`exp2_soft-alpha08`, made later from the compiled path once tests/test_alpha.py's
hand-computed ticks agreed with it: at the paper's alpha = 0.5 a swapped alpha and 1 - alpha
changes nothing). Each case is run
again and every column must agree with its golden values to 1e-9 of that column's range
(the 1e-9 leaves room for floating-point reassociation in the compiled kernels — the
closed-form arm terms differ from Pinocchio's recursive algorithms in the last bits — and
nothing else: a changed equation, a tick of extra delay or a different noise draw moves the
columns by many orders more), or to 1e-15 absolute where that is larger (a column that barely
moves, such as a position along an axis the operator does not use, carries the rounding of
the home coordinates it is measured from, ~3e-17 m).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from dualtele.config import load_config
from dualtele.runtime.lockstep import run

GOLDEN = Path(__file__).resolve().parent / "golden"
sys.path.insert(0, str(GOLDEN))
import generate  # noqa: E402
import store  # noqa: E402

REL = 1e-9
CASES = generate.cases()
# The received columns were renamed when the signal declaration (topology.py) took over the
# layout: `rx_<peer>_<signal of the peer>` on every node. The golden files keep the old names.
RENAMED = {
    "m1": {"rx_x_s": "rx_slave_x_meas", "rx_F_e": "rx_slave_F_e_used", "rx_x_o": "rx_m2_x_meas",
           "rx_F_h_o": "rx_m2_F_h_used", "rx_seq_s": "rx_slave_seq", "rx_seq_o": "rx_m2_seq"},
    "m2": {"rx_x_s": "rx_slave_x_meas", "rx_F_e": "rx_slave_F_e_used", "rx_x_o": "rx_m1_x_meas",
           "rx_F_h_o": "rx_m1_F_h_used", "rx_seq_s": "rx_slave_seq", "rx_seq_o": "rx_m1_seq"},
    "slave": {f"rx_{old}_m{i}": f"rx_m{i}_{new}" for i in (1, 2)
              for old, new in (("x", "x_meas"), ("xd", "xd_meas"), ("A", "acc"), ("seq", "seq"))}
    | {"rx_F_h1": "rx_m1_F_h_used", "rx_F_h2": "rx_m2_F_h_used"},
}


def new_name(node: str, col: str) -> str:
    for old, new in RENAMED[node].items():
        if col == old or col.startswith(old + "_") and col[len(old) + 1:] in ("x", "y"):
            return new + col[len(old):]
    return col


@pytest.mark.parametrize("name", sorted(CASES))
def test_reproduces_golden(name):
    path, sets = CASES[name]
    gold, step = store.load(GOLDEN / f"{name}.npz")
    data = run(load_config(path, sets)).data
    bad = []
    for node, cols in gold.items():
        for old, want in cols.items():
            col = new_name(node, old)
            assert col in data[node], f"{node}: column {col} (golden {old}) missing"
            got = data[node][col][::step]
            assert got.shape == want.shape, f"{node}/{col}: {got.shape} rows, golden {want.shape}"
            tol = max(REL * float(np.ptp(want)), 1e-15)
            err = float(np.max(np.abs(got - want)))
            if not err <= tol:
                bad.append(f"{node}/{col}: max |error| {err:.3g} > {tol:.3g}")
    assert not bad, f"{name}: {len(bad)} columns off:\n" + "\n".join(bad[:20])
