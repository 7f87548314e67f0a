"""Time to simulate each built-in: navsym.simulate vs scipy solve_ivp on a hand-written numpy RHS.

The numpy right-hand side below implements MATH.md's controller u_i = -K grad_i phi_i
by hand (analytic gradients, no CasADi), so it is also an independent check of the
dynamics: both runs must reach the same final state to 1e-6.  Same tolerances
(rtol 1e-6, atol 1e-9), same span [0, 20], no convergence stop (the whole span is
integrated by both).  navsym's time includes its recording of phi, phi_i, S and
the distances at every step.  Ratios are measured in this one run.

    /work/venv/bin/python benchmarks/bench_simulate.py

The second table is the issue-11 target: a ``diamond`` run with every event check on (contact
along each step's path, leaving the workspace; the whole span, no convergence stop) against
CasADi's adaptive explicit RK integrator (``integrator("erk")``, Dormand-Prince 5(4), no events,
no recording) on the same SX right-hand side, compiled with the same -O1, in the same run; the
ratio is best-of-N navsym / best-of-N erk (target <= 2).
"""

from __future__ import annotations

import time

import numpy as np
from scipy.integrate import solve_ivp

import navsym


def numpy_rhs(sc: navsym.Scenario):
    """u(q) for scenario sc, written directly from MATH.md with numpy (no CasADi)."""
    N, n = sc.n_agents, sc.dim
    d2, lam, R = sc.d ** 2, sc.lam, sc.R
    k, K = sc.k, sc.K
    obs = sc.obstacles
    edges = [(i, j, np.asarray(c)) for i, j, c in sc.edges]

    def prox(r2):
        """beta(r) = 1 - lam z^2/(z^2+1), z = r^2 - d^2, for r < d (else 1), and d beta / d(r^2)."""
        z = r2 - d2
        inside = r2 < d2
        b = np.where(inside, 1.0 - lam * z * z / (z * z + 1.0), 1.0)
        db = np.where(inside, -lam * 2.0 * z / (z * z + 1.0) ** 2, 0.0)
        return b, db

    A = np.array([a for a, _, _ in edges], dtype=int)
    B = np.array([b for _, b, _ in edges], dtype=int)
    C = np.array([c for _, _, c in edges]).reshape(len(edges), n)

    def u(t, y):
        # Vectorised over agents; grad beta_i = beta_i * sum of (grad factor / factor) (beta_i > 0
        # away from exact contact, which the simulation never reaches).
        q = y.reshape(N, n)
        e = q[A] - q[B] - C
        g = np.zeros(N)
        np.add.at(g, A, np.einsum("ek,ek->e", e, e))
        np.add.at(g, B, np.einsum("ek,ek->e", e, e))
        dg = np.zeros((N, n))
        np.add.at(dg, A, 2.0 * e)
        np.add.at(dg, B, -2.0 * e)
        diff = q[:, None, :] - q[None, :, :]
        bp, dbp = prox(np.einsum("ijk,ijk->ij", diff, diff))
        np.fill_diagonal(bp, 1.0)
        np.fill_diagonal(dbp, 0.0)
        logb = np.log(bp).sum(axis=1)
        dlog = np.einsum("ij,ijk->ik", dbp / bp, 2.0 * diff)
        if len(obs):
            od = q[:, None, :] - obs[None, :, :]
            bo, dbo = prox(np.einsum("ijk,ijk->ij", od, od))
            logb += np.log(bo).sum(axis=1)
            dlog += np.einsum("it,itk->ik", dbo / bo, 2.0 * od)
        norm = np.sqrt(np.einsum("ik,ik->i", q, q))
        rb = R - norm
        bb, dbb = prox(rb * rb)
        inside = rb < sc.d
        bb = np.where(inside, bb, 1.0)
        dbb = np.where(inside, dbb, 0.0)
        logb += np.log(bb)
        dlog += (dbb * 2.0 * rb / bb / norm)[:, None] * (-q)
        beta_i = np.exp(logb)
        bk = beta_i ** (1.0 / k)
        grad_beta = beta_i[:, None] * dlog
        grad = np.exp(-bk)[:, None] * (dg - ((g / k) * beta_i ** (1.0 / k - 1.0))[:, None] * grad_beta)
        return (-K * grad).ravel()

    return u


def best_of(fn, repeat: int) -> float:
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def erk_comparison(name: str = "diamond", repeat: int = 30) -> float:
    """navsym.simulate (compiled loop, events on) vs CasADi's 'erk' on the same SX u; prints and returns the ratio."""
    import casadi as ca

    sc = navsym.load_scenario(name)
    model = navsym.build_model(sc)
    nx = sc.n_agents * sc.dim
    x, p = ca.SX.sym("x", nx), ca.SX.sym("p", 2)
    integ = ca.integrator("erk_ref", "erk", {"x": x, "p": p, "ode": model.symbolic["u"](x, p)}, 0.0, 20.0,
                          {"reltol": 1e-6, "abstol": 1e-9, "jit": True, "compiler": "shell",
                           "jit_options": {"flags": ["-O1"]}})
    x0, pp = ca.DM(sc.positions.ravel()), ca.DM(model.params)
    integ(x0=x0, p=pp)
    navsym.simulate(model, stop_when_converged=False)
    t_erk, t_nav, t_py = [], [], []
    for _ in range(repeat):  # interleaved, so both see the same machine load
        t0 = time.perf_counter()
        xf = integ(x0=x0, p=pp)["xf"]
        t_erk.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        tr = navsym.simulate(model, stop_when_converged=False)
        t_nav.append(time.perf_counter() - t0)
    for _ in range(max(3, repeat // 5)):
        t0 = time.perf_counter()
        navsym.simulate(model, stop_when_converged=False, native_loop=False)
        t_py.append(time.perf_counter() - t0)
    # The jit-compiled integrator reports no statistics; an interpreted twin counts the steps.
    twin = ca.integrator("erk_count", "erk", {"x": x, "p": p, "ode": model.symbolic["u"](x, p)}, 0.0, 20.0,
                         {"reltol": 1e-6, "abstol": 1e-9})
    twin(x0=x0, p=pp)
    stats = twin.stats()
    dq = float(np.abs(np.asarray(xf).ravel() - tr.final_positions.ravel()).max())
    ratio = min(t_nav) / min(t_erk)
    print(f"\n{name}, t in [0, 20], rtol 1e-6, atol 1e-9 (best of {repeat}, interleaved):")
    n_erk = stats.get("n_steps", 0)
    print(f"  CasADi erk (no events, final state only)   {1e3 * min(t_erk):8.3f} ms  {n_erk:4d} steps")
    print(f"  navsym.simulate, compiled loop, events on  {1e3 * min(t_nav):8.3f} ms  {tr.info['n_steps']:4d} steps "
          f"({tr.info['n_rejected']} rejected), phi/S/distances recorded at every step")
    print(f"  navsym.simulate, Python loop (before)      {1e3 * min(t_py):8.3f} ms")
    print(f"  ratio navsym / erk = {ratio:.2f} (target <= 2); |x_final difference| = {dq:.1e}")
    return ratio


def main() -> None:
    rtol, atol, tf = 1e-6, 1e-9, 20.0
    print(f"{'scenario':14s} {'navsym [ms]':>12s} {'steps':>6s} {'scipy+numpy [ms]':>17s} {'nfev':>6s} "
          f"{'ratio':>7s} {'|dq_final|':>11s}  {'u check':>9s}  {'scipy+compiled u [ms]':>21s}")
    for name in navsym.builtin_scenarios():
        sc = navsym.load_scenario(name)
        model = navsym.build_model(sc)
        rhs = numpy_rhs(sc)
        q0 = sc.positions.ravel()
        # The hand-written RHS is an independent implementation: check it against the model first.
        u_err = max(np.abs(rhs(0.0, q) - model.call("u", q)).max()
                    for q in (q0, sc.formation().ravel() + 0.01, q0 * 0.9))
        navsym.simulate(model, t_final=tf, rtol=rtol, atol=atol, stop_when_converged=False)  # warm caches
        t_nav = best_of(lambda: navsym.simulate(model, t_final=tf, rtol=rtol, atol=atol,
                                                stop_when_converged=False), 7)
        tr = navsym.simulate(model, t_final=tf, rtol=rtol, atol=atol, stop_when_converged=False)
        res = solve_ivp(rhs, (0.0, tf), q0, method="RK45", rtol=rtol, atol=atol)
        t_np = best_of(lambda: solve_ivp(rhs, (0.0, tf), q0, method="RK45", rtol=rtol, atol=atol), 3)
        # The alternative navsym could have used: scipy driving the compiled u through buffer().
        t_sb = best_of(lambda: solve_ivp(lambda t, y: model.call("u", y), (0.0, tf), q0, method="RK45",
                                         rtol=rtol, atol=atol), 3)
        dq = np.abs(tr.final_positions.ravel() - res.y[:, -1]).max()
        status = "OK" if dq < 1e-6 else "MISMATCH"
        print(f"{name:14s} {1e3 * t_nav:12.3f} {tr.info['n_steps']:6d} {1e3 * t_np:17.2f} {res.nfev:6d} "
              f"{t_np / t_nav:6.1f}x {dq:11.2e}  {u_err:9.1e}  {1e3 * t_sb:21.2f}  {status}")
    print("target: ratio >= 15x on diamond; |dq_final| < 1e-6 (same final state); "
          "u check = max |u_numpy - u_navsym| at three states")
    erk_comparison()


if __name__ == "__main__":
    main()
