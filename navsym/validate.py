"""Argument checks shared by the API, :func:`navsym.simulate` and the CLI.

Every check raises :class:`~navsym.errors.ParameterError` naming the argument (the API's name,
e.g. ``samples``, or the flag, e.g. ``--samples``: the caller passes the name it wants the user
to read) and the bad value.  Counts that mean memory or time (samples, starts, bisection steps,
recorded steps, slots) have documented upper bounds; the error says what the value would cost.

Example
-------
>>> check_int("samples", 4096, minimum=1)
4096
>>> check_count("--samples", 10**9, LIMITS["samples"], bytes_each=128)
Traceback (most recent call last):
...
navsym.errors.ParameterError: argument --samples: 1e+09 needs ~119 GiB; at most 4194304
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from .errors import ParameterError

__all__ = ["LIMITS", "Limit", "check_count", "check_int", "check_number", "check_positive", "check_seed",
           "human_bytes", "sample_bytes"]


@dataclasses.dataclass(frozen=True)
class Limit:
    """An upper bound on a count, and why it exists (shown in ``--help``)."""

    maximum: int
    why: str


#: Upper bounds on counts that mean memory or time.  Samples: every sample keeps its
#: configuration and 2N + 4 evaluated values (and the sampler draws up to twice as many);
#: 2^22 samples of a 10-agent planar scenario are about 1.6 GB.  Starts: each IPOPT start costs
#: 10-100 ms per k.  Bisection: past ~50 geometric halvings k no longer changes in double
#: precision.  Steps: every RK4 / adaptive step is recorded.  Slots: the generated C allocates
#: a fixed table per agent.
LIMITS: dict[str, Limit] = {
    "samples": Limit(1 << 22, "memory: every sample is kept with its 2N + 4 evaluated values"),
    "starts": Limit(1000, "time: one IPOPT run per start and per k (10-100 ms each)"),
    "bisection": Limit(50, "precision: beyond ~50 halvings k does not change in double precision"),
    "steps": Limit(10_000_000, "memory: every step is recorded (N n + 4N + pairs values each)"),
    "slots": Limit(4096, "memory of the generated C: one fixed table row per slot and agent"),
    "runs": Limit(1_000_000, "time: one simulation per run (0.05-1 s each)"),
    "keep_worst": Limit(1000, "files: one scenario TOML per kept run"),
    "eq_starts": Limit(100_000, "time: one Newton search per start (~0.05 s each)"),
    "budget": Limit(1_000_000, "time: one adaptive simulation each (0.05-1 s)"),
}

#: Seconds one unit of these counts costs at least (for the estimate in the error).
SECONDS_EACH = {"runs": 0.05, "eq_starts": 0.05, "budget": 0.05}

#: Largest horizon (seconds of simulated time) a run may ask for: the recorded steps grow with it.
MAX_T_FINAL = 1e6
#: Largest wall-time budget (seconds) a command's certifier may be given: a week.
MAX_SECONDS = 7 * 86400.0


def human_bytes(n: float) -> str:
    """``n`` bytes as e.g. ``"48 GiB"`` (2 significant digits at most)."""
    for unit, size in (("TiB", 2**40), ("GiB", 2**30), ("MiB", 2**20), ("KiB", 2**10)):
        if n >= size:
            return f"{n / size:.3g} {unit}"
    return f"{int(n)} B"


def sample_bytes(n_agents: int, dim: int) -> int:
    """Bytes one kept sample costs: its configuration twice (sampler and kept copy) and 2N + 4 values."""
    return 8 * (2 * n_agents * dim + 2 * n_agents + 4)


def _prefix(name: str) -> str:
    # Flags read as argparse's own errors ("argument --samples: ..."), API names as a sentence.
    return f"argument {name}: " if name.startswith("--") else f"{name} "


def check_int(name: str, value: Any, minimum: int | None = None, maximum: int | None = None) -> int:
    """``value`` as an int (bools and non-integral numbers refused), in [minimum, maximum].

    Integral floats (``1e3``) are accepted: ``--samples 1e3`` means 1000.

    Raises
    ------
    ParameterError
        Naming the parameter and the bad value.
    """
    ok = not isinstance(value, bool) and isinstance(value, (int, np.integer, float, np.floating))
    if ok and isinstance(value, (float, np.floating)):
        ok = math.isfinite(value) and float(value).is_integer()
    if not ok:
        raise ParameterError(f"{_prefix(name)}must be an integer, got {value!r}")
    v = int(value)
    if minimum is not None and v < minimum:
        raise ParameterError(f"{_prefix(name)}must be >= {minimum}, got {v}")
    if maximum is not None and v > maximum:
        raise ParameterError(f"{_prefix(name)}must be <= {maximum}, got {v}")
    return v


def check_count(name: str, value: Any, limit: Limit, minimum: int = 0, bytes_each: float | None = None,
                seconds_each: float | None = None) -> int:
    """An integer count in [minimum, limit.maximum]; the error for too large a value says its cost.

    Parameters
    ----------
    name : str
        The argument's name as the user wrote it (``"--samples"`` or ``"samples"``).
    limit : Limit
    bytes_each, seconds_each : float, optional
        What one unit costs, for the estimate in the error message.

    Raises
    ------
    ParameterError
        ``argument --samples: 1e+09 needs ~119 GiB; at most 4194304``.
    """
    v = check_int(name, value, minimum=minimum)
    if v > limit.maximum:
        cost = []
        if bytes_each is not None:
            cost.append(f"~{human_bytes(v * bytes_each)}")
        if seconds_each is not None:
            cost.append(f"~{v * seconds_each:.3g} s")
        what = f"needs {' and '.join(cost)}" if cost else f"is too large ({limit.why})"
        raise ParameterError(f"{_prefix(name)}{v:.3g} {what}; at most {limit.maximum}")
    return v


def check_number(name: str, value: Any, minimum: float | None = None, strict: bool = False,
                 maximum: float | None = None) -> float:
    """``value`` as a finite float, >= ``minimum`` (> with ``strict``), <= ``maximum``.

    Raises
    ------
    ParameterError
        Naming the parameter and the bad value.
    """
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ParameterError(f"{_prefix(name)}must be a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise ParameterError(f"{_prefix(name)}must be finite, got {v!r}")
    if minimum is not None and (v < minimum or (strict and v == minimum)):
        raise ParameterError(f"{_prefix(name)}must be {'>' if strict else '>='} {minimum:g}, got {v:g}")
    if maximum is not None and v > maximum:
        raise ParameterError(f"{_prefix(name)}must be <= {maximum:g}, got {v:g}")
    return v


def check_positive(name: str, value: Any, allow_none: bool = False) -> float | None:
    """A positive finite number (or None with ``allow_none``)."""
    if value is None and allow_none:
        return None
    if value is None or isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)) \
            or not math.isfinite(value) or value <= 0:
        raise ParameterError(f"{_prefix(name)}must be a positive finite number, got {value!r}")
    return float(value)


def check_seed(name: str, value: Any) -> int:
    """A sampling seed: an integer in [0, 2^63)."""
    return check_int(name, value, minimum=0, maximum=2**63 - 1)
