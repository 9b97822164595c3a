"""The comparison's table and figures (`dualtele compare`, analysis/compare.py): one PNG per
objective of eqs. 4-9 with every scheme overlaid, and the Markdown table."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from dualtele.io.metrics import OBJECTIVES  # noqa: E402
from dualtele.schemes import registry  # noqa: E402
from dualtele.topology import signal, symbol, tex  # noqa: E402

PALETTE = tuple(f"tab:{c}" for c in ("blue", "orange", "green", "red", "purple", "brown", "pink", "gray", "olive",
                                     "cyan"))          # matplotlib's tab10, a qualitative palette


def scheme_colours(schemes) -> dict[str, str]:
    """A distinct colour per scheme: a scheme that declares a colour keeps it (schemes/); the
    others, in the order of their names, take the palette's colours that no declared one has,
    in the palette's order (then tab20's lighter shades, then again from the start)."""
    declared = {s.name: s.colour for s in registry.load_all() + registry.loaded() if s.colour}
    free = [c for c in PALETTE if c not in declared.values()]
    free += list(plt.get_cmap("tab20").colors[1::2])
    out = {s: declared[s] for s in schemes if s in declared}
    for i, s in enumerate(sorted(set(schemes) - set(out))):
        out[s] = free[i % len(free)]
    return out


def objective_figures(entries: list[dict], out: Path, title: str) -> list[Path]:
    """`<objective>.png` per objective: per axis the actual (solid) and desired (dashed) signal
    of every scheme, and below them the error."""
    paths = []
    colours = scheme_colours([e["scheme"] for e in entries])
    for name, (node, a, d) in OBJECTIVES.items():
        act, des, unit = tex(symbol(node, a)), tex(symbol(node, d)), signal(node, a).unit
        fig, axes = plt.subplots(2, 2, figsize=(12, 7), sharex=True)
        for i, e in enumerate(entries):
            if "series" not in e:
                continue
            s, col = e["series"][name], colours[e["scheme"]]
            z = 2 + len(entries) - i                      # the first scheme listed drawn on top
            for j, ax in enumerate("xy"):
                axes[0, j].plot(s["t"], s[f"actual_{ax}"], color=col, lw=1.2, label=e["scheme"], zorder=z)
                axes[0, j].plot(s["t"], s[f"desired_{ax}"], "--", color=col, lw=0.8, zorder=z)
                axes[1, j].plot(s["t"], np.asarray(s[f"actual_{ax}"]) - np.asarray(s[f"desired_{ax}"]), color=col,
                                lw=1.0, label=e["scheme"], zorder=z)
        for j, ax in enumerate("xy"):
            axes[0, j].set_ylabel(f"${act}$ (solid), ${des}$ (dashed), {ax} [{unit}]")
            axes[1, j].set_ylabel(f"${act} - {des}$, {ax} [{unit}]")
            axes[1, j].set_xlabel("t [s]")
            for a in axes[:, j]:
                a.grid(alpha=0.3)
        axes[0, 0].legend(loc="upper right", fontsize=8)
        fig.suptitle(f"{title}: objective {name}")
        fig.tight_layout()
        p = out / f"{name}.png"
        fig.savefig(p, dpi=100)
        plt.close(fig)
        paths.append(p)
    return paths


def _f(v, fmt: str = ".3g") -> str:
    return "-" if v is None else format(v, fmt)


def free_response_cell(fr: dict | None, short: bool = False) -> str:
    """The free-response verdict with its growth rate [1/s], or, where a rate says nothing (an
    undecided response, or one decided without a fit), why in words (`short`: the reason's
    first clause, for a terminal)."""
    if not fr:
        return "-"
    if fr["verdict"] == "undecided" or fr["growth_rate"] is None:
        why = fr.get("reason") or "no rate fitted"
        return f"{fr['verdict']}: {why.split(':')[0] if short else why}"
    return f"{fr['verdict']} ({fr['growth_rate']:+.3f})"


def free_response_notes(entries: list[dict]) -> list[str]:
    """What the free responses changed of the config (a replayed hand), each said once."""
    notes = [(e.get("free_response") or {}).get("note") for e in entries]
    return list(dict.fromkeys(n for n in notes if n))


def table_markdown(entries: list[dict]) -> str:
    """One row per scheme: within limits, the free-response verdict (growth rate, 1/s), NRMSE
    of the six objectives, peak forces, the hands' and the environment's work, TDPA's
    dissipation and the lowest channel balance."""
    head = ("| scheme | within limits | free response (growth rate 1/s) | " + " | ".join(f"NRMSE {o}" for o in OBJECTIVES)
            + " | peak F_h1 / F_h2 / F_e [N] | hands' work [J] | env. work [J] | dissipated [J] | min channel balance [J] |")
    rows = [head, "|" + "---|" * (head.count("|") - 1)]
    for e in entries:
        if "error" in e:
            rows.append(f"| {e['scheme']} | failed: {e['error']} |" + " |" * (head.count("|") - 3))
            continue
        verdict = free_response_cell(e.get("free_response"))
        pk = e["peak_force_N"]
        en = e["energy_J"]
        diss = sum(e["dissipated_J"].values()) if "dissipated_J" in e else None
        bal = min(e["channel_balance_min_J"].values()) if "channel_balance_min_J" in e else None
        rows.append(f"| {e['scheme']} | {'yes' if e['within_limits'] else 'no'} | {verdict} | "
                    + " | ".join(_f(e["nrmse"][o]) for o in OBJECTIVES)
                    + f" | {_f(pk['F_h1'])} / {_f(pk['F_h2'])} / {_f(pk['F_e'])} | {_f(en['hand_m1'] + en['hand_m2'])}"
                    f" | {_f(en['environment'])} | {_f(diss)} | {_f(bal)} |")
    rows += [f"\nFree response: {n}." for n in free_response_notes(entries)]
    return "\n".join(rows)
