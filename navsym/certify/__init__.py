"""Rigorous certification of the decrease condition: ``navsym certify``.

* :func:`certify` -- decide S(q) > 0 (or every P_i(q) > 0) on a :class:`~navsym.region.Region`
  for one k, or for every k >= K at once: ``certified`` (a proof, with a certificate file),
  ``refuted`` (a witness whose sign is proved) or ``undecided`` (the budget ran out; the share of
  the domain left is reported).
* :func:`find_k` / :func:`certified_k` -- bracket the threshold k between the largest refuted and
  the smallest certified k.
* :mod:`navsym.certify.interval` -- the outward-rounded interval walk of CasADi SX graphs.

The certificate format is docs/certificate.md; ``navsym certify --recheck FILE`` re-verifies a
certificate with an independent evaluator (:mod:`navsym.certify.arb`).
"""

from .engine import CERTIFICATE_FORMAT, CertifyResult, certify
from .findk import CertifiedK, certified_k, find_k

__all__ = ["certify", "CertifyResult", "find_k", "certified_k", "CertifiedK", "CERTIFICATE_FORMAT"]
