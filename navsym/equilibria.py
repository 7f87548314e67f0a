"""Equilibria of the closed loop other than the formation: u(q) = 0 with gamma_d(q) > 0.

These are the points the convergence argument has to exclude (the flow can stop there).  They
are found by Levenberg-Marquardt on ||u(q)||^2 with the model's exact Jacobian ``jac_u``
(steps that leave the domain of u are rejected) from many collision-free starts and from the
end points of the closed-loop runs from those starts that stall, refined by Newton steps
(least-squares solves with ``jac_u``, which handle the singular translation directions) to a
residual near machine precision, and deduplicated (modulo translation when translation is a
symmetry).

Classification by the eigenvalues of ``jac_u`` (the linearisation of q' = u(q)):

* when translation is a symmetry at that point (no obstacles and every agent farther than d
  from the boundary, so the boundary term is inactive), u is unchanged by moving all agents
  together, ``jac_u`` maps the n translation directions to 0, and the remaining eigenvalues are
  those of Q^T jac_u Q with Q an orthonormal basis of their complement (the block triangular
  form in the basis [translations, Q]);
* ``stable``: every remaining real part < -tol; ``unstable``: all > tol; ``saddle``: some > tol
  and not all (whatever the others are: a positive real eigenvalue makes it unstable);
  ``degenerate``: none > tol and some |real part| <= tol (tol = 1e-7 max |lambda|).

For stable equilibria the basin is estimated by simulation: random starts at a few distances
from the point, and the share that comes back to it (evidence, sampling).

This is evidence (local optimisation from finitely many starts): equilibria that no start
reaches are missed, and "none found" does not prove that there are none.

Uses from the model: ``model.u``, ``model.jac_u``, ``model.gamma_d``, ``model.phi`` and
``model.scenario``.

Example
-------
>>> import navsym
>>> m = navsym.build_model(navsym.load_scenario("triangle"))
>>> res = navsym.find_equilibria(m, starts=20, seed=0)        # doctest: +SKIP
>>> all(e.residual < res.residual_tol for e in res.equilibria)   # doctest: +SKIP
True
"""

from __future__ import annotations

import dataclasses
import math
import time
from typing import Any

import numpy as np

from .errors import ParameterError, SingularityError
from .falsify import SearchSpace
from .model import NavModel
from .simulate import simulate

__all__ = ["Equilibrium", "EquilibriaResult", "find_equilibria", "classify", "translation_symmetric"]


@dataclasses.dataclass
class Equilibrium:
    """One equilibrium u(q) = 0 with gamma_d > 0.

    Attributes
    ----------
    configuration : ndarray, shape (N, n)
    phi, gamma_d, residual : float
        residual = ||u(q)||_2.
    eigenvalues : ndarray of complex
        Of jac_u with the translation directions removed (when translation is a symmetry).
    kind : str
        "stable", "saddle", "unstable" or "degenerate".
    translation_removed : bool
    basin : list of dict or None
        For stable ones: ``radius``, ``samples``, ``returned`` (runs ending within 1e-3 of the point).
    hits : int
        How many starts converged to it.
    """

    configuration: np.ndarray
    phi: float
    gamma_d: float
    residual: float
    eigenvalues: np.ndarray
    kind: str
    translation_removed: bool
    hits: int = 1
    basin: list[dict[str, Any]] | None = None

    def to_dict(self) -> dict[str, Any]:
        return {"configuration": self.configuration.tolist(), "phi": self.phi, "gamma_d": self.gamma_d,
                "residual": self.residual,
                "eigenvalues": [[float(z.real), float(z.imag)] for z in self.eigenvalues],
                "kind": self.kind, "translation_removed": self.translation_removed, "hits": self.hits,
                "basin": self.basin}


@dataclasses.dataclass
class EquilibriaResult:
    """What :func:`find_equilibria` found (evidence: local optimisation from ``starts`` starts)."""

    scenario: Any
    equilibria: list[Equilibrium]
    starts: int
    tried: int
    converged_to_formation: int
    failed: int
    residual_tol: float
    seconds: float
    seed: int

    def to_dict(self) -> dict[str, Any]:
        return {"scenario": self.scenario.name, "k": self.scenario.k, "starts": self.starts, "tried": self.tried,
                "equilibria": [e.to_dict() for e in self.equilibria],
                "converged_to_formation": self.converged_to_formation, "failed": self.failed,
                "residual_tol": self.residual_tol, "seed": self.seed, "seconds": self.seconds,
                "evidence": "local optimisation from random starts (equilibria not reached are missed)",
                "eigenvalues_format": "[real, imag] of jac_u, translation directions removed where a symmetry"}

    def summary_text(self) -> str:
        sc = self.scenario
        lines = [f"equilibria of {sc.name} (k = {sc.k:g}) other than the formation: {len(self.equilibria)} found "
                 f"from {self.starts} starts + stalled run ends ({self.tried} tried: "
                 f"{self.converged_to_formation} reached the formation, "
                 f"{self.tried - self.converged_to_formation - self.failed} reached a non-formation equilibrium, "
                 f"{self.failed} did not converge) in "
                 f"{self.seconds:.3g} s; residual ||u|| < {self.residual_tol:g}"]
        for idx, e in enumerate(self.equilibria):
            re = np.sort(e.eigenvalues.real)
            lines.append(f"  #{idx + 1} {e.kind:10s} phi {e.phi:.6g}, gamma_d {e.gamma_d:.6g}, ||u|| {e.residual:.2e}, "
                         f"Re(eig) in [{re[0]:.4g}, {re[-1]:.4g}], hits {e.hits}")
            lines.append("     q = " + "; ".join(f"({', '.join(f'{x:.6f}' for x in row)})" for row in e.configuration))
            for b in e.basin or []:
                lines.append(f"     basin: {b['returned']}/{b['samples']} starts at distance {b['radius']:g} return")
        lines.append("(evidence from local optimisation; 'none found' is not a proof that there are none)")
        return "\n".join(lines) + "\n"


def translation_symmetric(model: NavModel, q: np.ndarray) -> bool:
    """True if moving all agents together leaves u unchanged near q: no obstacles, boundary term inactive."""
    sc = model.scenario
    Q = np.asarray(q, dtype=float).reshape(sc.n_agents, sc.dim)
    return sc.n_obstacles == 0 and bool(np.all(sc.R - np.linalg.norm(Q, axis=1) > sc.d))


def classify(model: NavModel, q: np.ndarray, tol: float = 1e-7) -> tuple[np.ndarray, str, bool]:
    """(eigenvalues, kind, translation_removed) of the linearisation q' = jac_u(q) (q - q*).

    Example
    -------
    >>> eig, kind, removed = classify(m, q_star)     # doctest: +SKIP
    """
    sc = model.scenario
    N, n = sc.n_agents, sc.dim
    J = model.jac_u(q)
    removed = translation_symmetric(model, q)
    if removed:
        T = np.zeros((N * n, n))
        for a in range(n):
            T[a::n, a] = 1.0 / math.sqrt(N)
        # Orthonormal complement of the translations: the last N n - n left singular vectors.
        U, _, _ = np.linalg.svd(T, full_matrices=True)
        Qc = U[:, n:]
        J = Qc.T @ J @ Qc
    eig = np.linalg.eigvals(J)
    scale = max(1e-300, float(np.max(np.abs(eig)))) if eig.size else 1.0
    re = eig.real
    pos = re > tol * scale
    neg = re < -tol * scale
    # a positive real part decides "unstable"/"saddle" whatever the near-zero ones are;
    # "degenerate" only when no eigenvalue is clearly positive and some is near zero
    if np.any(pos):
        kind = "unstable" if np.all(pos) else "saddle"
    elif np.all(neg):
        kind = "stable"
    else:
        kind = "degenerate"
    return eig[np.argsort(eig.real)], kind, removed


def _inside(model: NavModel, q: np.ndarray) -> bool:
    return bool(np.all(np.linalg.norm(q, axis=1) < model.scenario.R))


def _residual(model: NavModel, q: np.ndarray) -> float:
    """||u(q)||_2, inf where u is undefined or q outside the workspace."""
    if not _inside(model, q):
        return math.inf
    try:
        return float(np.linalg.norm(model.u(q)))
    except SingularityError:
        return math.inf


def _levenberg_marquardt(model: NavModel, q: np.ndarray, iters: int = 200) -> tuple[np.ndarray, float]:
    """Minimise ||u(q)||^2 by Levenberg-Marquardt with exact jac_u, never leaving the domain of u.

    A trial step that leaves the workspace or reaches a contact (u undefined) counts as a failed
    step (the damping grows), so the iterates stay where u is defined; the last iterations, with
    the damping ~0, are Gauss-Newton / Newton steps (least-squares solves, which handle the
    singular translation directions), converging quadratically to a residual near round-off.
    """
    best_r = _residual(model, q)
    mu = 1e-3
    for _ in range(iters):
        if best_r == 0.0 or not math.isfinite(best_r):
            break
        try:
            u = model.u(q).ravel()
            J = model.jac_u(q)
        except SingularityError:
            break
        JtJ, g = J.T @ J, J.T @ u
        improved = False
        for _ in range(30):
            step = np.linalg.solve(JtJ + mu * np.diag(np.maximum(np.diag(JtJ), 1e-12)), g) if mu > 0 else \
                np.linalg.lstsq(J, u, rcond=None)[0]
            cand = q - step.reshape(q.shape)
            r = _residual(model, cand)
            if r < best_r:
                q, best_r, improved = cand, r, True
                mu = max(mu / 10.0, 1e-14)
                break
            mu *= 10.0
        if not improved:
            break
    # Polish: plain Newton (least-squares) steps while they still reduce the residual.
    for _ in range(10):
        try:
            step = np.linalg.lstsq(model.jac_u(q), model.u(q).ravel(), rcond=None)[0]
        except SingularityError:
            break
        cand = q - step.reshape(q.shape)
        r = _residual(model, cand)
        if not r < best_r:
            break
        q, best_r = cand, r
    return q, best_r


def _canonical(model: NavModel, q: np.ndarray) -> np.ndarray:
    return q - q.mean(axis=0) if translation_symmetric(model, q) else q


def find_equilibria(
    model: NavModel,
    starts: int = 50,
    *,
    seed: int = 0,
    residual_tol: float = 1e-10,
    gamma_tol: float = 1e-8,
    clearance: float | None = None,
    dedup_tol: float = 1e-6,
    basin_radii: tuple[float, ...] = (0.01, 0.05),
    basin_samples: int = 8,
    basin_t_final: float = 60.0,
) -> EquilibriaResult:
    """Equilibria u(q) = 0 other than the formation (gamma_d > gamma_tol), from ``starts`` random starts.

    Parameters
    ----------
    model : NavModel
    starts : int
        Random collision-free starts (the scenario's own start is tried first, in addition).
    seed : int
    residual_tol : float
        An equilibrium is reported only if ||u(q)||_2 < residual_tol after refinement.
    gamma_tol : float
        Points with gamma_d <= gamma_tol are the formation and are not reported.
    clearance : float, optional
        Of the random starts (default d / 4).
    dedup_tol : float
        Two points closer than this (max norm; modulo translation where it is a symmetry) are one.
    basin_radii, basin_samples, basin_t_final
        The basin estimate of stable equilibria (empty radii to skip).

    Returns
    -------
    EquilibriaResult

    Raises
    ------
    ParameterError
        For a bad count or tolerance.
    """
    t0 = time.perf_counter()
    if not isinstance(model, NavModel):
        from .sparse import SparseModel

        if isinstance(model, SparseModel):  # IPOPT on the whole-model symbolic grad phi / u
            raise ParameterError(f"find_equilibria needs the dense model (IPOPT with the whole-model symbolic "
                                 f"u and its Jacobian), not built for {model.n_agents} agents; a sparse root "
                                 "finder is not implemented")
        raise ParameterError(f"find_equilibria needs a NavModel, got {type(model).__name__}")
    if isinstance(starts, bool) or not isinstance(starts, (int, np.integer)) or starts < 1:
        raise ParameterError(f"argument --starts: a positive integer, got {starts!r}")
    for flag, v in (("residual_tol", residual_tol), ("gamma_tol", gamma_tol), ("dedup_tol", dedup_tol)):
        if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
            raise ParameterError(f"{flag} must be a positive number, got {v!r}")
    sc = model.scenario
    N, n = sc.n_agents, sc.dim
    space = SearchSpace(sc, clearance=clearance)
    rng = np.random.default_rng(seed)
    X0 = np.vstack([sc.positions.reshape(1, -1), space.sample(rng, int(starts))])
    found: list[Equilibrium] = []
    canon: list[np.ndarray] = []
    n_formation = n_failed = 0

    # Each start is tried as drawn and at the end of its closed-loop run when that run stalls
    # (the flow leads to the stable equilibria; Levenberg-Marquardt from random points to saddles).
    candidates = []
    for x0 in X0:
        q0 = x0.reshape(N, n)
        candidates.append(q0)
        try:
            tr = simulate(model, q0, t_final=basin_t_final, stop_when_converged=True)
        except (ParameterError, SingularityError):
            continue
        if tr.stop_reason == "time_limit":
            candidates.append(tr.final_positions.copy())

    for q0 in candidates:
        q, r = _levenberg_marquardt(model, q0)
        if not (r < residual_tol and np.all(np.isfinite(q))):
            n_failed += 1
            continue
        if np.any(np.linalg.norm(q, axis=1) >= sc.R):
            n_failed += 1
            continue
        g = model.gamma_d(q)
        if g <= gamma_tol:
            n_formation += 1
            continue
        c = _canonical(model, q)
        dup = next((i for i, y in enumerate(canon) if np.max(np.abs(c - y)) < dedup_tol), None)
        if dup is not None:
            found[dup].hits += 1
            if r < found[dup].residual:
                found[dup].configuration, found[dup].residual = q, r
            continue
        eig, kind, removed = classify(model, q)
        found.append(Equilibrium(configuration=q, phi=model.phi(q), gamma_d=g, residual=r, eigenvalues=eig,
                                 kind=kind, translation_removed=removed))
        canon.append(c)
    for e in found:
        if e.kind == "stable" and basin_radii:
            e.basin = _basin(model, e, space, rng, basin_radii, basin_samples, basin_t_final)
    found.sort(key=lambda e: e.phi)
    return EquilibriaResult(scenario=sc, equilibria=found, starts=int(X0.shape[0]), tried=len(candidates),
                            converged_to_formation=n_formation, failed=n_failed, residual_tol=residual_tol,
                            seconds=time.perf_counter() - t0, seed=int(seed))


def _basin(model, e: Equilibrium, space: SearchSpace, rng, radii, samples, t_final) -> list[dict[str, Any]]:
    """Share of random starts at distance r from a stable equilibrium whose run ends within 1e-3 of it."""
    out = []
    q_star = e.configuration
    c_star = _canonical(model, q_star)
    for r in radii:
        ok = total = 0
        for _ in range(samples * 10):
            if total >= samples:
                break
            v = rng.normal(size=q_star.size)
            q0 = q_star + r * (v / np.linalg.norm(v)).reshape(q_star.shape)
            if space.violation(q0) > 0.0:
                continue
            total += 1
            tr = simulate(model, q0, t_final=t_final, stop_when_converged=True)
            qf = tr.final_positions
            if tr.stop_reason in ("time_limit", "converged") and \
                    np.max(np.abs(_canonical(model, qf) - c_star)) < 1e-3:
                ok += 1
        out.append({"radius": float(r), "samples": total, "returned": ok})
    return out
