"""Write docs/cli.md, the command-line reference, from navsym's own parser.

    python docs/gen_cli.py          # rewrite docs/cli.md
    python docs/gen_cli.py --check  # exit 1 if docs/cli.md is not what the parser gives

tests/test_docs.py runs the check, so the page cannot drift from the flags.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

OUT = Path(__file__).resolve().parent / "cli.md"


def render() -> str:
    os.environ["COLUMNS"] = "100"  # argparse wraps help to the terminal width: fix it
    from navsym.cli import build_parser

    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    lines = [
        "# Command-line reference",
        "",
        "Generated from the parser by `python docs/gen_cli.py`; do not edit by hand.",
        "Every command prints one line and exits 2 on bad input; the exit status of each command",
        "is given in its description.",
        "",
        "```text",
        parser.format_help().rstrip(),
        "```",
    ]
    for name, cmd in sorted(sub.choices.items()):
        lines += ["", f"## navsym {name}", "", "```text", cmd.format_help().rstrip(), "```"]
        nested = [a for a in cmd._actions if isinstance(a, argparse._SubParsersAction)]
        for action in nested:
            for sname, scmd in sorted(action.choices.items()):
                lines += ["", f"### navsym {name} {sname}", "", "```text", scmd.format_help().rstrip(), "```"]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    args = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    args.add_argument("--check", action="store_true", help="compare instead of writing")
    ns = args.parse_args(argv)
    text = render()
    if ns.check:
        if not OUT.exists() or OUT.read_text(encoding="utf-8") != text:
            print(f"{OUT} is out of date: run python docs/gen_cli.py", file=sys.stderr)
            return 1
        return 0
    OUT.write_text(text, encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
