"""Command line: `python -m core <command> ...`.

Each command lives in its own module exposing `register(subparsers)`, which adds its
parser and sets `func=run(args) -> int`. Commands: match (core/cli_match.py), pair and
evaluate (core/cli_correspond.py). Errors of the core (ShapeCollError) are printed as one
line naming the input and exit with status 2.
"""
from __future__ import annotations

import argparse
import importlib
import sys

from .errors import ShapeCollError

COMMAND_MODULES = ("cli_match", "cli_correspond")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m core", description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    for name in COMMAND_MODULES:
        try:
            mod = importlib.import_module(f".{name}", __package__)
        except ModuleNotFoundError as exc:
            if exc.name and exc.name.endswith(name):
                continue  # command not built yet
            raise
        mod.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except ShapeCollError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
