"""The ``./drumdem`` command line (every command and option: docs/commands.md).

Each subcommand lives in ``drumdem/commands/<name>.py`` and provides
``register(subparsers)``, which adds its parser and sets ``func`` (called with the parsed
arguments, returning an exit status). This file only discovers and dispatches them.
"""
import argparse
import importlib
import os
import pkgutil
import sys

from . import commands
from .errors import InputError, RunError


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # argparse's own errors are bad input too: one line, exit 2
        self.exit(2, f"{self.prog}: error: {message}\n")


def version_text() -> str:
    """drumdem's version, ``git describe`` of the source tree and the native module's
    compiler (each part says so when it cannot be found)."""
    from . import __version__

    parts = [f"drumdem {__version__}"]
    try:
        from .protocol import code_version

        parts.append(f"git {code_version().get('git', 'unknown (not a git checkout)')}")
    except Exception as err:  # noqa: BLE001 - a version line never fails
        parts.append(f"git unknown ({type(err).__name__})")
    try:
        from . import _drumdem

        parts.append(f"native module {os.path.basename(_drumdem.__file__)} built with {_drumdem.build_compiler()} "
                     f"for {_drumdem.build_isa()}, kernel {_drumdem.kernel_isa()}")
    except Exception as err:  # noqa: BLE001
        parts.append(f"native module not importable ({type(err).__name__}: {err})")
    from .hugepages import describe

    pages = describe()
    parts.append(f"huge pages {'on' if pages['engine_on_hugepages'] else 'off'} "
                 f"(kernel: {pages['transparent_hugepages']})")
    return ", ".join(parts)


class _Version(argparse.Action):
    """--version, computed only when asked (git and the native module are not free)."""

    def __init__(self, option_strings, dest=argparse.SUPPRESS, default=argparse.SUPPRESS, help=None):
        super().__init__(option_strings, dest=dest, default=default, nargs=0, help=help)

    def __call__(self, parser, namespace, values, option_string=None):
        print(version_text())
        parser.exit(0)


def build_parser():
    parser = _Parser(prog="drumdem", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action=_Version,
                        help="print the version, git describe and the native module's compiler, and exit")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True
    for info in sorted(pkgutil.iter_modules(commands.__path__), key=lambda i: i.name):
        module = importlib.import_module(f"{commands.__name__}.{info.name}")
        if hasattr(module, "register"):
            module.register(sub)
    return parser


def _path_arguments(args) -> set:
    """The paths the command line names (config, study, profile, --out, --figure3, ...)."""
    paths = set()
    for name in ("config", "study", "profile", "out", "figure3"):
        v = getattr(args, name, None)
        if isinstance(v, str) and v:
            paths.add(os.path.abspath(v))
    return paths


def _quiet_broken_pipe():
    """stdout's reader went away (``| head``): stop quietly, as a pipeline expects; point
    stdout at /dev/null so the interpreter's final flush does not complain again."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError, AttributeError):
        pass
    return 128 + 13  # as if killed by SIGPIPE, what `set -o pipefail` reports for other tools


def main(argv=None):
    try:
        try:
            args = build_parser().parse_args(argv)
        except SystemExit:  # --help, --version, usage errors: their output, flushed here
            sys.stdout.flush()
            raise
    except BrokenPipeError:  # `drumdem --help | head`
        return _quiet_broken_pipe()
    try:
        code = int(args.func(args) or 0)
        sys.stdout.flush()  # a closed pipe shows here, not in the interpreter's exit
        return code
    except BrokenPipeError:
        return _quiet_broken_pipe()
    except InputError as err:
        print(f"drumdem {args.command}: error: {err}", file=sys.stderr)
        return InputError.exit_code
    except RunError as err:  # an engine process failed mid-run: one line, exit 1
        print(f"drumdem {args.command}: error: {err}", file=sys.stderr)
        return err.exit_code
    except KeyboardInterrupt:
        print(f"drumdem {args.command}: interrupted", file=sys.stderr)
        return 130
    except UnicodeDecodeError as err:  # a binary file where text was expected
        print(f"drumdem {args.command}: error: an input file is not UTF-8 text ({err.reason} at byte "
              f"{err.start}); given: {', '.join(sorted(_path_arguments(args))) or 'no path'}", file=sys.stderr)
        return InputError.exit_code
    except OSError as err:
        if not err.filename:
            raise
        # one line naming the path and the cause; exit 2 when it is a path of the command
        # line (bad input), 1 otherwise (an I/O failure while working, e.g. a full disk)
        path = os.path.abspath(os.fsdecode(err.filename))
        given = _path_arguments(args)
        print(f"drumdem {args.command}: error: {err.filename}: {err.strerror or err}", file=sys.stderr)
        return InputError.exit_code if path in given else 1
