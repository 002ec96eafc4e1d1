"""The exit statuses of the ``proxsmc`` command, in one table.

The commands return these numbers (``proxsmc.cli.main`` and each subcommand's ``run``);
``tests/test_docs.py`` reads the CLI's source and fails when a command can exit with a
status this table does not list, or lists a command that never returns it.  The
documentation's exit-code page is generated from it.
"""

from __future__ import annotations

__all__ = ["EXIT_CODES"]

# status -> (meaning, the commands that return it; "all" for every command)
EXIT_CODES: dict[int, tuple[str, tuple[str, ...]]] = {
    0: ("success: the command did its work (verify: every applicable check holds)", ("all",)),
    1: ("the command ran but its result is negative: verify found a check that fails; tune "
        "found no trial meeting the constraints (no tuned.toml written)", ("verify", "tune")),
    2: ("usage error: a bad flag, an unreadable or invalid scenario, an impossible value "
        "(one line on stderr naming the input, no traceback); identify: a fit that did not "
        "converge (nothing written); no command given", ("all",)),
    3: ("the rig was lost: max_timeouts consecutive samples without a valid measurement (the "
        "safe output was sent before stopping)", ("run",)),
    130: ("interrupted (Ctrl-C); sweep and tune keep what they finished and resume when run "
          "again with the same command; run sends the safe output first", ("all",)),
    141: ("the output's reader closed the pipe (e.g. `proxsmc examples | head -1`): nothing "
          "more is printed", ("all",)),
}
