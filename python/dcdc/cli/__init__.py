"""The ``dcdc`` command: ``dcdc <subcommand> ...``; ``dcdc --help`` lists them.

Exit status: 0 on success, 1 when a certificate does not hold, 2 on bad input
(the error goes to stderr).

This module only builds the top parser and dispatches. Each command lives in
one module of this package, which declares its arguments beside its handler:
``register(subparsers)`` adds its parser(s), each with
``set_defaults(run=handler)``, and ``handler(args)`` returns the exit status.
A new command is a new module (or a function in its family's) and one entry
in ``COMMANDS``; what several commands share (arguments, progress, the JSON
writer) is in ``common``.
"""

from __future__ import annotations

import argparse
import sys

from .. import _core
from ..plan import PlanError
from ..scenario import ScenarioError, builtin_names
from . import campaign, certify, plan, run, simulate, team
from .common import (EXIT_BAD_INPUT, EXIT_INTERRUPTED, EXIT_NOT_CERTIFIED, EXIT_OK, Refused, UsageError,
                     parse_times, write_error)

__all__ = ["COMMANDS", "EXIT_BAD_INPUT", "EXIT_INTERRUPTED", "EXIT_NOT_CERTIFIED", "EXIT_OK", "UsageError",
           "build_parser", "main", "parse_times"]

# The command modules, in the order `dcdc --help` lists their commands.
COMMANDS = (team, plan, certify, run, simulate, campaign)

# Bad input: exit status 2. ValueError and IndexError are bad input the core
# caught (a time outside a path, a bad size...); OSError a file that cannot
# be read or written.
_BAD_INPUT = (ScenarioError, UsageError, PlanError, _core.TeamError, ValueError, IndexError)


def build_parser() -> argparse.ArgumentParser:
    """The parser of every command; ``parse_args`` sets ``run``, the handler."""
    parser = argparse.ArgumentParser(
        prog="dcdc",
        description="Deep continuum deformation coordination of quadcopter teams. "
                    f"SCENARIO is a TOML file or a built-in name ({', '.join(builtin_names())}).")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for module in COMMANDS:
        module.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)

    def fail(status: int, kind: str, reason: str, **how) -> int:
        return write_error(args.command, status, kind, reason, args.json if "json" in args else False, **how)

    try:
        return args.run(args)
    except Refused as refused:
        return fail(refused.exit_status, refused.kind, str(refused), lead=refused.lead, **refused.details)
    except _BAD_INPUT as error:
        return fail(EXIT_BAD_INPUT, "bad_input", str(error), label="error: ")
    except RuntimeError as error:  # e.g. the flight harness could not start
        return fail(EXIT_NOT_CERTIFIED, "failed", str(error), label="error: ")
    except BrokenPipeError:  # e.g. `dcdc positions paper | head`
        return EXIT_OK
    except KeyboardInterrupt:  # after a stage wrote its partial answer
        return fail(EXIT_INTERRUPTED, "interrupted", "interrupted")
    except OSError as error:
        return fail(EXIT_BAD_INPUT, "bad_input", str(error), label="error: ")
