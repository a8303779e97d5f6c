"""The generated parts of the documentation in docs/: the config table (from the schema,
:func:`drumdem.config.schema_markdown`) and the option table of every command (from the
argparse parsers of :func:`drumdem.cli.build_parser`).

A generated part sits between two markers in a Markdown file::

    <!-- generated: config-table -->
    ...
    <!-- end generated -->

``scripts/make_docs.py`` rewrites every such part from the code; ``--check`` (and
tests/analysis/test_docs.py) reports the parts that differ from what the code generates.
"""
from __future__ import annotations

import argparse
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
DOCS = ROOT / "docs"
GENERATED_FILES = ("config.md", "commands.md", "run_folder.md")
SNAPSHOT_TABLES = {"snapshot-grain-arrays": "GRAIN_ARRAYS", "snapshot-field-data": "SNAPSHOT_FIELDS",
                   "snapshot-drum-arrays": "DRUM_ARRAYS"}
BEGIN = "<!-- generated: {key} -->"
END = "<!-- end generated -->"
_BLOCK = re.compile(r"<!-- generated: (?P<key>[^>]*?) -->\n(?P<body>.*?)<!-- end generated -->", re.S)


def _cell(text) -> str:
    """Text for a Markdown table cell: one line, pipes escaped, and a ``<name>`` written so
    that a Markdown viewer shows it instead of taking it for an HTML tag."""
    return re.sub(r"<(?=[A-Za-z/!])", "&lt;", " ".join(str(text).split()).replace("|", "\\|"))


# -- the config table ---------------------------------------------------------------------------
def config_table() -> str:
    from .config import schema_markdown

    return schema_markdown()


# -- the commands -------------------------------------------------------------------------------
def _subparsers(parser):
    for a in parser._actions:
        if isinstance(a, argparse._SubParsersAction):
            helps = {c.dest: c.help for c in a._choices_actions}
            for name, sub in a.choices.items():
                yield name, sub, helps.get(name)


def commands() -> dict:
    """Every command of ``./drumdem`` (nested ones too: 'lammps deck'): name → (parser,
    one-line help). The top-level parser is ''."""
    from .cli import build_parser

    top = build_parser()
    out = {"": (top, None)}

    def walk(parser, prefix):
        for name, sub, hlp in _subparsers(parser):
            full = f"{prefix} {name}".strip()
            out[full] = (sub, hlp)
            walk(sub, full)
    walk(top, "")
    return out


def options(parser) -> list:
    """The documented arguments of a parser (not -h/--help, not sub-commands): argparse
    actions."""
    return [a for a in parser._actions
            if not isinstance(a, (argparse._HelpAction, argparse._SubParsersAction))]


def _default(a) -> str:
    if a.required:
        return "required"
    if isinstance(a, (argparse._StoreTrueAction, argparse._StoreFalseAction)):
        return "off" if not a.default else "on"
    repeat = isinstance(a, (argparse._AppendAction,))
    if a.default is None or a.default == [] or a.default is argparse.SUPPRESS:
        return "–" + (" (repeatable)" if repeat else "")
    return f"`{a.default}`" + (" (repeatable)" if repeat else "")


def command_block(name) -> str:
    """The generated part of docs/commands.md for one command: its usage line, its one-line
    help and the table of its arguments."""
    parser, hlp = commands()[name]
    fmt = argparse.HelpFormatter(parser.prog, width=10_000)
    fmt.add_usage(parser.usage, parser._actions, parser._mutually_exclusive_groups, prefix="")
    usage = " ".join(fmt.format_help().split())
    lines = [f"`./{usage}`", ""]
    if hlp:
        lines += [f"*{_cell(hlp)}*", ""]
    opts = options(parser)
    subs = list(_subparsers(parser))
    if opts:
        lines += ["| argument | default | meaning |", "|---|---|---|"]
        for a in opts:
            if a.option_strings:
                inv = fmt._format_action_invocation(a)
            else:
                inv = a.metavar or a.dest
            text = fmt._expand_help(a) if a.help else ""
            lines.append(f"| `{_cell(inv)}` | {_default(a)} | {_cell(text)} |")
    if subs:
        if opts:
            lines.append("")
        lines += ["| command | what it does |", "|---|---|"]
        for sub, _, shelp in subs:
            full = f"{name} {sub}".strip()
            lines.append(f"| `./drumdem {full}` | {_cell(shelp or '')} |")
    return "\n".join(lines)


# -- the snapshot arrays ------------------------------------------------------------------------
def snapshot_table(key) -> str:
    """A table of the arrays of the ParaView snapshots (drumdem.output: GRAIN_ARRAYS,
    SNAPSHOT_FIELDS, DRUM_ARRAYS)."""
    from . import output

    lines = ["| array | unit | meaning |", "|---|---|---|"]
    for name, unit, meaning in getattr(output, SNAPSHOT_TABLES[key]):
        lines.append(f"| `{name}` | {unit} | {meaning} |")
    return "\n".join(lines)


# -- the blocks ---------------------------------------------------------------------------------
def generated(key) -> str:
    """The text of the generated part ``key``: 'config-table', 'command NAME' ('command'
    alone: the top-level parser) or one of SNAPSHOT_TABLES."""
    if key == "config-table":
        return config_table()
    if key in SNAPSHOT_TABLES:
        return snapshot_table(key)
    if key == "command" or key.startswith("command "):
        return command_block(key[len("command"):].strip())
    raise KeyError(f"unknown generated part {key!r}")


def expected_keys() -> dict:
    """The generated parts each file must hold: file name → keys."""
    return {"config.md": ["config-table"],
            "commands.md": [("command " + n).strip() for n in commands()],
            "run_folder.md": list(SNAPSHOT_TABLES)}


def blocks(text) -> dict:
    """The generated parts of a Markdown text: key → body (without the markers)."""
    return {m["key"]: m["body"].rstrip("\n") for m in _BLOCK.finditer(text)}


def render(text) -> str:
    """``text`` with every generated part replaced by what the code generates now."""
    return _BLOCK.sub(lambda m: f"{BEGIN.format(key=m['key'])}\n{generated(m['key'])}\n{END}", text)


def stale(docs=DOCS) -> list:
    """Problems of the generated parts in ``docs``: a part that differs from the code, or is
    missing (every command needs its part in commands.md). Empty when all is current."""
    problems = []
    for name, keys in expected_keys().items():
        path = Path(docs) / name
        if not path.is_file():
            problems.append(f"{path}: missing")
            continue
        have = blocks(path.read_text(encoding="utf-8"))
        for key in keys:
            if key not in have:
                problems.append(f"{path}: no generated part '{key}' (scripts/make_docs.py adds "
                                "one, then describe the command beside it)")
        for key, body in have.items():
            try:
                want = generated(key)
            except KeyError as err:
                problems.append(f"{path}: {err}")
                continue
            if body != want:
                problems.append(f"{path}: the generated part '{key}' is out of date (run "
                                "scripts/make_docs.py and commit the result)")
    return problems


def update(docs=DOCS) -> list:
    """Rewrite the generated parts in ``docs`` from the code; returns the files changed. A
    command without its part in commands.md (a new subcommand) gets a new section at the
    end, to be moved and described by hand."""
    changed = []
    for name in GENERATED_FILES:
        path = Path(docs) / name
        if not path.is_file():
            continue
        old = path.read_text(encoding="utf-8")
        new = old
        have = blocks(old)
        for key in expected_keys()[name]:
            if key not in have and key.startswith("command "):
                title = f"./drumdem {key[len('command '):]}"
                new = new.rstrip("\n") + (f"\n\n## `{title}`\n\n(new command: describe it here)\n\n"
                                         f"{BEGIN.format(key=key)}\n{END}\n")
        new = render(new)
        if new != old:
            path.write_text(new, encoding="utf-8")
            changed.append(path)
    return changed
