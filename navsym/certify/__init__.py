"""Rigorous certification of the decrease condition: ``navsym certify``.

* :func:`certify` -- decide S(q) > 0 (or every P_i(q) > 0, ``statement="P"``) on a
  :class:`~navsym.region.Region` for one k, or for every k >= K at once (``k_all_above``):
  ``certified`` (a proof, with a certificate file), ``refuted`` (a witness whose sign is proved)
  or ``undecided`` (the budget ran out; the share of the domain volume left is reported).
* :func:`find_k` / :func:`certified_k` -- bracket the threshold k between the largest refuted and
  the smallest certified k; :class:`CertifiedK` carries both ends and ``.summary()``.
* :mod:`navsym.certify.interval` -- the outward-rounded interval walk of CasADi SX graphs.

What is proved
--------------
The statement is the one of docs/certificate.md: S(q) > 0 for every q of the region with
gamma_d(q) > gamma_min (0 for exactly consistent offsets).  Each leaf box of the bisection is
closed by rule 0 (the interval enclosure of the model's own SX graph of S, natural extension
intersected with the mean-value form and with piecewise-monotone enclosures of univariate
sub-chains such as the proximity function, has a lower end > 0), rule 1 (no point of the
region in the box) or rule 2 (every distance >= d: S = e^-2 ||grad gamma_d||^2 > 0 off the
formation set).  A witness is a configuration of the region (membership checked with outward
rounding) whose enclosure of S (or of some P_i) has an upper end < 0.  Sampling only proposes
witnesses; it never counts as proof.

Only the clearance constraints of a region are supported (``epsilon``, ``boundary_clearance``);
with no obstacles and ``boundary_clearance >= d`` the search runs in the (N-1) n relative
coordinates (boundary term identically 1, S translation invariant), otherwise in all N n.

Parallel and distributed
------------------------
Boxes go to a :mod:`navsym.executor` in batches (``workers`` local processes, or a Dask cluster:
start ``dask scheduler``, then ``dask worker tcp://HOST:8786`` on each machine with navsym
installed, and pass ``--scheduler tcp://HOST:8786``).  The boxes processed depend only on the
results, so the verdict and the witness are the same on every executor.

Example
-------
>>> from navsym import load_scenario, Region
>>> from navsym.certify import certify
>>> r = certify(load_scenario("triangle"), Region(epsilon=0.02, boundary_clearance=0.2), k=2)
>>> r.verdict, r.witness["S_upper"] < 0
('refuted', True)

The certificate format is docs/certificate.md; ``navsym certify --recheck FILE`` re-verifies a
certificate with an independent evaluator (:mod:`navsym.certify.arb`, python-flint arb).
"""

from .arb import RecheckResult, WitnessCheck, enclose, recheck_certificate, verify_witness
from .engine import CERTIFICATE_FORMAT, CertifyResult, certify
from .findk import CertifiedK, certified_k, find_k

__all__ = ["certify", "CertifyResult", "find_k", "certified_k", "CertifiedK", "CERTIFICATE_FORMAT",
           "RecheckResult", "WitnessCheck", "enclose", "recheck_certificate", "verify_witness"]
