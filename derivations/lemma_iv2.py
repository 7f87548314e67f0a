"""Lemma IV.2, (15)-(18): the bound on |grad_i beta_it|.

Derived (z = |q_i - p_t|^2 - d^2 in (-d^2, 0) inside the sensing ball):

* (15) and (16) hold: |grad beta_it| = -4 lambda z sqrt(z + d^2) / (1 + z^2)^2 (>= 0 for z <= 0);
* (17) holds trivially; F(z) = -4 lambda z sqrt(z + d^2) is maximised at z = -2 d^2/3 (holds);
* max F = 8 lambda d^3 / (3 sqrt 3), not 8 lambda / (3 sqrt 3 d^3): the printed value is off by d^6;
* so (18), 8 (1 + d^4) / (3 sqrt 3 d^7), is a valid but loose bound for d < d* = 1.1153
  (15 600 times too large at d = 0.2) and FALSE for d > d*;
* the exact max of |grad beta_it| is at the root in (-d^2, 0) of 5 z^3 + 6 d^2 z^2 - 3 z - 2 d^2;
  the closed-form bound valid for every d is max F = 8 (1 + d^4) / (3 sqrt 3 d).
"""

from __future__ import annotations

from functools import cache

import mpmath
import sympy as sp

from ._sym import LAMBDA_PAPER, beta_z, d, grad, is_zero, lam, sqnorm, vec, z
from .verdict import Verdict, verdict

PAPER_15_FACTOR = -2 * lam * z / (1 + z**2) ** 2
PAPER_16 = -4 * lam * z / (1 + z**2) ** 2 * sp.sqrt(z + d**2)
F = (1 + z**2) ** 2 * PAPER_16
PAPER_MAX_F = 8 * lam / (3 * sp.sqrt(3) * d**3)
PAPER_18 = 8 * (1 + d**4) / (3 * sp.sqrt(3) * d**7)
CORRECT_MAX_F = 8 * lam * d**3 / (3 * sp.sqrt(3))
CORRECT_18 = sp.simplify(CORRECT_MAX_F.subs(lam, LAMBDA_PAPER))     # 8 (1 + d^4) / (3 sqrt 3 d)
CRITICAL_CUBIC = 5 * z**3 + 6 * d**2 * z**2 - 3 * z - 2 * d**2


def check_15_16() -> dict[str, bool]:
    """Chain rule split: d beta/dz as a function of z, and grad z = 2 (q - p) with |grad z|^2 = 4 (z + d^2)."""
    q, p = vec("q", 3), vec("p", 3)
    zz = sqnorm(q - p) - d**2
    dbdz = sp.diff(beta_z(z, lam), z)
    gz = grad(zz, q)
    ok15 = is_zero(dbdz - PAPER_15_FACTOR) and all(is_zero(a - 2 * (b - c)) for a, b, c in zip(gz, q, p))
    # |grad beta|^2 = (dbeta/dz)^2 |grad z|^2 = (dbeta/dz)^2 4 (z + d^2), versus (16)^2
    ok16 = is_zero(sqnorm(gz) - 4 * (zz + d**2)) and is_zero(dbdz**2 * 4 * (z + d**2) - PAPER_16**2)
    return {"(15)": ok15, "(16) squared": ok16}


def below_F_check() -> dict[str, bool]:
    """(17)'s implicit step |grad beta_it| <= F: F - (16) = (16) z^2 (2 + z^2), and (16) >= 0 inside."""
    identity = is_zero(F - PAPER_16 - PAPER_16 * z**2 * (2 + z**2))
    # inside the sensing ball z = r^2 - d^2 with r = d / (1 + v), v >= 0: (16) becomes a rational
    # expression in positive symbols, whose sign sympy decides
    v, lp, dp = sp.symbols("v lambda_p d_p", positive=True)
    g = PAPER_16.subs({lam: lp, d: dp}).subs(z, dp**2 / (1 + v) ** 2 - dp**2)
    nonneg = bool(sp.factor(sp.simplify(g)).is_nonnegative)
    return {"identity": identity, "nonnegative": nonneg}


def critical_points() -> dict[str, sp.Expr]:
    dF = sp.diff(F, z)
    sol_F = sp.solve(sp.numer(sp.together(dF)), z)
    g = PAPER_16  # |grad beta| as a function of z
    num = sp.factor(sp.numer(sp.together(sp.diff(g, z))))
    return {"F_critical": sol_F, "grad_numerator": num}


def true_max(dv: float) -> tuple[float, float]:
    """(z*, max |grad beta_it|) at d = dv with lambda (5): (16) at the roots in (-d^2, 0) of the
    cubic (mpmath, 30 digits).  Both come from the module's expressions (PAPER_16, CRITICAL_CUBIC,
    LAMBDA_PAPER), the one copy of each formula."""
    with mpmath.workdps(30):
        dm = mpmath.mpf(dv)
        coeffs = [sp.Float(c, 30) for c in sp.Poly(CRITICAL_CUBIC.subs(d, sp.Float(dv, 30)), z).all_coeffs()]
        roots = mpmath.polyroots([mpmath.mpf(str(c)) for c in coeffs], maxsteps=200, extraprec=60)
        zs = [mpmath.re(x) for x in roots if abs(mpmath.im(x)) < mpmath.mpf(10) ** -20 and -dm**2 < mpmath.re(x) < 0]
        g = sp.lambdify((z, d), PAPER_16.subs(lam, LAMBDA_PAPER), "mpmath")
        vals = [g(zr, dm) for zr in zs]
    j = max(range(len(vals)), key=vals.__getitem__)
    return float(zs[j]), float(vals[j])


def _paper18(dv: float) -> float:
    """The printed (18) at d = dv (from PAPER_18)."""
    return float(sp.lambdify(d, PAPER_18, "mpmath")(mpmath.mpf(dv)))


def crossover() -> float:
    """d* where the exact max of |grad beta_it| equals the printed (18)."""
    lo, hi = 1.0, 1.5
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if true_max(mid)[1] > _paper18(mid):
            hi = mid
        else:
            lo = mid
    return 0.5 * (lo + hi)


@cache
def verdicts() -> tuple[Verdict, ...]:
    c = check_15_16()
    cp = critical_points()
    fz = [s for s in cp["F_critical"] if s != 0 and s.could_extract_minus_sign()]
    maximiser_ok = len(fz) == 1 and is_zero(fz[0] + sp.Rational(2, 3) * d**2)
    maxF = sp.simplify(F.subs(z, -sp.Rational(2, 3) * d**2))
    maxF_ok = is_zero(maxF - CORRECT_MAX_F)
    # a witness, not a failed simplification: at d = 1/5 the two values differ exactly
    maxF_paper_wrong = (maxF - PAPER_MAX_F).subs({lam: LAMBDA_PAPER}).subs(d, sp.Rational(1, 5)).is_zero is False
    cubic_ok = z not in sp.cancel(cp["grad_numerator"] / CRITICAL_CUBIC).free_symbols
    # exact witness at d = 2: |grad beta_it| (16) at a rational z near the maximiser, against (18)
    z_w = sp.Rational(round(true_max(2.0)[0] * 10**6), 10**6)
    g2 = PAPER_16.subs(lam, LAMBDA_PAPER).subs(d, 2).subs(z, z_w)
    witness2 = bool(g2 > PAPER_18.subs(d, 2)) and bool(-4 < z_w < 0)
    dstar = crossover()
    below_F = below_F_check()
    z02, m02 = true_max(0.2)
    z2, m2 = true_max(2.0)
    p02, p2 = _paper18(0.2), _paper18(2.0)
    out = [
        verdict("Lemma IV.2: gradient of beta_it", "(15)", holds={"(15)": c["(15)"]},
                paper="grad_i beta_it = -2 lambda z_it / (1 + z_it^2)^2 grad z_it", correct="holds",
                explanation="sympy: d beta/dz = -2 lambda z/(1+z^2)^2 and grad z = 2 (q_i - p_t) in R^3"
                            " (symbolic q_i, p_t, d, lambda).", module=__name__),
        verdict("Lemma IV.2: norm of the gradient", "(16)", holds={"(16) squared": c["(16) squared"]},
                paper="|grad_i beta_it| = -4 lambda z_it / (1 + z_it^2)^2 sqrt(z_it + d^2)",
                correct="holds for every d (z + d^2 = r^2, so sqrt(z + d^2) = r; nonnegative since z <= 0 inside)",
                explanation="sympy: |grad beta|^2 equals the square of (16) identically; |grad z| = 2r = 2"
                            " sqrt(z + d^2).",
                module=__name__),
        verdict("Lemma IV.2: |grad beta_it| <= F(z_it)", "(17)",
                holds={"F - |grad beta_it| = |grad beta_it| z^2 (2 + z^2) (sympy identity)": below_F["identity"],
                       "|grad beta_it| >= 0 on (-d^2, 0] (sign of each factor)": below_F["nonnegative"]},
                paper="||grad_i beta_it|| <= (1 + z_it^2)^2 ||grad_i beta_it|| = F(z_it) ('obviously')",
                correct="holds: F - |grad beta_it| = |grad beta_it| z^2 (2 + z^2) >= 0, equality only at z = 0 (r = d)",
                explanation="sympy: the difference is (16) times z^2 (2 + z^2); with r = d / (1 + v), v >= 0, (16) "
                            "is a rational expression in positive symbols, nonnegative (sympy decides its sign).",
                module=__name__),
        verdict("Lemma IV.2: maximiser of F", "(17)", holds={"unique interior critical point -2d^2/3": maximiser_ok},
                paper="F(z) = (1 + z^2)^2 |grad beta_it| is maximised at z = -2 d^2 / 3", correct="holds",
                explanation=f"sympy: the critical points of F are {cp['F_critical']}; the interior one is -2d^2/3.",
                module=__name__),
        verdict("Lemma IV.2: maximum of F", "(17)-(18)",
                refutes={"F(-2d^2/3) = 8 lambda d^3/(3 sqrt 3)": maxF_ok,
                         "differs from the print at d = 1/5": maxF_paper_wrong},
                paper="max F = 8 lambda / (3 sqrt(3) d^3) = 8 (1 + d^4) / (3 sqrt(3) d^7)",
                correct="max F = 8 lambda d^3 / (3 sqrt(3)) = 8 (1 + d^4) / (3 sqrt(3) d)",
                counterexample={"d": 0.2, "F(-2d^2/3)": float(CORRECT_18.subs(d, 0.2)), "paper": p02},
                explanation=f"sympy: F(-2d^2/3) = {maxF}; the printed value differs by the factor d^6.",
                module=__name__, evidence={"maxF": maxF}),
        verdict("Lemma IV.2: the bound (18)", "(18)",
                refutes={"exact |grad beta_it| at d = 2 above (18)": witness2,
                         "critical points from the cubic": cubic_ok},
                paper="|grad_i beta_it| <= 8 (1 + d^4) / (3 sqrt(3) d^7) for every d",
                correct=("|grad_i beta_it| <= 8 (1 + d^4) / (3 sqrt(3) d) for every d (max F); the exact max is at the "
                         "root in (-d^2, 0) of 5 z^3 + 6 d^2 z^2 - 3 z - 2 d^2. The printed bound holds only for "
                         f"d <= d* = {dstar:.6f}"),
                counterexample={"d": 2.0, "z*": z2, "max |grad beta_it|": m2, "paper bound (18)": p2,
                                "exact witness z": z_w, "|grad beta_it| at z (exact)": g2},
                explanation=(f"Exact maximiser from the cubic. At d = 0.2 the true max is {m02:.6g} against"
                             f" the printed "
                             f"{p02:.6g} (ratio {p02 / m02:.0f}: valid but loose); at d = 2 the true max"
                             f" {m2:.6g} exceeds "
                             f"the printed {p2:.6g}. The curves cross at d* = {dstar:.6f}."),
                module=__name__, evidence={"d*": dstar, "d=0.2": {"z*": z02, "max": m02, "paper": p02},
                                            "d=2": {"z*": z2, "max": m2, "paper": p2}}),
    ]
    return tuple(out)
