"""Rule 4 (interior) of docs/certificate.md: the relative certificate of the obstacle-free problem.

Where every agent is at least d from the workspace boundary and from every obstacle, every
boundary and obstacle factor is exactly 1 and S equals S° of the same scenario without obstacles
and without the boundary term, which depends on the differences q_a - q_1 only.  One certificate of
S° > 0 in relative coordinates (boundary clearance d: the differences of such configurations lie
in its domain) then closes every such box of the absolute search at once; it is embedded in the
absolute certificate (``interior_*`` arrays) and re-checked whole by ``--recheck``.
"""

from __future__ import annotations

import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from ..region import Region
from ..scenario import Scenario

__all__ = ["interior_scenario", "interior_region", "interior_certificate"]


def interior_scenario(sc: Scenario) -> Scenario:
    """The scenario S° of rule 4: the same one without obstacles."""
    return sc.replace(obstacles=[])


def interior_region(sc: Scenario, region: Region) -> Region:
    """The region of the interior certificate: the same epsilon, boundary clearance exactly d."""
    return Region(epsilon=region.epsilon, boundary_clearance=sc.d)


def applies(sc: Scenario, region: Region, statement: str, coordinates: str) -> bool:
    """Rule 4 is useful (and allowed) for statement S in absolute coordinates with R > d."""
    return statement == "S" and coordinates == "absolute" and sc.n_agents > 1 and sc.R > sc.d \
        and region.boundary_margin < sc.R and bool(sc.edges)


def interior_certificate(sc: Scenario, region: Region, k: float | None, k_all_above: float | None,
                         **kw: Any) -> tuple[dict[str, np.ndarray] | None, dict[str, Any]]:
    """Certify S° > 0 in relative coordinates; returns (arrays with the ``interior_`` prefix or
    None, a summary: verdict, seconds, leaves, boxes)."""
    from .engine import certify

    with tempfile.TemporaryDirectory(prefix="navsym-interior-") as tmp:
        r = certify(interior_scenario(sc), interior_region(sc, region), k=k, k_all_above=k_all_above,
                    statement="S", coordinates="relative", out=Path(tmp) / "interior.npz", interior_rule=False,
                    **kw)
        info = {"verdict": r.verdict, "seconds": round(r.seconds, 3), "leaves": r.leaves, "boxes": r.boxes,
                "undecided_fraction": r.undecided_fraction, "interrupted": bool(r.interrupted)}
        if r.verdict != "certified" or r.certificate is None:
            return None, info
        with np.load(r.certificate, allow_pickle=False) as z:
            arrays = {f"interior_{key}": z[key] for key in ("header", "split", "rule", "bound", "info")}
    return arrays, info
