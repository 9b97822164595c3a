"""What a sweep folder's points were computed from, so that a resume never mixes two sweeps.

A sweep's rows depend on the base configuration (the file with its ``--set`` overrides), on
which keys are swept, and on ``--analytic``; not on the backend, the workers or the cluster
(the backends give the same rows, docs/stability.md section 6). ``sweep.json`` records that
*identity* under ``"base"`` before the first point runs:

* ``config_hash``: the hash of the effective base configuration with the swept keys blanked
  (their value is each point's own, so ``--set alpha=0.9 --vary alpha=...`` resumes a sweep made
  without that ``--set``);
* ``source``, ``overrides``: the file and the ``--set`` items as given (to name them in a refusal);
* ``varied``: each ``--vary`` label and the keys it sets; ``analytic``;
* ``config``: the blanked base itself, so that a refusal names the fields that differ.

A resume compares the hash, the varied keys and ``analytic``; any difference is refused with one
message (:class:`~dualtele.analysis.grid.SweepError`, exit status 2).
"""

from __future__ import annotations

import copy
import hashlib
import json
from pathlib import Path

from dualtele.analysis.grid import Axis, SweepError

SWEPT = "<swept>"        # what a swept key's value is replaced by in the identity


def identity(base: dict, axes: list[Axis], source: str, overrides: tuple[str, ...], analytic: bool) -> dict:
    blank = copy.deepcopy(base)
    for a in axes:
        for k in a.keys:
            _blank(blank, k)
    digest = hashlib.sha256(json.dumps(blank, sort_keys=True).encode()).hexdigest()[:16]
    return {"config_hash": digest, "source": source, "overrides": list(overrides),
            "varied": {a.label: list(a.keys) for a in axes}, "analytic": bool(analytic), "config": blank}


def _blank(data: dict, key: str) -> None:
    node = data
    parts = key.split(".")
    for p in parts[:-1]:
        node = node.setdefault(p, {}) if isinstance(node, dict) else {}
    if isinstance(node, dict):
        node[parts[-1]] = SWEPT


def recorded(out: Path) -> dict | None:
    """The identity recorded in ``out/sweep.json``, or None when there is none."""
    p = Path(out) / "sweep.json"
    try:
        rec = json.loads(p.read_text())
    except (OSError, ValueError):
        return None
    base = rec.get("base") if isinstance(rec, dict) else None
    return base if isinstance(base, dict) and "config_hash" in base else None


def check_resume(out: Path, old: dict | None, new: dict) -> None:
    """Refuse (SweepError) to add ``new``'s points to a folder whose rows were computed from ``old``."""
    fix = f"use another --out, or pass --overwrite to start the sweep in {out} afresh"
    if old is None:
        raise SweepError(f"{out}: holds sweep.csv rows but no record of the configuration they were computed "
                         f"from (sweep.json has no \"base\"): they cannot be resumed safely; {fix}")
    diffs = []
    if old.get("varied") != new["varied"]:
        diffs.append(f"--vary keys {', '.join(old.get('varied') or {}) or '?'} -> {', '.join(new['varied'])}")
    if bool(old.get("analytic")) != new["analytic"]:
        diffs.append(f"--analytic {'on' if old.get('analytic') else 'off'} -> {'on' if new['analytic'] else 'off'}")
    if old["config_hash"] != new["config_hash"]:
        fields = differing(old.get("config") or {}, new["config"])
        shown = "; ".join(f"{k} {_short(a)} -> {_short(b)}" for k, a, b in fields[:6])
        more = f"; and {len(fields) - 6} more" if len(fields) > 6 else ""
        diffs.append(f"base configuration {old['config_hash']} ({_origin(old)}) -> {new['config_hash']} "
                     f"({_origin(new)})" + (f": {shown}{more}" if fields else ""))
    if diffs:
        raise SweepError(f"{out}: holds a sweep of another configuration, which this one would mix with: "
                         f"{'; '.join(diffs)}; {fix}")


def _origin(ident: dict) -> str:
    sets = " ".join(f"--set {o}" for o in ident.get("overrides") or [])
    return f"{ident.get('source', '?')}{' ' + sets if sets else ''}"


def _short(v) -> str:
    s = json.dumps(v) if not isinstance(v, str) else v
    return s if len(s) <= 40 else s[:37] + "..."


_MISSING = "(not set)"


def differing(a, b, prefix: str = "") -> list[tuple[str, object, object]]:
    """The dotted keys whose values differ between two plain configs, with both values."""
    if isinstance(a, dict) and isinstance(b, dict):
        out = []
        for k in list(a) + [k for k in b if k not in a]:
            out += differing(a.get(k, _MISSING), b.get(k, _MISSING), f"{prefix}{k}.")
        return out
    return [] if a == b else [(prefix.rstrip("."), a, b)]
