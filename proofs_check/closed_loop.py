"""Closed-loop evidence for the audit: runs of the paper's scenarios and equilibria of the flow.

Everything here is **evidence** (numerical integration, local optimisation), never proof; the
rows say so.  Definitions: docs/maths.md (claims C1 collision avoidance, C2 convergence).

* :func:`runs` -- :func:`navsym.simulate` from each built-in start at the paper's k = 1.2 and
  k = 2, plus seeded perturbed starts: stop reason, reached distances, phi monotone or not,
  and the first run that makes contact, if any;
* :func:`equilibria` -- IPOPT minimises ||u(q)||^2 from seeded starts (and from the
  Proposition IV.3 family of derivations.prop_iv3_family), Newton refines u = 0 with the
  model's Jacobian, and every point with gamma_d > 0 (not the formation) is reported with the
  eigenvalues of du/dq.  Such points lie in the set S = 0 that LaSalle's principle leaves.

The audit calls :func:`run_all`; navsym's core never imports this module.
"""

from __future__ import annotations

from typing import Any

import casadi as ca
import numpy as np

import navsym
from navsym.check import ipopt_solver
from navsym.model import NavModel

PAPER_K = (1.2, 2.0)
SCENARIOS = ("triangle", "diamond")


def _summary(tr, sc) -> dict[str, Any]:
    dmin, pair, tpair = tr.min_pair_distance()
    out = {"stop_reason": tr.stop_reason, "t_end": float(tr.t_end),
           "min inter-agent distance": float(dmin),
           "pair": None if pair is None else [sc.agent_names[pair[0]], sc.agent_names[pair[1]]],
           "min boundary distance": float(tr.min_boundary_distance()), "phi monotone": bool(tr.phi_monotone)}
    if sc.n_obstacles:
        o, who, _ = tr.min_obstacle_distance()
        out["min obstacle distance"] = float(o)
    return out


def runs(names: tuple[str, ...] = SCENARIOS, ks: tuple[float, ...] = PAPER_K, n_perturbed: int = 6,
         scale: float = 0.15, seed: int = 0, t_final: float = 30.0, backend: str = "interpreted") -> list[dict]:
    """Closed-loop runs of the built-ins at each k: the scenario's start and seeded perturbed starts.

    Parameters
    ----------
    names : tuple of str
        Built-in scenarios (loaded from their TOML files).
    ks : tuple of float
        The k values (the paper's 1.2 and 2 by default).
    n_perturbed : int
        Extra starts per (scenario, k): the scenario's start plus N(0, scale^2) noise, kept inside
        R - d and at least d/2 from every agent and obstacle.
    seed : int
        Seed of the perturbations (the same starts at every k).

    Returns
    -------
    list of dict
        One row per (scenario, k): the run from the stored start, the perturbed runs, and
        ``contact_run`` (the first run that stopped with a contact, or None).

    Example
    -------
    >>> rows = runs(("triangle",), (2.0,), n_perturbed=0)   # doctest: +SKIP
    """
    out = []
    for name in names:
        sc = navsym.load_scenario(name)
        base = navsym.build_model(sc, backend=backend)
        rng = np.random.default_rng(seed)
        starts = [sc.positions.copy()]
        tries = 0
        while len(starts) < 1 + n_perturbed and tries < 200 * (1 + n_perturbed):
            tries += 1
            q = sc.positions + rng.normal(scale=scale, size=sc.positions.shape)
            if _admissible(sc, q):
                starts.append(q)
        line = _invariant_line_start(sc)
        for k in ks:
            m = base.with_k(k)
            rows = []
            for j, q0 in enumerate(starts + ([line] if line is not None else [])):
                tr = navsym.simulate(m, q0, t_final=t_final)
                kind = "stored" if j == 0 else ("invariant line" if j == len(starts) else "perturbed")
                rows.append({"start": q0.tolist(), "stored start": j == 0, "start kind": kind, **_summary(tr, sc)})
            contact = next((r for r in rows if r["stop_reason"] in ("contact", "left_workspace")), None)
            out.append({"scenario": name, "k": float(k), "stored start run": rows[0], "runs": rows,
                        "contact_run": contact, "n_runs": len(rows),
                        "n_converged": sum(r["stop_reason"] == "converged" for r in rows),
                        "n_phi_not_monotone": sum(not r["phi monotone"] for r in rows)})
    return out


def _invariant_line_start(sc) -> np.ndarray | None:
    """Triangle: the Prop. IV.3 family's line at r = 2d (agent 1 at the midpoint of its targets, 2 and 3
    head-on).  By the mirror symmetry the line is invariant; a start on it is one of measure zero."""
    if sc.name not in ("triangle", "triangle_k1.2"):
        return None
    try:
        from navsym.derivations import prop_iv3_family as fam

        data = fam.scenario_data("triangle")
    except (ImportError, ValueError):
        return None
    return np.array([[float(v) for v in p] for p in fam.family_positions(2 * data["d"], data)], dtype=float)


def _admissible(sc, q: np.ndarray) -> bool:
    if np.any(np.linalg.norm(q, axis=1) > sc.R - sc.d):
        return False
    N = sc.n_agents
    if any(np.linalg.norm(q[i] - q[j]) < sc.d / 2 for i in range(N) for j in range(i + 1, N)):
        return False
    return not any(np.linalg.norm(q[i] - p) < sc.d / 2 for i in range(N) for p in sc.obstacles)


def _family_seeds(sc, k: float) -> list[np.ndarray]:
    """The Prop. IV.3 family points with V/X = 1 (an exact equilibrium when it exists, k > 2)."""
    if sc.name != "triangle":
        return []
    try:
        import mpmath as mp
        from navsym.derivations import prop_iv3_family as fam

        data = fam.scenario_data(sc.name)
        with mp.workdps(30):
            rr = fam.root_ratio(mp.mpf(1), mp.mpf(k), data)
        if rr is None:
            return []
        return [np.array([[float(v) for v in p] for p in fam.family_positions(float(rr), data)], dtype=float)]
    except (ImportError, ValueError):
        return []


def equilibria(name: str, k: float, n_starts: int = 24, seed: int = 0, backend: str = "interpreted",
               u_tol: float = 1e-9, formation_tol: float = 1e-6) -> dict:
    """Equilibria of q' = u(q) other than the formation (evidence: IPOPT + Newton).

    Returns
    -------
    dict
        ``equilibria``: list of {q, gamma_d, |u|, eigenvalues (real parts), n_unstable, S,
        source}; ``n_starts``, ``n_converged`` (IPOPT end points with ||u|| < u_tol).
    """
    sc = navsym.load_scenario(name)
    m: NavModel = navsym.build_model(sc, backend=backend).with_k(k)
    nx = sc.n_agents * sc.dim
    x = ca.SX.sym("q", nx)
    p = ca.DM(m.params)
    u = m.symbolic["u"](x, p)
    gd = m.symbolic["gamma_d"](x, p)
    # keep agents inside the workspace and apart; minimise ||u||^2 scaled by gamma_d so the formation
    # (u = 0, gamma_d = 0) is not the only attractor of the search
    g = [ca.sumsqr(x[i * sc.dim:(i + 1) * sc.dim]) for i in range(sc.n_agents)]
    solver = ipopt_solver("equilibria", {"x": x, "f": ca.sumsqr(u) / (gd + 1e-3), "g": ca.vertcat(*g)})
    rng = np.random.default_rng(seed)
    starts = _family_seeds(sc, k)
    while len(starts) < n_starts:
        q = rng.uniform(-sc.R + sc.d, sc.R - sc.d, size=(sc.n_agents, sc.dim))
        if _admissible(sc, q):
            starts.append(q)
    found: list[dict] = []
    n_conv = 0
    for j, q0 in enumerate(starts):
        try:
            r = solver(x0=q0.ravel(), lbg=0, ubg=(sc.R - 1e-3) ** 2)
        except RuntimeError:
            continue
        q = np.array(r["x"], dtype=float).reshape(sc.n_agents, sc.dim)
        q = _newton(m, q)
        if q is None:
            continue
        try:
            un = float(np.linalg.norm(m.u(q)))
        except navsym.SingularityError:
            continue
        if not un < u_tol:
            continue
        n_conv += 1
        gdv = float(m.gamma_d(q))
        if gdv < formation_tol:
            continue
        # equilibria come in translation families (no obstacle, away from the boundary): compare shapes
        shape = q - q.mean(axis=0)
        if any(np.allclose(shape, np.asarray(e["q"]) - np.asarray(e["q"]).mean(axis=0), atol=1e-6) for e in found):
            continue
        eig = np.linalg.eigvals(m.jac_u(q))
        dist = [float(np.linalg.norm(q[a] - q[b])) for a in range(sc.n_agents) for b in range(a + 1, sc.n_agents)]
        found.append({"q": q.tolist(), "gamma_d": gdv, "min inter-agent distance": min(dist), "|u|": un,
                      "S": float(m.S(q)),
                      "eigenvalues": sorted((complex(v) for v in eig), key=lambda c: -c.real),
                      "max real part": float(np.max(eig.real)),
                      "n_unstable": int(np.sum(eig.real > 1e-8)),
                      "source": "Prop. IV.3 family (V/X = 1)" if j < len(_family_seeds(sc, k)) else "IPOPT start"})
    return {"scenario": name, "k": float(k), "n_starts": len(starts), "n_converged": n_conv,
            "equilibria": found, "evidence": "optimised (IPOPT + Newton), not exhaustive"}


def _newton(m: NavModel, q: np.ndarray, steps: int = 30) -> np.ndarray | None:
    """Newton on u(q) = 0 with the least-squares step (du/dq is singular along translations)."""
    for _ in range(steps):
        try:
            uu = m.u(q).ravel()
            J = m.jac_u(q)
        except navsym.SingularityError:
            return None
        if np.linalg.norm(uu) < 1e-13:
            break
        dq = np.linalg.lstsq(J, -uu, rcond=None)[0]
        q = q + dq.reshape(q.shape)
    return q


def run_all(ks: tuple[float, ...] = PAPER_K, n_perturbed: int = 4, n_starts: int = 16) -> dict:
    """Runs and equilibria of the built-ins at the paper's k: the audit's closed-loop evidence."""
    return {"runs": runs(ks=ks, n_perturbed=n_perturbed),
            "equilibria": [equilibria(n, k, n_starts=n_starts) for n in SCENARIOS for k in ks],
            "strength": "evidence (numerical integration and local optimisation)"}
