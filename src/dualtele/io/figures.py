"""PNG figures in the manner of the paper's Figs. 3-5: per axis, positions and forces, and the
sliding variable (the paper's scheme) or the slave's tracking error (a baseline scheme): what
the third row plots is io/panels.py's `third_panel`."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from dualtele.io.panels import third_panel, ylabel  # noqa: E402
from dualtele.io.timeseries import AXES  # noqa: E402
from dualtele.topology import symbol, tex  # noqa: E402

# one colour per signal, the same in every figure (and in the Rerun views)
COLOURS = {
    "x_m1": "tab:blue", "x_m2": "tab:orange", "x_s": "tab:green", "x_sd": "black",
    "F_h1": "tab:blue", "F_h1_hat": "tab:cyan", "F_h2": "tab:orange", "F_h2_hat": "gold",
    "F_e": "tab:green", "F_e_hat": "lime", "S": "tab:red",
    # desired forces (eqs. 7-9), per-channel delays and loop periods (Rerun views)
    "F_hd1": "tab:purple", "F_hd2": "tab:brown", "F_ed": "tab:pink",
    "m1->slave": "tab:blue", "m2->slave": "tab:orange", "slave->m1": "tab:green",
    "slave->m2": "tab:olive", "m2->m1": "tab:purple", "m1->m2": "tab:brown",
    "T_m1": "tab:blue", "T_m2": "tab:orange", "T_s": "tab:green",
}


def _plot(a, data: dict, node: str, name: str, ax_name: str, style: str = "-", scheme: str = "paper", **kw) -> None:
    """One axis of a node's signal, coloured and labelled by its paper symbol (topology.py)."""
    sym = symbol(node, name, scheme)
    a.plot(data[node]["t"], data[node][f"{name}_{ax_name}"], style, color=COLOURS[sym], label=f"${tex(sym)}$", **kw)


def write_figures(data: dict, out_dir: Path, title: str, scheme: str = "paper") -> list[Path]:
    """`teleoperation.png` from the nodes' columns (io/panels.py's `figure_columns(scheme)`)."""
    panel = third_panel(scheme)
    out_dir.mkdir(parents=True, exist_ok=True)
    s = data["slave"]
    fig, axes = plt.subplots(3, 2, figsize=(12, 9), sharex=True)
    for j, ax_name in enumerate(AXES):
        a = axes[0, j]
        for node in ("m1", "m2", "slave"):
            _plot(a, data, node, "x", ax_name, scheme=scheme)
        a.plot(s["t"], s[f"x_sd_{ax_name}"], "--", color=COLOURS["x_sd"], lw=1,
               label=r"$x_{sd}=\alpha x_{m1}^{d1}+(1-\alpha)x_{m2}^{d2}$")
        a.set_ylabel(f"position {ax_name} [m]")
        a = axes[1, j]
        for node in ("m1", "m2"):
            _plot(a, data, node, "F_h", ax_name, scheme=scheme)
            _plot(a, data, node, "F_h_hat", ax_name, ":", scheme=scheme)
        _plot(a, data, "slave", "F_e", ax_name, scheme=scheme)
        a.set_ylabel(f"force {ax_name} [N]")
        a = axes[2, j]
        a.plot(s["t"], s[f"{panel.signal}_{ax_name}"], color=COLOURS["S"], label=panel.label)
        a.set_ylabel(ylabel(panel, ax_name, scheme))
        a.set_xlabel("t [s]")
        for a in axes[:, j]:
            a.grid(alpha=0.3)
    for i in range(3):
        axes[i, 0].legend(loc="upper right", fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    path = out_dir / "teleoperation.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return [path]
