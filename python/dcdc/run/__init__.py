"""The main job: scenario -> bounds certificate and alpha_min -> plan ->
plan certificate -> closed-loop simulation -> MAVLink flight on a loopback
harness -> report (and the mission as a .skyc show), into one output folder (``dcdc run``, ``dcdc fly``).

Every stage writes the file the next one reads, so each can also be run
alone (``dcdc plan``, ``dcdc certify``, ``dcdc simulate``, ``dcdc fly``,
``dcdc report``). The flight is real: ``dcdc-sitl`` (N simulated PX4-like
vehicles on loopback UDP) and ``dcdc-mavlink`` (the bridge) run as their own
processes and exchange MAVLink 2 datagrams (`flight`).

The job is the list `STAGES`; `run` makes the run's context and calls each
stage on it in turn. A stage (`stages`) is one function of the context
(`context.RunContext`: the folder, the scenario, the options, the summary
being built, the echo function and the results so far), declared with its
header by the `context.stage` decorator. It reads what the earlier stages
found from the context, writes its file, prints its own lines, adds its
figures to the summary and returns its output, which the later stages find
under its name in ``ctx.results``. So a new stage is one function in
``stages.py`` and one line in `STAGES`: the mission stage (``stages.mission``,
after the prediction, which may retime the plan) went in that way::

    @stage(lambda ctx: f"every vehicle's timeline from its home ({ctx.options.homes}) to its landing")
    def mission(ctx: RunContext) -> Mission:
        built = build_mission(ctx.plan, homes, ctx.options.landing)
        built.save(ctx.out / "mission.npz")
        ...                          # its lines, its summary keys
        return built                 # the later stages: ctx.results["mission"]
 A stage that runs only sometimes gives the
decorator an ``unless=`` that says why not (the fly stage).
"""

from __future__ import annotations

from pathlib import Path as FilePath
from typing import Any, Callable

from ..scenario import Scenario
from . import stages
from .context import BOUNDS_BUDGET_S, RunContext, RunOptions, numpy_default, stage, write_json
from .flight import FlightError, console_script, fly, free_port_block
from .stages import INDEPENDENT_BOUNDS_MAX_AGENTS, SIM_RECORD_SAMPLES
from .summary import summary_lines

__all__ = ["BOUNDS_BUDGET_S", "INDEPENDENT_BOUNDS_MAX_AGENTS", "SIM_RECORD_SAMPLES", "STAGES", "FlightError",
           "RunContext", "RunOptions", "console_script", "fly", "free_port_block", "numpy_default", "run",
           "stage", "summary_lines", "write_json"]

STAGES: tuple[Callable[[RunContext], Any], ...] = (
    stages.validate,
    stages.bounds,
    stages.plan,
    stages.certify,
    stages.predict,
    stages.mission,
    stages.show,
    stages.simulate,
    stages.fly,
    stages.report,
)


def run(scenario: Scenario, out_dir: str | FilePath, fly_plan: bool = True,
        start: str = "random", seed: int = 1, certify_policy: str = "repair",
        echo: Callable[[str], Any] = print, fit_progress=None, sim_progress=None,
        fly_speed: float | None = None, retime_policy: str = "off",
        bounds_budget_s: float = BOUNDS_BUDGET_S, homes: str = "start",
        landing: str = "homes", prediction=None, scheduler: str | None = None) -> dict[str, Any]:
    """The whole pipeline into `out_dir`; returns the summary (also written
    to ``summary.json``). ``summary["ok"]`` is False when the plan is not
    certified, the predicted tracking error is above delta, or the
    simulation or the flight broke an assumption.

    `retime_policy`: "off" (a plan predicted above delta is not flown; the
    smallest retiming factor that would bring it under is proposed) or
    "auto" (that factor is applied, and the retimed plan certified,
    simulated and flown). `bounds_budget_s`: the bounds stage's budget of
    wall time; Ctrl-C there writes its partial answer to bounds.json and
    stops the run (KeyboardInterrupt). `homes` and `landing`: the mission's
    (``dcdc mission --homes/--landing``; "start": under the formation's
    start, where the flight's harness spawns its vehicles). `prediction`:
    the predict stage's dcdc.predict.BoundOptions (draws, quantile,
    confidence, workers); `scheduler`: a Dask scheduler its draws fly on."""
    options = RunOptions(fly=fly_plan, start=start, seed=seed, certify_policy=certify_policy,
                         retime_policy=retime_policy, fly_speed=fly_speed, bounds_budget_s=bounds_budget_s,
                         fit_progress=fit_progress, sim_progress=sim_progress, homes=homes,
                         landing=landing, prediction=prediction, scheduler=scheduler)
    ctx = RunContext.begin(scenario, out_dir, options, echo)
    for run_stage in STAGES:
        run_stage(ctx)
    write_json(ctx.out / "summary.json", ctx.summary)
    return ctx.summary
