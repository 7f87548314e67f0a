"""Untrusted text (scenario names, agent names, notes) kept as text.

A scenario file is user input: its names and notes may hold rich markup (``[bold]``,
``[/]``), emoji codes (``:x:``), terminal escape sequences, newlines, path separators or
C comment delimiters.  Nothing of that may change what navsym prints, where it writes or
what it compiles.  This module gives the three safe forms navsym uses:

* :func:`one_line` -- a single printable line (control characters escaped, long text cut),
  for error messages and table cells;
* :func:`literal` -- a :class:`rich.text.Text` that rich prints verbatim (no markup, no emoji,
  no highlighting), for every name and note printed through rich;
* :func:`slug` -- a file-name-safe form of a name, for default output directory names such as
  ``verify-<slug>``: never a path separator, never ``.`` or ``..``, never hidden.

Example
-------
>>> one_line("a\\nb")
'a\\\\nb'
>>> slug("/../../x y")
'x-y'
>>> literal("[bold]not bold[/bold]").plain
'[bold]not bold[/bold]'
"""

from __future__ import annotations

import re
import unicodedata

from rich.text import Text

__all__ = ["one_line", "literal", "slug", "escape_markup", "mpl_text"]

_SLUG_BAD = re.compile(r"[^A-Za-z0-9._-]+")
_SLUG_MAX = 64


def _escape_char(ch: str) -> str:
    # Control (Cc), format (Cf: bidi overrides, zero-width), line/paragraph separators (Zl, Zp)
    # and unassigned code points can reorder or hide text on a terminal: show them as escapes.
    if ch == "\\":
        return "\\\\"
    if ch in "\n\t\r":
        return {"\n": "\\n", "\t": "\\t", "\r": "\\r"}[ch]
    cat = unicodedata.category(ch)
    if cat in ("Cc", "Cf", "Cs", "Co", "Cn", "Zl", "Zp"):
        o = ord(ch)
        return f"\\x{o:02x}" if o < 0x100 else (f"\\u{o:04x}" if o < 0x10000 else f"\\U{o:08x}")
    return ch


def one_line(text: object, limit: int = 80) -> str:
    """``text`` as one printable line: control and format characters escaped, cut after ``limit``.

    Parameters
    ----------
    text : object
        Converted with ``str`` first.
    limit : int
        Characters kept before the cut (the cut is marked ``...(N chars)``); 0 keeps everything.

    Example
    -------
    >>> one_line("x" * 100, limit=5)
    'xxxxx...(100 chars)'
    """
    s = str(text)
    cut = limit > 0 and len(s) > limit
    body = "".join(_escape_char(ch) for ch in (s[:limit] if cut else s))
    return body + f"...({len(s)} chars)" if cut else body


def literal(text: object, style: str = "", limit: int = 0) -> Text:
    """A rich Text printed exactly as :func:`one_line` shows ``text`` (markup and emoji codes inert).

    Multi-line text (notes) keeps its newlines; other control characters are escaped.

    Example
    -------
    >>> literal("[red]x[/red] :smile:").plain
    '[red]x[/red] :smile:'
    """
    s = str(text)
    if "\n" in s:
        lines = [one_line(line, limit) for line in s.split("\n")]
        return Text("\n".join(lines), style=style)
    return Text(one_line(s, limit), style=style)


def escape_markup(text: object) -> str:
    """Rich-markup-escaped :func:`one_line` form, for text embedded in a markup string."""
    from rich.markup import escape

    return escape(one_line(text, 0))


def mpl_text(text: object, limit: int = 60) -> str:
    """:func:`one_line` for a matplotlib label or title: ``$`` escaped, so no mathtext is parsed.

    Example
    -------
    >>> print(mpl_text("$x^$"))
    \\$x^\\$
    """
    return one_line(text, limit).replace("$", r"\$")


def slug(name: object, default: str = "scenario") -> str:
    """A file-name-safe form of ``name``: ``[A-Za-z0-9._-]``, no leading dot or dash, <= 64 chars.

    Runs of other characters (path separators, spaces, control characters, non-ASCII) become one
    ``-``.  A name with nothing usable gives ``default``.

    Example
    -------
    >>> slug("triangle_k1.2"), slug("../.."), slug("a/b\\nc")
    ('triangle_k1.2', 'scenario', 'a-b-c')
    """
    s = unicodedata.normalize("NFKD", str(name)).encode("ascii", "ignore").decode("ascii")
    s = _SLUG_BAD.sub("-", s).strip(".-")[:_SLUG_MAX].strip(".-")
    return s or default
