#!/usr/bin/python3
"""Regenerate the parts of docs/ that come from the code: the config table of
docs/config.md (from the schema in python/drumdem/config.py) and the option tables of
docs/commands.md (from the argparse parsers of python/drumdem/commands/).

    scripts/make_docs.py           # rewrite them in place
    scripts/make_docs.py --check   # exit 1, listing what is out of date (tests/analysis/test_docs.py)

Run it after changing a config key, a rule or a meaning, or a command-line option or its
help, and commit the result with the change.
"""
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "python"))
from drumdem import docs  # noqa: E402


def main(argv):
    if argv[1:] == ["--check"]:
        problems = docs.stale()
        for p in problems:
            print(p)
        return 1 if problems else 0
    if argv[1:]:
        print(__doc__.strip(), file=sys.stderr)
        return 2
    changed = docs.update()
    for p in changed:
        print(f"updated {p.relative_to(ROOT)}")
    problems = docs.stale()
    for p in problems:
        print(p, file=sys.stderr)
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
