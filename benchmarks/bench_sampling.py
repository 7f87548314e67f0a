"""Benchmark: S(q) for 10^6 sampled configurations of `diamond`, compiled map vs numpy.

Prints the time of navsym's BatchEvaluator (one compiled CasADi map over fixed chunks,
called through Function.buffer() on zero-copy views, over the model's symbolic S), of the
same map over the old AD form of S (sum_i <grad_i phi, grad_i phi_i> with both gradients by
CasADi's AD of phi and phi_i, built here from the model's grad_phi and grad_phi_i) and of a
hand-vectorised numpy S written here independently from the paper's formulas (2)-(12),
measured in the same run, their ratios, the SX instruction counts per sample and the
largest disagreements.

Targets (issue 5): <= 0.6 s per 10^6 samples on one core, >= 3x faster than numpy.

Run:  /work/venv/bin/python benchmarks/bench_sampling.py [--samples 1000000] [--repeat 3]
"""

from __future__ import annotations

import argparse
import time

import casadi as ca
import numpy as np

import navsym
from navsym.build import compile_functions
from navsym.check import BatchEvaluator
from navsym.region import Region


def _prox(r2: np.ndarray, d: float, lam: float) -> tuple[np.ndarray, np.ndarray]:
    """beta(r) for r^2 = r2 and d beta / d(r^2), both 1 / 0 beyond d."""
    z = r2 - d * d
    den = z * z + 1.0
    val = 1.0 - lam * z * z / den
    dval = -2.0 * lam * z / (den * den)  # d/dz of 1 - lam z^2/(z^2+1); dz/d(r^2) = 1
    inside = r2 < d * d
    return np.where(inside, val, 1.0), np.where(inside, dval, 0.0)


def numpy_S(sc: navsym.Scenario, Q: np.ndarray, k: float) -> np.ndarray:
    """S = sum_i <grad_i phi, grad_i phi_i> for Q of shape (M, N, n), vectorised over M.

    grad_i phi   = e^{-beta^(1/k)}   [grad_i gamma_d  - gamma_d  / k beta^(1/k - 1)   grad_i beta]   (12)
    grad_i phi_i = e^{-beta_i^(1/k)} [grad_i gamma_di - gamma_di / k beta_i^(1/k - 1) grad_i beta_i] (10)
    with grad_i beta = (beta / beta_i) grad_i beta_i (beta_i holds every factor that depends on q_i).
    """
    M, N, n = Q.shape
    d, lam, R = sc.d, sc.lam, sc.R
    gamma_d = np.zeros(M)
    gamma_di = np.zeros((M, N))
    ggoal = np.zeros((M, N, n))  # grad_i gamma_di = grad_i gamma_d (11)
    for i, j, c in sc.edges:
        e = Q[:, i] - Q[:, j] - c
        lab = np.einsum("mk,mk->m", e, e)
        gamma_d += lab
        gamma_di[:, i] += lab
        gamma_di[:, j] += lab
        ggoal[:, i] += 2.0 * e
        ggoal[:, j] -= 2.0 * e
    # beta_i and grad_i beta_i via logarithmic derivatives of its factors.
    beta_i = np.ones((M, N))
    dlog = np.zeros((M, N, n))  # grad_i beta_i / beta_i
    env = np.ones((M, N))  # prod over t of beta_it (boundary and obstacles)
    norms = np.sqrt(np.einsum("mik,mik->mi", Q, Q))
    rb = R - norms
    vb, _ = _prox(rb * rb, d, lam)
    z = rb * rb - d * d
    den = z * z + 1.0
    # d beta_i0 / d q_i = beta'(r^2) * 2 r * (-q_i / |q_i|) with r = R - |q_i|.
    dvb = np.where(rb < d, -2.0 * lam * z / (den * den), 0.0) * 2.0 * rb
    env *= vb
    unit = Q / np.maximum(norms, 1e-300)[..., None]
    with np.errstate(divide="ignore", invalid="ignore"):
        dlog += (-(dvb / vb))[..., None] * unit
        for p in sc.obstacles:
            e = Q - p
            v, dv = _prox(np.einsum("mik,mik->mi", e, e), d, lam)
            env *= v
            dlog += (2.0 * dv / v)[..., None] * e
        beta_i *= env
        pair = np.ones(M)
        for i in range(N):
            for j in range(i + 1, N):
                e = Q[:, i] - Q[:, j]
                v, dv = _prox(np.einsum("mk,mk->m", e, e), d, lam)
                beta_i[:, i] *= v
                beta_i[:, j] *= v
                pair *= v
                g = (2.0 * dv / v)[:, None] * e
                dlog[:, i] += g
                dlog[:, j] -= g
        beta = np.prod(env, axis=1) * pair
        grad_bi = beta_i[..., None] * dlog
        grad_b = beta[:, None, None] * dlog  # (beta / beta_i) grad_i beta_i
        pb = beta ** (1.0 / k)
        pbi = beta_i ** (1.0 / k)
        gphi = np.exp(-pb)[:, None, None] * (ggoal - (gamma_d * pb / beta / k)[:, None, None] * grad_b)
        gphii = np.exp(-pbi)[..., None] * (ggoal - (gamma_di * pbi / beta_i / k)[..., None] * grad_bi)
    return np.einsum("mik,mik->m", gphi, gphii)


def ad_form_S(model: navsym.NavModel, chunk: int) -> tuple[ca.Function, ca.Function]:
    """The old AD form of S, per sample and as a compiled map over ``chunk`` columns."""
    N, n = model.n_agents, model.dim
    q, p = ca.SX.sym("q", N * n), ca.SX.sym("p", 2)
    a, b = model.symbolic["grad_phi"](q, p), model.symbolic["grad_phi_i"](q, p)
    S = ca.dot(a, b)  # = sum_i <grad_i phi, grad_i phi_i>
    point = ca.Function("bench_S_ad", [q, p], [S], ["q", "p"], ["S"], {"cse": True})
    name = f"bench_S_ad_map_{chunk}"
    mapped = point.map(name, "serial", chunk, [1], [])
    funcs, _ = compile_functions([mapped], name=name)
    return point, funcs[name]


def run_map(f: ca.Function, Q: np.ndarray, p: np.ndarray, out: np.ndarray) -> None:
    """Evaluate the map ``f`` (chunk columns) over the rows of Q into out (len(Q) a multiple of chunk)."""
    buf, trig = f.buffer()
    pp = np.array(p, dtype=float)
    buf.set_arg(1, memoryview(pp))
    C = f.size2_in(0)  # the map's columns
    for a in range(0, len(Q), C):
        buf.set_arg(0, memoryview(Q[a:a + C]))
        buf.set_res(0, memoryview(out[a:a + C]))
        trig()


def best_of(f, repeat: int) -> float:
    best = np.inf
    for _ in range(repeat):
        t = time.perf_counter()
        f()
        best = min(best, time.perf_counter() - t)
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=1_000_000)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--scenario", default="diamond")
    args = ap.parse_args()
    sc = navsym.load_scenario(args.scenario)
    model = navsym.build_model(sc)
    Q = Region(epsilon=sc.d / 10).sample(sc, args.samples, seed=0)
    k = sc.k
    ev = BatchEvaluator(model, outputs="S")  # the model's symbolic S
    ad_point, ad_map = ad_form_S(model, ev.chunk)
    out = np.empty((len(Q), 1))
    ev(Q[:10], k=k)  # warm
    M_ad = len(Q) - len(Q) % ev.chunk  # whole chunks only (the BatchEvaluator pads the rest)
    t_ad = best_of(lambda: run_map(ad_map, Q[:M_ad], model.params, out), args.repeat)
    S_ad = out[:M_ad, 0].copy()
    t_cas = best_of(lambda: ev(Q, k=k, out=out), args.repeat)
    S_cas = out[:, 0].copy()
    block = 1 << 16  # numpy in blocks, so its temporaries stay in cache (its best case)

    def run_numpy():
        return np.concatenate([numpy_S(sc, Q[a:a + block], k) for a in range(0, len(Q), block)])

    t_np = best_of(run_numpy, args.repeat)
    S_np = run_numpy()
    err = np.max(np.abs(S_np - S_cas) / (1.0 + np.abs(S_cas)))
    err_ad = np.max(np.abs(S_ad - S_cas[:M_ad]) / (1.0 + np.abs(S_cas[:M_ad])))
    per_million = 1e6 / len(Q)
    n_s, n_ad = model.symbolic["S"].n_instructions(), ad_point.n_instructions()
    print(f"scenario {sc.name}: {len(Q)} samples of S (region epsilon = d/10), best of {args.repeat}, one core")
    print(f"  navsym BatchEvaluator, the model's S (compiled map, chunk {ev.chunk}, buffer, zero-copy): "
          f"{t_cas:.3f} s = {t_cas * per_million:.3f} s per 10^6  (target <= 0.6 s)")
    print(f"  the same map over the old AD form of S ({M_ad} samples, whole chunks):            "
          f"{t_ad:.3f} s = {t_ad * len(Q) / M_ad * per_million:.3f} s per 10^6")
    print(f"  hand-vectorised numpy (blocks of {block}):                                          "
          f"{t_np:.3f} s = {t_np * per_million:.3f} s per 10^6")
    print(f"  ratio numpy / navsym: {t_np / t_cas:.2f}x  (target >= 3x); old AD form / navsym: "
          f"{t_ad * len(Q) / M_ad / t_cas:.2f}x")
    print(f"  SX instructions per sample: the model's S {n_s}, the old AD form {n_ad}")
    print(f"  max |S_numpy - S_navsym| / (1 + |S|): {err:.2e}; old AD form vs navsym: {err_ad:.2e}")
    if not (err < 1e-8 and err_ad < 1e-10):
        raise SystemExit("the implementations disagree")


if __name__ == "__main__":
    main()
