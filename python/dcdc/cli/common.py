"""What the commands share: the exit statuses, the errors that end a command,
the argument groups several commands declare (scenario input, ``-o``,
``--json``, ``--budget``, a flight's clock), the progress printers, and the
one writer of every command's ``--json`` output, its result or its error.

``--json`` prints exactly one JSON object on stdout, whatever happens. On
success it is the command's result, as documented with the command. When the
command ends without one (bad input, a refusal, Ctrl-C) it is the error object
written by ``write_error``::

    {"ok": false, "command": "plan", "exit_status": 1, "kind": "not_certified",
     "error": "plan of 'gap' is not certified: ...; no plan written"}

* ``ok``: always false (a result that is itself a verdict, such as a
  certificate that does not hold, is a result, not an error object).
* ``command``: the subcommand, as typed.
* ``exit_status``: the process's exit status, the same as without --json.
* ``kind``: ``bad_input`` (exit status 2: an argument, a scenario or a file
  that cannot be used, argparse's own errors included), ``not_certified``
  (1: the plan's certificate does not hold and nothing was written),
  ``not_feasible`` (1: beyond the vehicle profile's limits even retimed),
  ``failed`` (1: the job could not run, e.g. the flight harness did not
  start), ``interrupted`` (130: Ctrl-C).
* ``error``: the reason, the message stderr gets after ``dcdc COMMAND:``
  (without its ``error:`` label).
* Some kinds add their own fields: an interrupted campaign has
  ``runs_written``.

The human message still goes to stderr, as without --json.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from typing import Any, Callable

import numpy as np

EXIT_OK = 0
EXIT_NOT_CERTIFIED = 1
EXIT_BAD_INPUT = 2
EXIT_INTERRUPTED = 130  # Ctrl-C, after the partial answer


class UsageError(ValueError):
    """A command-line argument that cannot be used."""


class Refused(Exception):
    """A command that ends without its result (a plan that does not certify,
    an interrupted campaign): ``dcdc COMMAND: REASON`` goes to stderr (after
    ``lead``), the error object of ``kind`` to stdout under --json, and the
    process exits with ``exit_status``. ``details`` are extra fields of the
    error object."""

    def __init__(self, reason: str, kind: str = "not_certified", exit_status: int = EXIT_NOT_CERTIFIED,
                 lead: str = "", **details: Any):
        super().__init__(reason)
        self.kind, self.exit_status, self.lead, self.details = kind, exit_status, lead, details


class BadArguments(Exception):
    """argparse's error, raised instead of exiting so that main can also
    write the --json error object (see Parser)."""

    def __init__(self, parser: argparse.ArgumentParser, message: str):
        super().__init__(message)
        self.parser = parser


class Parser(argparse.ArgumentParser):
    """argparse.ArgumentParser whose usage errors raise BadArguments; main
    prints them as argparse does (usage, then 'PROG: error: MESSAGE', exit
    status 2). The subcommands' parsers are of this class too."""

    def error(self, message: str):
        raise BadArguments(self, message)


# ------------------------------------------------------------ output

def write_json(value: Any, default: Callable[[Any], Any] | None = None) -> None:
    """A command's --json result: one object, indented, on stdout."""
    json.dump(value, sys.stdout, indent=2, default=default)
    sys.stdout.write("\n")


def error_object(command: str, exit_status: int, kind: str, reason: str, **details: Any) -> dict:
    """The --json error object (module docstring)."""
    return {"ok": False, "command": command, "exit_status": exit_status, "kind": kind, "error": reason,
            **details}


def write_error(command: str, exit_status: int, kind: str, reason: str, wants_json: bool,
                label: str = "", lead: str = "", **details: Any) -> int:
    """A command that ends without its result: 'LEAD dcdc COMMAND: LABEL REASON'
    on stderr and, when --json was asked for, the error object on stdout.
    Returns the exit status."""
    print(f"{lead}dcdc {command}: {label}{reason}", file=sys.stderr)
    if wants_json:
        write_json(error_object(command, exit_status, kind, reason, **details))
    return exit_status


def to_stderr(text: str) -> None:
    """The progress echo of a command whose stdout is its --json result."""
    print(text, file=sys.stderr, flush=True)


# ------------------------------------------------------------ arguments

def add_scenario(p: argparse.ArgumentParser, dest: str = "scenario") -> None:
    """The SCENARIO positional: a TOML file or a built-in name."""
    p.add_argument(dest, metavar="SCENARIO")


def add_plan(p: argparse.ArgumentParser) -> None:
    """The PLAN.npz positional (a file of dcdc plan)."""
    p.add_argument("plan", metavar="PLAN.npz")


def add_output(p: argparse.ArgumentParser, metavar: str, required: bool = True,
               help: str | None = None) -> None:
    """-o/--output: what the command writes."""
    p.add_argument("-o", "--output", metavar=metavar, required=required, help=help)


def add_json(p: argparse.ArgumentParser, help: str) -> None:
    """--json: the result (or the error, module docstring) as one JSON object on stdout."""
    p.add_argument("--json", action="store_true", help=help)


def is_json_flag(token: str) -> bool:
    """--json or an abbreviation argparse accepts for it (no other option of
    any command begins with --j)."""
    return token.startswith("--j") and "--json".startswith(token)


def positive_seconds(text: str) -> float:
    """--budget: a positive number of seconds."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number of seconds, got {text!r}") from None
    if not (value > 0 and math.isfinite(value)):
        raise argparse.ArgumentTypeError(f"{text}: must be a positive number of seconds")
    return value


def add_budget(p: argparse.ArgumentParser, default: float | None, help: str) -> None:
    """--budget SECONDS: the wall time a bounds search may take."""
    p.add_argument("--budget", type=positive_seconds, default=default, metavar="SECONDS", help=help)


def flight_speed(text: str) -> float | None:
    """--speed / --fly-speed: a positive number, or 'lockstep' (None)."""
    if text == "lockstep":
        return None
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number or 'lockstep', got {text!r}") from None
    if not 0.01 <= value <= 1000:
        raise argparse.ArgumentTypeError(f"{text}: must be in [0.01, 1000] or 'lockstep'")
    return value


def add_flight_speed(p: argparse.ArgumentParser, flag: str, help: str) -> None:
    """--speed / --fly-speed K|lockstep: the flight harness's clock."""
    p.add_argument(flag, type=flight_speed, default=None, metavar="K|lockstep", help=help)


def parse_times(spec: str, t0: float, tf: float) -> np.ndarray:
    """Times from 'START:STOP:STEP' (STOP included when on the grid), a comma
    list '0,15,30', or one number; all must lie in [t0, tf] seconds."""
    try:
        if ":" in spec:
            parts = [float(x) for x in spec.split(":")]
            if len(parts) != 3:
                raise ValueError
            start, stop, step = parts
            if not step > 0:
                raise UsageError(f"--times {spec}: STEP must be positive")
            count = int(np.floor((stop - start) / step + 1e-9)) + 1
            if count < 1:
                raise UsageError(f"--times {spec}: STOP is before START")
            times = start + step * np.arange(count)
        else:
            times = np.array([float(x) for x in spec.split(",")])
    except UsageError:
        raise
    except ValueError:
        raise UsageError(
            f"--times {spec!r}: expected START:STOP:STEP, a comma list or one number") from None
    if not np.all(np.isfinite(times)):
        raise UsageError(f"--times {spec}: times must be finite")
    bad = times[(times < t0 - 1e-12) | (times > tf + 1e-12)]
    if bad.size:
        worst = bad.max() if bad.max() > tf else bad.min()
        raise UsageError(f"--times {spec}: {worst:g} s is outside the scenario's [{t0:g}, {tf:g}] s")
    return np.clip(times, t0, tf)


# ------------------------------------------------------------ progress

class FitProgress:
    """Prints the fit's progress to stderr about twice a second (a fit that
    ends sooner prints nothing but its report)."""

    def __init__(self, method: str, total: int | None):
        self.method, self.total = method, total
        self.start = time.monotonic()
        self.last = self.start

    def __call__(self, iteration: int, cost: float) -> bool:
        now = time.monotonic()
        if now - self.last >= 0.5:
            self.last = now
            unit = "epoch" if self.method == "sgd" else "iteration"
            of = f"/{self.total}" if self.total else ""
            print(f"  {unit} {iteration}{of}: cost {cost:.3e} ({now - self.start:.1f} s)",
                  file=sys.stderr, flush=True)
        return True


class SimProgress:
    """Prints the simulated time to stderr about twice a second of wall time,
    with the wall time since this simulation began (a simulation that
    starts over, or one of another length, begins anew)."""

    def __init__(self):
        self.start = time.monotonic()
        self.last = self.start
        self.t = -math.inf
        self.end = None

    def __call__(self, t: float, end: float) -> bool:
        now = time.monotonic()
        if end != self.end or t < self.t:
            self.start = self.last = now
            self.end = end
        self.t = t
        if now - self.last >= 0.5:
            self.last = now
            print(f"  t = {t:.1f} / {end:.1f} s ({now - self.start:.1f} s)", file=sys.stderr, flush=True)
        return True
