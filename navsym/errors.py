"""Exception types raised by navsym.

Exceptions are for bad input and failed builds only; a violated condition or a
collision found by the simulator is a *result*, never an exception.
"""

from __future__ import annotations


class NavsymError(Exception):
    """Base class of every error navsym raises on purpose.

    Its text never carries a terminal control character: messages quote untrusted names
    (agents, scenarios), so escape sequences, DEL, C1 controls and bidi overrides are shown
    escaped (``\\x1b``); newlines stay (BuildError puts the compiler's output after the
    first line; the CLI prints only the first line).
    """

    def __str__(self) -> str:
        return _no_controls(super().__str__())


# Bad input must produce ONE line on the CLI, whatever the input holds (names with newlines,
# huge values echoed back): control characters are escaped and the text is cut.
_MAX_MESSAGE = 2000


def _no_controls(text: str) -> str:
    return "".join(ch if ch in "\n\t" or not _is_control(ch) else _escape(ch) for ch in text)


def _is_control(ch: str) -> bool:
    o = ord(ch)
    return o < 32 or 127 <= o < 160 or ch in "\u2028\u2029\u200e\u200f" or 0x202a <= o <= 0x202e \
        or 0x2066 <= o <= 0x2069


def _escape(ch: str) -> str:
    o = ord(ch)
    return f"\\x{o:02x}" if o < 0x100 else f"\\u{o:04x}"


def _one_line(text: str) -> str:
    out = "".join(_escape(ch) if _is_control(ch) else ch for ch in text)
    return out if len(out) <= _MAX_MESSAGE else out[:_MAX_MESSAGE] + f"...({len(out)} chars)"


class ScenarioError(NavsymError, ValueError):
    """A scenario is malformed; the message names the field and the bad value."""

    def __init__(self, field: str, message: str):
        self.field = field
        super().__init__(_one_line(f"scenario field '{field}': {message}"))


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


class NumericalRangeError(NavsymError, ArithmeticError, ValueError):
    """A quantity over- or underflowed double precision (no contact is involved).

    Raised by the numpy methods of :class:`~navsym.model.NavModel` when a result is not
    finite (or beta is 0) at a configuration where nothing touches: the scenario's numbers
    put some intermediate value (named in ``quantity``: beta, gamma_d, beta^(1/k - 1),
    K * grad_i phi_i, ...) outside the range of a double.  The CLI exits 2 on it (the input
    is outside the range navsym can evaluate), never reporting it as a contact.

    Attributes
    ----------
    quantity : str
        The quantity that over- or underflowed.

    Example
    -------
    >>> str(NumericalRangeError("beta", "underflowed to 0"))
    'beta underflowed to 0'
    """

    def __init__(self, quantity: str, message: str):
        self.quantity = quantity
        super().__init__(_one_line(f"{quantity} {message}"))
