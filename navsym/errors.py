"""Exception types raised by navsym.

Exceptions are for bad input and failed builds only; a violated condition or a
collision found by the simulator is a *result*, never an exception.
"""

from __future__ import annotations


class NavsymError(Exception):
    """Base class of every error navsym raises on purpose."""


class ScenarioError(NavsymError, ValueError):
    """A scenario is malformed; the message names the field and the bad value."""

    def __init__(self, field: str, message: str):
        self.field = field
        super().__init__(f"scenario field '{field}': {message}")


class ParameterError(NavsymError, ValueError):
    """An argument of a navsym function (or a CLI option) is out of range or malformed.

    The message names the parameter and the bad value; the CLI exits 2 on it.
    """


class BuildError(NavsymError, RuntimeError):
    """Compiling generated C failed.

    Attributes
    ----------
    stderr : str
        The compiler's standard error.
    source : str or None
        Path of the kept C source that failed to compile.
    """

    def __init__(self, message: str, stderr: str = "", source: str | None = None):
        self.stderr = stderr
        self.source = source
        text = message
        if source:
            text += f" (source kept at {source})"
        if stderr:
            text += "\n" + stderr.strip()
        super().__init__(text)


class SingularityError(NavsymError, ArithmeticError):
    """A function was evaluated where it is undefined (beta = 0: exact contact).

    phi_i's gradient contains beta_i^(1/k - 1) grad beta_i, which is 0 * inf at
    exact contact for k > 1.  navsym refuses to return the NaN.
    """
