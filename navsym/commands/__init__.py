"""Subcommands of the ``navsym`` CLI: one module each, defining ``register(subparsers)``.

Shared helpers (scenario argument, output directories, progress, JSON) live in
:mod:`navsym.commands._common`.
"""
