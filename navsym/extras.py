"""Optional dependencies: a clear one-line error naming the extra to install when one is missing.

navsym's core (models, simulation, check, kbound, certify) needs only the required dependencies.
The extras of pyproject.toml serve single commands:

============  ==============================  ===========================================
extra         packages                        needed by
============  ==============================  ===========================================
audit         sympy, cvxpy                    ``navsym audit``, ``navsym verify``
distributed   dask, distributed               ``--scheduler`` (a Dask cluster)
embedded      jinja2                          ``navsym codegen``, :func:`navsym.generate_controller`
docs          mkdocs, mkdocstrings            the documentation site
test          all of the above, pytest, ...   the test suite
============  ==============================  ===========================================
"""

from __future__ import annotations

import importlib
from types import ModuleType

from .errors import NavsymError


class MissingExtraError(NavsymError, ImportError):
    """An optional dependency is not installed; the message names the extra that brings it."""


def require(module: str, extra: str, purpose: str) -> ModuleType:
    """Import ``module`` or raise :class:`MissingExtraError` naming the extra to install.

    Parameters
    ----------
    module : str
        The module to import, e.g. ``"jinja2"``.
    extra : str
        The extra of navsym that installs it, e.g. ``"embedded"``.
    purpose : str
        What needs it, for the message, e.g. ``"navsym codegen"``.

    Returns
    -------
    module
        The imported module.

    Examples
    --------
    >>> require("math", "none", "a doctest").sqrt(4.0)
    2.0
    >>> try:
    ...     require("no_such_module_xyz", "embedded", "navsym codegen")
    ... except MissingExtraError as exc:
    ...     print(exc)
    navsym codegen needs no_such_module_xyz, from the 'embedded' extra: pip install 'navsym[embedded]'
    """
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        top = module.partition(".")[0]
        if exc.name is not None and exc.name.partition(".")[0] != top:
            raise  # the module is there but one of its own imports failed: not a missing extra
        raise MissingExtraError(f"{purpose} needs {top}, from the {extra!r} extra: "
                                f"pip install 'navsym[{extra}]'") from None
