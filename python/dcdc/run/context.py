"""What every stage of the main job takes: the run's options, its context
(the folder, the scenario, the summary being built, the echo function and
the results so far) and the `stage` decorator that gives a stage its header
line and its time."""

from __future__ import annotations

import functools
import json
import time
from dataclasses import dataclass, field
from pathlib import Path as FilePath
from typing import TYPE_CHECKING, Any, Callable

import numpy as np

if TYPE_CHECKING:
    from ..plan import Plan
    from ..profiles import Profile
    from ..scenario import Scenario

# The bounds stage's wall-time budget by default, s: past it the stage
# reports what it proved (UNDECIDED when the requirement lies between).
BOUNDS_BUDGET_S = 60.0


@dataclass(frozen=True)
class RunOptions:
    """How the run goes: ``dcdc run``'s options."""

    fly: bool = True                      # fly the plan over MAVLink (False: --no-fly)
    start: str = "random"                 # the fit's start (dcdc plan --start)
    seed: int = 1                         # the random start's seed
    certify_policy: str = "repair"        # the fit's answer to an uncertified plan (dcdc plan --certify)
    retime_policy: str = "off"            # "off": a plan predicted above delta is not flown; "auto": retimed
    fly_speed: float | None = None        # simulated seconds per wall second in flight; None: lockstep
    bounds_budget_s: float = BOUNDS_BUDGET_S  # the bounds stage's wall time, s
    fit_progress: Callable | None = None  # the fit's progress callback (dcdc.plan.fit_plan)
    sim_progress: Callable | None = None  # the simulations' progress callback (dcdc.simulate)
    homes: str = "start"                  # the mission's homes: "start" (under the formation's start), grid:S, CSV
    landing: str = "homes"                # the mission's landing spots: "homes" or a CSV of pads
    prediction: Any = None                # dcdc.predict.BoundOptions of the predict stage; None: its defaults
    scheduler: str | None = None          # a Dask scheduler for the prediction's draws; None: this machine

    def __post_init__(self) -> None:
        if self.retime_policy not in ("off", "auto"):
            raise ValueError(f"retime must be 'off' or 'auto', got {self.retime_policy!r}")


@dataclass
class RunContext:
    """One run: where it writes, what it runs on, and what it found so far.

    A stage reads the earlier stages' outputs from `results` (by stage name;
    `plan` and `certificate` name the two every later stage needs), adds its
    figures to `summary` and prints through `echo`."""

    out: FilePath                   # the output folder
    scenario: Scenario
    options: RunOptions
    echo: Callable[[str], Any]      # one line of the run's log
    vehicle: Profile                # the scenario's vehicle profile
    summary: dict[str, Any]         # summary.json, built stage by stage
    results: dict[str, Any] = field(default_factory=dict)  # stage name -> its output
    skipped: dict[str, str] = field(default_factory=dict)  # stage name -> why it did not run
    seconds: dict[str, float] = field(default_factory=dict)  # stage name -> its wall time, s

    @classmethod
    def begin(cls, scenario: Scenario, out_dir: str | FilePath, options: RunOptions,
              echo: Callable[[str], Any]) -> RunContext:
        """The context of a new run into `out_dir` (created, with its figures/)."""
        out = FilePath(out_dir)
        (out / "figures").mkdir(parents=True, exist_ok=True)
        team = scenario.team
        vehicle = scenario.profile()
        summary = {"scenario": scenario.name, "agents": team.size, "profile": vehicle.name,
                   "delta_m": scenario.delta_m, "delta_assumed_m": scenario.delta_m,
                   "epsilon_m": scenario.epsilon_m,
                   "required_m": scenario.required_m, "two_epsilon_m": 2 * scenario.epsilon_m}
        return cls(out, scenario, options, echo, vehicle, summary)

    @property
    def plan(self) -> Plan:
        """The plan to fly: the fit's, or its retiming (the predict stage)."""
        return self.results["plan"]

    @property
    def certificate(self) -> dict[str, Any]:
        """The certificate of `plan` (certificate.json)."""
        return self.results["certify"]


def stage(what: str | Callable[[RunContext], str],
          unless: Callable[[RunContext], str | None] | None = None):
    """Make `work(ctx)` a stage of the run, named as the function: a header
    line ``[k] name: what`` before it (`what` may be a function of the
    context), its wall time in ``ctx.seconds[name]`` and its output in
    ``ctx.results[name]``. `unless(ctx)` may give a reason not to run it:
    then the stage prints nothing, its output is None and the reason is in
    ``ctx.skipped[name]``."""
    def declare(work: Callable[[RunContext], Any]) -> Callable[[RunContext], Any]:
        name = work.__name__

        @functools.wraps(work)
        def run_stage(ctx: RunContext) -> Any:
            reason = unless(ctx) if unless else None
            if reason:
                ctx.skipped[name] = reason
                ctx.results[name] = None
                return None
            ctx.echo(f"[{len(ctx.seconds) + 1}] {name}: {what(ctx) if callable(what) else what}")
            start = time.monotonic()
            try:
                ctx.results[name] = work(ctx)
            finally:
                ctx.seconds[name] = round(time.monotonic() - start, 3)
            return ctx.results[name]

        return run_stage

    return declare


def write_json(path: FilePath, value: Any) -> None:
    path.write_text(json.dumps(value, indent=2, default=numpy_default), encoding="utf-8")


def numpy_default(value):
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")
