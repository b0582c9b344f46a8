"""The ``dcdc`` command: ``dcdc <subcommand> ...``; ``dcdc --help`` lists them.

Exit status: 0 on success, 1 when a certificate does not hold, 2 on bad input
(the error goes to stderr). With ``--json`` stdout gets exactly one JSON
object, the result or the error (its fields: ``common``'s docstring).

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

from .. import _core, threads
from ..plan import PlanError
from ..scenario import ScenarioError, builtin_names
from . import calibrate, campaign, certify, export, mission, plan, run, simulate, team
from .common import (EXIT_BAD_INPUT, EXIT_INTERRUPTED, EXIT_NOT_CERTIFIED, EXIT_OK, BadArguments,
                     Parser, Refused, UsageError, error_object, is_json_flag, parse_times, write_error,
                     write_json)

__all__ = ["COMMANDS", "EXIT_BAD_INPUT", "EXIT_INTERRUPTED", "EXIT_NOT_CERTIFIED", "EXIT_OK", "UsageError",
           "build_parser", "main", "parse_times"]

# The command modules, in the order `dcdc --help` lists their commands.
COMMANDS = (team, plan, certify, mission, export, run, simulate, campaign, calibrate)

# Bad input: exit status 2. ValueError and IndexError are bad input the core
# caught (a time outside a path, a bad size...); OSError a file that cannot
# be read or written.
_BAD_INPUT = (ScenarioError, UsageError, PlanError, _core.TeamError, ValueError, IndexError)


def _build(parser_class: type[argparse.ArgumentParser]) -> tuple[argparse.ArgumentParser, argparse.Action]:
    """The top parser (its subcommands' parsers are of the same class) and
    its subparsers action."""
    parser = parser_class(
        prog="dcdc",
        description="Deep continuum deformation coordination of quadcopter teams. "
                    f"SCENARIO is a TOML file or a built-in name ({', '.join(builtin_names())}).")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for module in COMMANDS:
        module.register(sub)
    for command in sub.choices.values():
        command.add_argument("--threads", type=int, default=None, metavar="N",
                             help="threads of the C++ core's parallel loops (default: $DCDC_THREADS, "
                                  "else every core); results do not depend on it")
    return parser, sub


def build_parser() -> argparse.ArgumentParser:
    """The parser of every command (argparse's, exiting on a usage error);
    ``parse_args`` sets ``run``, the handler."""
    return _build(argparse.ArgumentParser)[0]


def _wants_json(sub: argparse.Action, argv: list[str]) -> bool:
    """Whether argv asks a command that has --json for it (before any '--')."""
    command = sub.choices.get(argv[0]) if argv else None
    if command is None or command.get_default("json") is None:
        return False
    options = argv[1:argv.index("--")] if "--" in argv else argv[1:]
    return any(is_json_flag(token) for token in options)


def _parse(argv: list[str]) -> argparse.Namespace:
    """argparse's parse, its usage errors printed as argparse prints them
    (exit status 2), with the --json error object when asked for."""
    parser, sub = _build(Parser)
    try:
        return parser.parse_args(argv)
    except BadArguments as bad:
        bad.parser.print_usage(sys.stderr)
        if _wants_json(sub, argv):
            write_json(error_object(argv[0], EXIT_BAD_INPUT, "bad_input", str(bad)))
        bad.parser.exit(EXIT_BAD_INPUT, f"{bad.parser.prog}: error: {bad}\n")


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    args = _parse(argv)

    def fail(status: int, kind: str, reason: str, **how) -> int:
        return write_error(args.command, status, kind, reason, args.json if "json" in args else False, **how)

    try:
        threads.from_environment()
        if args.threads is not None:
            threads.set_threads(args.threads)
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
