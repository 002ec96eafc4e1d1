"""The ``proxsmc`` command line: thin subcommands over the library (no math here).

Each subcommand is a module of this package with ``add_parser(subparsers)``
and ``run(args) -> int``.  A user error (bad scenario, bad flag value) exits
with status 2 and one line on stderr, never a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
import warnings

from ..params import ParameterError

# subcommand modules, in the order --help lists them; a missing module is skipped
SUBCOMMANDS = ("simulate", "compare", "examples", "reproduce", "verify", "sweep", "tune",
               "identify", "export_c", "rig", "run")


class UserError(Exception):
    """A mistake in how the command was called: exit status 2, one message."""


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # argparse's own usage errors: status 2, no traceback
        self.print_usage(sys.stderr)
        print(f"{self.prog}: error: {message}", file=sys.stderr)
        raise SystemExit(2)


def build_parser() -> argparse.ArgumentParser:
    from .. import __version__

    parser = _Parser(prog="proxsmc", description=(
        "Proxy-based sliding mode control (PSMC) of second-order nonlinear systems: "
        "simulate scenarios, compare controllers, reproduce the paper, verify its theorems."))
    parser.add_argument("--version", action="version", version=f"proxsmc {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for name in SUBCOMMANDS:
        try:
            mod = importlib.import_module(f"{__name__}.{name}")
        except ModuleNotFoundError as exc:
            if exc.name == f"{__name__}.{name}":
                continue
            raise
        p = mod.add_parser(sub)
        p.set_defaults(_run=mod.run)
    return parser


def _one_line_warnings(command: str):
    """``warnings.formatwarning`` for the command line: ``proxsmc CMD: warning: Category:
    message`` on one line, without the source file's path and line."""
    def fmt(message, category, filename, lineno, line=None):
        return f"proxsmc {command}: warning: {category.__name__}: {message}\n"

    return fmt


def _quiet_stdout() -> None:
    """After a closed pipe (``proxsmc examples | head -1``): point stdout at /dev/null, so
    that the interpreter's last flush does not complain."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError, AttributeError):
        pass  # stdout is no file (a test's capture): nothing to quiet


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "_run", None):
        parser.print_help()
        return 2
    from ..engine import tier

    tier.on_compile(lambda text: print(f"proxsmc: {text}", file=sys.stderr, flush=True))
    old_format = warnings.formatwarning
    warnings.formatwarning = _one_line_warnings(args.command)
    try:
        return int(args._run(args) or 0)
    except (ParameterError, UserError) as exc:
        print(f"proxsmc {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"proxsmc {args.command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # the reader of stdout went away: stop quietly, as SIGPIPE would
        _quiet_stdout()
        return 141
    finally:
        warnings.formatwarning = old_format


if __name__ == "__main__":
    raise SystemExit(main())
