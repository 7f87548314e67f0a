"""What holds the undecided boxes of a certifier run: which constraints are near-active on them.

:func:`pending_report` classifies the pending boxes of an undecided :func:`~navsym.certify.certify`
run (``CertifyResult.pending``) by the sensing constraints that can be active on them (a box
where every agent is >= d from every other agent, every obstacle and the wall is closed by rule 2,
so every pending box has at least one of them) and by how far the enclosure is from the values
of S sampled on the box.  It is a diagnosis (evidence, sampled), not part of any proof.

Categories of a box (an agent "senses" a constraint when the box allows its distance below d):

* ``wall``: some agent may be within d of the workspace boundary (||q_i|| > R - d on the box);
* ``obstacle``: some agent may be within d of an obstacle;
* ``pair``: some pair of agents may be within d of each other;
* ``formation``: gamma_d's enclosure on the box reaches below ``formation_gamma`` (the
  neighbourhood of the formation set, where S tends to 0);
* ``negative_sample``: S < 0 was sampled on the box (a witness candidate, the k is too small
  there), ``enclosure_gap``: every sample is > 0 but the enclosure's lower end is <= 0 (the
  enclosure, not S, holds the box).
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["pending_report", "describe_pending"]


def _sq_range(lo, hi, p):
    """Range of ||x - p||^2 over the boxes [lo, hi] (B, n) (float, diagnosis only)."""
    dl, dh = lo - p, hi - p
    mn = np.where((dl < 0) & (dh > 0), 0.0, np.minimum(np.abs(dl), np.abs(dh)))
    mx = np.maximum(np.abs(dl), np.abs(dh))
    return (mn ** 2).sum(-1), (mx ** 2).sum(-1)


def pending_report(scenario, region, coordinates: str, pending: list, dom_lo, dom_hi, k: float,
                   samples: int = 8, max_boxes: int = 4000, seed: int = 0,
                   formation_gamma: float | None = None) -> dict[str, Any]:
    """Classify the pending boxes (blocks ``(lo, hi, ids, lower)`` as in the engine's stack).

    Returns a JSON-ready dict: ``boxes``, ``volume`` (share of the domain), per category the share
    of the pending volume and of the boxes (``volume_share``, ``box_share``), the combinations
    that hold most volume (``top``), the distribution of the enclosure lower ends and, on up to
    ``max_boxes`` boxes (the largest first), sampled minima of S.
    """
    from ..model import symbolic_functions

    blocks = [b for b in pending if len(b[0])]
    if not blocks:
        return {"boxes": 0, "volume": 0.0}
    lo = np.concatenate([b[0] for b in blocks])
    hi = np.concatenate([b[1] for b in blocks])
    lower = np.concatenate([b[3] for b in blocks])
    dom_lo, dom_hi = np.asarray(dom_lo, float), np.asarray(dom_hi, float)
    dom_w = dom_hi - dom_lo
    vol = np.prod((hi - lo) / dom_w, axis=1)
    sc = scenario
    N, n = sc.n_agents, sc.dim
    Dq = (N - 1) * n if coordinates == "relative" else N * n
    B = len(lo)
    ql, qh = lo[:, :Dq].reshape(B, -1, n), hi[:, :Dq].reshape(B, -1, n)
    if coordinates == "relative":
        z = np.zeros((B, 1, n))
        ql, qh = np.concatenate([z, ql], 1), np.concatenate([z, qh], 1)
    d2 = sc.d ** 2
    cats = {c: np.zeros(B, bool) for c in ("wall", "obstacle", "pair", "formation")}
    agents_wall = np.zeros(B, int)
    if coordinates != "relative":
        for a in range(N):
            _, mx = _sq_range(ql[:, a], qh[:, a], np.zeros(n))
            w = mx > (sc.R - sc.d) ** 2
            cats["wall"] |= w
            agents_wall += w
    for a in range(N):
        for p in np.asarray(sc.obstacles, float).reshape(-1, n):
            mn, _ = _sq_range(ql[:, a], qh[:, a], p)
            cats["obstacle"] |= mn < d2
        for b in range(a + 1, N):
            mn = _pair_min(ql[:, a], qh[:, a], ql[:, b], qh[:, b])
            cats["pair"] |= mn < d2
    # gamma_d range on the box (its own quadratic: lower end by sampling corners is not a bound;
    # for a diagnosis the float interval extension is enough)
    g_lo = np.zeros(B)
    for i, j, c in sc.edges:
        dl = ql[:, i] - qh[:, j] - np.asarray(c)
        dh = qh[:, i] - ql[:, j] - np.asarray(c)
        mn = np.where((dl < 0) & (dh > 0), 0.0, np.minimum(np.abs(dl), np.abs(dh)))
        g_lo += (mn ** 2).sum(-1)
    if formation_gamma is None:
        formation_gamma = (0.1 * sc.d) ** 2
    cats["formation"] = g_lo < formation_gamma
    total = float(vol.sum())
    out: dict[str, Any] = {"boxes": int(B), "volume": total, "k": float(k),
                           "formation_gamma": float(formation_gamma)}
    out["categories"] = {c: {"volume_share": float(vol[m].sum() / total), "box_share": float(m.mean())}
                         for c, m in cats.items()}
    key = np.zeros(B, int)
    names = list(cats)
    for bit, c in enumerate(names):
        key |= cats[c].astype(int) << bit
    combos = []
    for v in np.unique(key):
        m = key == v
        label = "+".join(c for bit, c in enumerate(names) if v >> bit & 1) or "none"
        combos.append({"constraints": label, "volume_share": float(vol[m].sum() / total),
                       "box_share": float(m.mean())})
    out["top"] = sorted(combos, key=lambda c: -c["volume_share"])[:8]
    if coordinates != "relative":
        out["agents_near_wall"] = {str(v): float(vol[agents_wall == v].sum() / total)
                                   for v in range(N + 1) if (agents_wall == v).any()}
    fin = lower[np.isfinite(lower)]
    out["lower_end"] = {"finite_share": float(len(fin) / B),
                        "quantiles": [float(x) for x in np.quantile(fin, [0, 0.1, 0.5, 0.9, 1])] if len(fin) else None}
    # sampled S on the largest boxes (evidence): negative samples vs enclosure gap
    order = np.argsort(-vol, kind="stable")[:max_boxes]
    rng = np.random.default_rng(seed)
    f = symbolic_functions(sc)["S"]
    m = len(order)
    U = rng.random((m, samples, lo.shape[1]))
    X = lo[order, None, :] + U * (hi[order] - lo[order])[:, None, :]
    Xq = X[..., :Dq].reshape(m * samples, -1, n)
    if coordinates == "relative":
        Xq = np.concatenate([np.zeros((m * samples, 1, n)), Xq], 1)
        Xq = Xq - 0.5 * (Xq.max(1, keepdims=True) + Xq.min(1, keepdims=True))
    inside = _in_region(Xq, sc, region, coordinates)
    vals = np.full(m * samples, np.nan)
    if inside.any():
        P = Xq[inside].reshape(int(inside.sum()), -1)
        kk = np.tile([[k], [sc.K]], (1, len(P)))
        vals[inside] = np.asarray(f.map(len(P))(P.T, kk)).reshape(-1)
    vals = vals.reshape(m, samples)
    smin = np.nanmin(np.where(np.isnan(vals), np.inf, vals), axis=1)
    has = np.isfinite(smin)
    neg = has & (smin < 0)
    gap = has & (smin > 0)
    sv = vol[order]
    tot_s = float(sv.sum())
    out["sampled"] = {
        "boxes": int(m), "samples_per_box": int(samples), "volume_share_of_pending": tot_s / total,
        "no_region_sample": float(sv[~has].sum() / tot_s),
        "negative_sample": float(sv[neg].sum() / tot_s),
        "enclosure_gap": float(sv[gap].sum() / tot_s),
        "min_S_quantiles_positive": ([float(x) for x in np.quantile(smin[gap], [0, 0.1, 0.5, 0.9])]
                                     if gap.any() else None),
    }
    # per category: how the enclosure misses (sampled min > 0 but lower end <= 0)
    out["sampled_by_category"] = {
        c: {"negative_sample": float(sv[neg & cats[c][order]].sum() / tot_s),
            "enclosure_gap": float(sv[gap & cats[c][order]].sum() / tot_s)} for c in names}
    return out


def _pair_min(al, ah, bl, bh):
    dl, dh = al - bh, ah - bl
    mn = np.where((dl < 0) & (dh > 0), 0.0, np.minimum(np.abs(dl), np.abs(dh)))
    return (mn ** 2).sum(-1)


def _in_region(Q, sc, region, coordinates) -> np.ndarray:
    eps2 = region.epsilon ** 2
    ok = np.ones(len(Q), bool)
    N = sc.n_agents
    for a in range(N):
        if coordinates != "relative":
            ok &= (Q[:, a] ** 2).sum(-1) <= (sc.R - region.boundary_margin) ** 2
        for p in np.asarray(sc.obstacles, float).reshape(-1, sc.dim):
            ok &= ((Q[:, a] - p) ** 2).sum(-1) >= eps2
        for b in range(a + 1, N):
            ok &= ((Q[:, a] - Q[:, b]) ** 2).sum(-1) >= eps2
    return ok


def describe_pending(rep: dict[str, Any]) -> str:
    """One line: which constraints hold the pending volume (the largest shares)."""
    if not rep.get("boxes"):
        return "no pending boxes"
    cats = rep["categories"]
    parts = [f"{c} {100 * v['volume_share']:.0f}%" for c, v in sorted(cats.items(), key=lambda x: -x[1]["volume_share"])
             if v["volume_share"] > 0]
    s = rep.get("sampled", {})
    tail = ""
    if s:
        tail = (f"; sampled: S < 0 on {100 * s['negative_sample']:.0f}% of it, S > 0 but enclosure <= 0 on "
                f"{100 * s['enclosure_gap']:.0f}%")
    top = rep["top"][0]
    return (f"pending volume held by (agent may be within d of) {', '.join(parts)}; most: {top['constraints']} "
            f"({100 * top['volume_share']:.0f}%){tail}")
