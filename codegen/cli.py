"""The ``amb-codesign`` command line.

Commands are registered by modules listed under the ``amb_codesign.commands`` entry-point
group (pyproject.toml): each exposes ``register(subparsers)`` that adds its parser and sets
``func`` to a handler ``(args) -> int``. That keeps ``codegen`` free of imports from ``hil``
(hil's commands plug in the same way). Exit codes: 0 success, 2 bad input (one line on
stderr), 1 internal failure.
"""
from __future__ import annotations

import argparse
import sys
from importlib import import_module
from importlib.metadata import entry_points

from . import __version__
from .errors import InputError

# Commands of this package, always available (also without an installed distribution).
BUILTIN = ("codegen.cli_basic",)


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # argparse's own usage errors: one line, exit 2
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="amb-codesign",
                     description="Co-design of the digital AMB controller of a CMG rotor with "
                                 "an elastic disk-axis (ENV) mode.")
    parser.add_argument("--version", action="version", version=f"amb-codesign {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    modules = list(BUILTIN)
    for ep in sorted(entry_points(group="amb_codesign.commands"), key=lambda e: e.name):
        if ep.value not in modules:
            modules.append(ep.value)
    for name in modules:
        try:
            mod = import_module(name)
        except ModuleNotFoundError as exc:   # a registered command whose module is not there
            if exc.name != name:
                raise
            continue
        mod.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help(sys.stderr)
        return 2
    try:
        return int(args.func(args) or 0)
    except InputError as exc:
        msg = str(exc).replace("\n", " ")
        print(f"amb-codesign {args.command}: error: {msg}", file=sys.stderr)
        return 2
    except BrokenPipeError:
        return 0


if __name__ == "__main__":
    sys.exit(main())
