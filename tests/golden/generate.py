#!/usr/bin/env python
"""Write the golden outputs of the paper's configurations: every recorded column of the
three nodes, as compressed arrays, for `tests/test_golden.py`.

    python tests/golden/generate.py [--only NAME ...]

Cases: each of `configs/paper/*.yaml`, with the default force sources (masters use their
observer, the slave its sensor) and with the other source on every node (masters their
sensor, the slave its observer). The 100 Hz runs are kept whole; of the 1 kHz runs the first
`SECONDS_1KHZ` seconds. Every paper config has alpha = 0.5, where alpha and 1 - alpha are the
same number, so `ALPHA_CASES` adds runs at another alpha (made from the code whose single ticks
`tests/test_alpha.py` checks by hand). Format: `store.py`. Regenerate only for an intentional
numerical change, in a commit of its own that says why.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import store  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
HERE = Path(__file__).resolve().parent
SECONDS_1KHZ = 3.0
SOURCES = {
    "observer": [],
    "sensor": ["m1.force_source=sensor", "m2.force_source=sensor", "slave.force_source=observer"],
}
CONFIGS = ("exp1", "exp2_soft", "exp3_hard", "exp1_1khz", "exp2_soft_1khz", "exp3_hard_1khz")
# name -> (paper config, overrides): experiment 2 has three different delays, so each weight
# meets a signal of its own timing; its default force sources (the masters' observers)
ALPHA_CASES = {"exp2_soft-alpha08": ("exp2_soft", ["alpha=0.8"])}


def cases() -> dict[str, tuple[Path, list[str]]]:
    out = {}
    for c in CONFIGS:
        extra = [f"timing.duration={SECONDS_1KHZ}"] if c.endswith("1khz") else []
        for src, sets in SOURCES.items():
            out[f"{c}-{src}"] = (ROOT / "configs/paper" / f"{c}.yaml", ["output.figures=false", *extra, *sets])
    for name, (c, sets) in ALPHA_CASES.items():
        out[name] = (ROOT / "configs/paper" / f"{c}.yaml", ["output.figures=false", *sets])
    return out


def main() -> None:
    from dualtele.config import load_config
    from dualtele.runtime.lockstep import run

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", nargs="*", default=None)
    a = ap.parse_args()
    for name, (path, sets) in cases().items():
        if a.only and name not in a.only:
            continue
        cfg = load_config(path, sets)
        r = run(cfg)
        target = HERE / f"{name}.npz"
        store.save(target, r.data)
        back, _ = store.load(target)
        assert all(np.array_equal(back[n][c], r.data[n][c][::store.ROW_STEP], equal_nan=True)
                   for n in r.data for c in r.data[n]), "golden file does not read back"
        print(f"{name}: {len(r.data['slave']['t'])} rows, within_limits={r.metrics['within_limits']}, "
              f"{target.stat().st_size / 1e6:.2f} MB", file=sys.stderr)


if __name__ == "__main__":
    main()
