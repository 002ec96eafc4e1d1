"""``proxsmc examples``: list the shipped scenarios, or print one to start from."""

from __future__ import annotations

import argparse

from . import UserError

HELP = "list the shipped example scenarios (or print one)"
DESCRIPTION = """\
List the scenarios shipped with proxsmc, one per line with its description (the
first comment line of the file). Any of these names works wherever a SCENARIO is
expected. With NAME, print that scenario's TOML text (to copy and edit), or with
--path only where the file lies."""
EPILOG = """\
examples:
  proxsmc examples
  proxsmc examples pma-step > my-step.toml
  proxsmc simulate pma-step --out runs/step --plot"""


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser("examples", help=HELP, description=DESCRIPTION, epilog=EPILOG,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("name", metavar="NAME", nargs="?", default=None,
                   help="print this example's TOML text instead of the list")
    p.add_argument("--path", action="store_true",
                   help="with NAME: print the file's path instead of its text")
    return p


def description(text: str) -> str:
    """The first comment line of a scenario file, without the '#'."""
    for line in text.splitlines():
        s = line.strip()
        if s.startswith("#"):
            return s.lstrip("#").strip() or "(no description)"
        if s:
            break
    return "(no description)"


def run(args) -> int:
    from ..scenario import example_names, example_path

    if args.name is None:
        if args.path:
            raise UserError("--path needs NAME (one of: " + ", ".join(example_names()) + ")")
        names = example_names()
        width = max(len(n) for n in names)
        for name in names:
            text = example_path(name).read_text(encoding="utf-8")
            print(f"{name:<{width}}  {description(text)}")
        return 0
    path = example_path(args.name)  # unknown name: ScenarioError with a did-you-mean
    if args.path:
        print(path)
    else:
        print(path.read_text(encoding="utf-8"), end="")
    return 0
