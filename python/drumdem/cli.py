"""The ``./drumdem`` command line (SPEC §11).

Each subcommand lives in ``drumdem/commands/<name>.py`` and provides
``register(subparsers)``, which adds its parser and sets ``func`` (called with the parsed
arguments, returning an exit status). This file only discovers and dispatches them.
"""
import argparse
import importlib
import pkgutil
import sys

from . import commands
from .errors import InputError


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # argparse's own errors are bad input too: one line, exit 2
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser():
    parser = _Parser(prog="drumdem", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True
    for info in sorted(pkgutil.iter_modules(commands.__path__), key=lambda i: i.name):
        module = importlib.import_module(f"{commands.__name__}.{info.name}")
        if hasattr(module, "register"):
            module.register(sub)
    return parser


def main(argv=None):
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except InputError as err:
        print(f"drumdem {args.command}: error: {err}", file=sys.stderr)
        return InputError.exit_code
    except KeyboardInterrupt:
        print(f"drumdem {args.command}: interrupted", file=sys.stderr)
        return 130
