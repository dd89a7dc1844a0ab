"""Command line: `python -m core <command> ...`.

Each command lives in its own module exposing `register(subparsers)`, which adds its
parser and sets `func=run(args) -> int`. Commands: match (core/cli_match.py), pair and
evaluate (core/cli_correspond.py). Every failure the user can cause (bad input files,
settings, output paths; ShapeCollError, and OSError while writing) is printed as one line
"error: ..." naming the option or file, with exit status 2; argparse's own errors are one
line too. Settings and output paths are checked before any computation
(cli_common.method_settings, core.outputs); results are written atomically.
"""
from __future__ import annotations

import argparse
import sys

from . import cli_correspond, cli_match
from .errors import ShapeCollError


class OneLineParser(argparse.ArgumentParser):
    """argparse, with its errors on one line (status 2) instead of usage + error."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message} (--help lists the options)\n")


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(prog="python -m core", description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    for mod in (cli_match, cli_correspond):
        mod.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run one command; returns the exit status (argparse's --help and errors included)."""
    try:
        args = build_parser().parse_args(argv)
    except SystemExit as exc:
        return int(exc.code or 0)
    from . import solver_import
    solver_import.DEFER_SCIPY = True  # this process runs only our code (core.solver_import)
    try:
        return int(args.func(args) or 0)
    except ShapeCollError as exc:
        print(f"error: {' '.join(str(exc).split())}", file=sys.stderr)
        return 2
    except OSError as exc:  # writing an output failed after the checks (disk full...)
        print(f"error: {exc.filename or ''}: {exc.strerror or exc}", file=sys.stderr)
        return 2
