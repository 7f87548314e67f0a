"""The equilibria section of the verify report: navsym.find_equilibria with kinds, phi, eigenvalues
and a figure, and the arb proof of each stable one (navsym.equilibrium_proof)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["equilibria_data", "equilibria_markdown", "FIGURE"]

FIGURE = "fig_equilibria.png"


def equilibria_data(model, out: Path, starts: int, seed: int = 0) -> tuple[dict[str, Any], Path]:
    """Search (the same as ``navsym equilibria`` with ``starts``), proofs of the stable ones, the figure."""
    import matplotlib.pyplot as plt

    from .equilibria import find_equilibria
    from .equilibrium_proof import prove_stable_equilibrium
    from .plot import plot_configuration

    res = find_equilibria(model, starts, seed=seed, basin_radii=())
    d = res.to_dict()
    for e, row in zip(res.equilibria, d["equilibria"]):
        row["proof"] = prove_stable_equilibrium(model, e.configuration).to_dict() if e.kind == "stable" else None
    d["summary"] = res.summary_text()
    n = max(1, len(res.equilibria))
    cols = min(n, 4)
    rows = int(np.ceil(n / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(3.2 * cols, 3.2 * rows), squeeze=False)
    for ax in axes.ravel():
        ax.axis("off")
    for ax, e in zip(axes.ravel(), res.equilibria):
        ax.axis("on")
        plot_configuration(model, e.configuration, ax=ax,
                           title=f"{e.kind}, phi {e.phi:.3g}\nmax Re(eig) {float(np.max(e.eigenvalues.real)):.3g}")
    if not res.equilibria:
        axes[0, 0].text(0.5, 0.5, f"no equilibrium other than the formation\nfound from {res.starts} starts",
                        ha="center", va="center", transform=axes[0, 0].transAxes)
    path = out / FIGURE
    fig.tight_layout()
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return d, path


def equilibria_markdown(d: dict[str, Any] | None, fig: Path | None) -> list[str]:
    if not d:
        return []
    L = ["## 5. Equilibria other than the formation", "",
         f"navsym.find_equilibria from {d['starts']} starts (the same search as `navsym equilibria`; evidence, "
         "not exhaustive). A stable one has an open basin that never reaches the formation: it refutes almost "
         "global convergence for this scenario; 'proved' means existence and stability proved in arb (Krawczyk "
         "and Lyapunov, docs/maths.md section 9).", ""]
    if d["equilibria"]:
        L += ["| # | kind | phi | gamma_d | max Re(eig) | proof |", "|---|---|---|---|---|---|"]
        for i, e in enumerate(d["equilibria"]):
            mx = max(z[0] for z in e["eigenvalues"])
            pr = e.get("proof")
            L.append(f"| {i + 1} | {e['kind']} | {e['phi']:.4g} | {e['gamma_d']:.4g} | {mx:.4g} | "
                     f"{'' if pr is None else pr['status']} |")
    else:
        L.append("None found.")
    if fig is not None:
        L += ["", f"![equilibria]({fig.name})", ""]
    return L
