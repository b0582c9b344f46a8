"""``dcdc campaign``: N disturbed closed-loop flights of a plan on Dask, and
how often delta and the separation held."""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path as FilePath

from .common import (EXIT_INTERRUPTED, EXIT_NOT_CERTIFIED, EXIT_OK, Refused, UsageError, add_json,
                     add_output, to_stderr, write_json)


def _numbers(text: str, count: tuple[int, ...], what: str) -> list[float]:
    """`count` comma-separated finite numbers (argparse type helper)."""
    try:
        values = [float(x) for x in text.split(",")]
    except ValueError:
        values = []
    if len(values) not in count or not all(math.isfinite(v) for v in values):
        raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}")
    return values


def _wind(text: str) -> list[float]:
    return _numbers(text, (2,), "MEAN_MS,GUST_MS (e.g. 3,1.5)")


def _rotor_failure(text: str) -> list[float]:
    return _numbers(text, (1, 2), "P or P,EFFICIENCY (e.g. 0.001 or 0.001,0.5)")


class _CampaignProgress:
    """A progress bar on stderr: rewritten in place on a terminal, a line
    every few seconds otherwise."""

    def __init__(self, total_new: int):
        self.start = time.monotonic()
        self.last = 0.0
        self.new = 0
        self.total_new = total_new
        self.exceeded = self.broken = 0
        self.tty = sys.stderr.isatty()

    def __call__(self, done: int, total: int, records: list) -> None:
        self.new += len(records)
        self.exceeded += sum(r["delta_exceeded"] for r in records)
        self.broken += sum(r["separation_broken"] for r in records)
        now = time.monotonic()
        if not (self.tty or now - self.last >= 5.0 or done == total):
            return
        self.last = now
        elapsed = now - self.start
        rate = self.new / elapsed if elapsed > 0 else 0.0
        eta = (total - done) / rate if rate > 0 else math.inf
        width = 30
        bar = "#" * round(width * done / total) + "-" * (width - round(width * done / total))
        line = (f"  [{bar}] {done}/{total} runs, {rate:.2f} runs/s, ETA {eta:.0f} s; "
                f"delta exceeded {self.exceeded}, separation broken {self.broken} (of {self.new} new)")
        print(("\r" + line) if self.tty else line, end="" if self.tty and done < total else "\n",
              file=sys.stderr, flush=True)


def _contingency_lines(result: dict, spec: dict, p) -> list[str]:
    """What the certified stop did: how often it was flown, and whether every
    pair then stayed 2 epsilon apart."""
    if spec.get("on_breach") != "stop":
        return ["  on a breach: continue (no stop flown)"]
    lines = [p("contingency", f"certified stop (T = {spec['stop_duration_s']:.2f} s) flown on a breach")]
    flown = result["contingency_runs"] - result["contingency_too_late_runs"]
    if flown:
        lines.append(p("separation_held_after_contingency", "  separation then held", of=flown,
                       unit="stops flown"))
    if result["contingency_too_late_runs"]:
        lines.append(f"  {result['contingency_too_late_runs']} breaches too late to stop within the plan")
    return lines


def _campaign_lines(result: dict, out_dir: str) -> list[str]:
    def p(name: str, what: str, of: int | None = None, unit: str = "runs") -> str:
        lo, hi = result[f"p_{name}_ci"]
        value = result[f"p_{name}"]
        return (f"  {what} in {result[f'{name}_runs']} of {result['runs'] if of is None else of} {unit}: p = "
                f"{'-' if value is None else f'{value:.4f}'} [{lo:.4f}, {hi:.4f}] "
                f"({100 * result['confidence']:g}% Clopper-Pearson)")

    def q(block: dict, key: str) -> str:
        value = (block.get("quantiles") or {}).get(key)
        return "inf" if value is None else f"{value:.4g} m"

    spec, d = result["spec"], result["spec"]["disturbances"]
    te, md = result["max_tracking_error_m"], result["min_distance_m"]
    worst = result["worst_runs"]["max_tracking_error"]
    closest = result["worst_runs"]["min_distance"]
    ff = result["first_failure"]
    lines = [
        f"campaign of {result['runs']} runs{'' if result['complete'] else ' (INCOMPLETE: ' + str(result['runs_requested']) + ' requested)'}"
        f" of {result['plan']['source']} ({result['plan']['agents']} agents, '{spec['profile']}' profile, "
        f"seed {spec['seed']})",
        f"  disturbances: wind {d['wind_mean_mps']:g} m/s from a random heading, gusts "
        f"{d['wind_gust_mps']:g} m/s; position noise {d['noise_position_std_m']:g} m; motor lag "
        f"{d['motor_lag_s']:g} s; rotor failure p = {d['rotor_failure_probability']:g} (efficiency "
        f"{d['rotor_failure_efficiency']:g}); setpoints "
        + (f"at {d['link_rate_hz']:g} Hz, lost p = {d['loss_probability']:g}" if d["link_rate_hz"] else "on board"),
        p("delta_exceeded", f"delta = {result['delta_m']:g} m exceeded"),
        p("separation_broken", f"separation (2 epsilon = {result['two_epsilon_m']:g} m) broken"),
        *_contingency_lines(result, spec, p),
        f"  max tracking error: median {q(te, '0.5')}, 95% {q(te, '0.95')}, max {q(te, '1')}"
        + (f" (run {worst[0]['run']}, seed {worst[0]['seed']})" if worst else ""),
        f"  min distance: min {q(md, '0')}, 5% {q(md, '0.05')}, median {q(md, '0.5')}"
        + (f" (run {closest[0]['run']}, seed {closest[0]['seed']})" if closest else ""),
        f"  what failed first: delta {ff['delta']} (after a rotor failure of that agent: "
        f"{ff['after_rotor_failure']}), separation {ff['separation']}, nothing {ff['none']}",
    ]
    timing = result["timing"]
    if timing.get("computed"):
        lines.append(f"  {timing['computed']} runs flown in {timing['seconds']:.1f} s "
                     f"({timing['runs_per_second']:.2f} runs/s) on {timing['scheduler']}, "
                     f"{timing['batch']} runs per task" + (f"; {timing['reused']} already written"
                                                           if timing["reused"] else ""))
    lines.append(f"  wrote {out_dir}/campaign.json, runs.jsonl, "
                 + ", ".join(result["histograms"]))
    return lines


def register(sub) -> None:
    """campaign."""
    p = sub.add_parser(
        "campaign", help="N disturbed closed-loop flights of a plan on Dask: how often delta and the "
                         "separation hold",
        description="Fly the plan (a PLAN.npz, or a SCENARIO fitted as dcdc run fits it) N times in closed "
                    "loop, each run under disturbances drawn from its own seed (--seed S and its number "
                    "k: --only k flies it again alone), on a dask.distributed cluster (a LocalCluster of "
                    "one worker process per core, or --scheduler). Writes DIR/runs.jsonl as runs come "
                    "back (--resume continues an interrupted campaign), DIR/campaign.json (probabilities "
                    "with exact Clopper-Pearson 95% intervals, quantiles, worst runs with their seeds), "
                    "DIR/figures/campaign_*.png and DIR/report.html. See docs/guide.md. Exit status 0, "
                    "1 when tasks failed for good, 2 on bad input, 130 when interrupted.")
    p.add_argument("source", metavar="PLAN|SCENARIO")
    p.add_argument("--runs", type=int, default=None, metavar="N", help="number of runs (0..N-1)")
    add_output(p, "DIR")
    p.add_argument("--profile", choices=["paper", "px4", "ardupilot"], default=None,
                   help="vehicle profile (default: the scenario's [vehicle])")
    p.add_argument("--wind", type=_wind, default=None, metavar="MEAN_MS,GUST_MS",
                   help="mean wind speed from a heading drawn per run, and gust amplitude, m/s "
                        "(default 3,1.5)")
    p.add_argument("--noise", type=float, default=0.0, metavar="SIGMA_M",
                   help="std of the position measurement noise, m (default 0)")
    p.add_argument("--motor-lag", type=float, default=None, metavar="S",
                   help="motor time constant, s (default: the profile's; 0 for paper)")
    p.add_argument("--rotor-failure", type=_rotor_failure, default=None, metavar="P[,EFFICIENCY]",
                   help="probability per vehicle and run that a rotor fails at a random time, keeping "
                        "EFFICIENCY of its thrust (default 0, and 0: dead)")
    p.add_argument("--loss", type=float, default=0.0, metavar="P",
                   help="probability that a vehicle misses a setpoint update and holds the last one "
                        "(default 0)")
    p.add_argument("--setpoint-rate", type=float, default=None, metavar="HZ",
                   help="setpoint updates per second (default: 50 with --loss, else the plan on board)")
    p.add_argument("--settle", type=float, default=5.0, metavar="S",
                   help="seconds before the tracking error counts (default 5, as dcdc simulate)")
    p.add_argument("--on-breach", choices=["stop", "continue"], default="stop",
                   help="when a vehicle first leaves delta: stop (default, as dcdc-mavlink) flies the "
                        "certified stop from then, the whole team to rest on its paths; continue flies on")
    p.add_argument("--seed", type=int, default=0, metavar="S", help="campaign seed (default 0)")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="an existing Dask scheduler, e.g. tcp://HOST:8786 (default: a LocalCluster)")
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help="LocalCluster worker processes (default: one per core)")
    p.add_argument("--batch", type=int, default=None, metavar="K",
                   help="runs per task (default: about 5 s of simulation per task)")
    p.add_argument("--only", type=int, default=None, metavar="K",
                   help="fly run K alone in this process, recorded into DIR/run-K.npz (compared with "
                        "the campaign's record of it when DIR has one)")
    p.add_argument("--resume", action="store_true",
                   help="continue the campaign in DIR: computes only the runs not yet written")
    p.add_argument("--no-report", action="store_true", help="do not write DIR/report.html")
    add_json(p, "print campaign.json (or the run's record) on stdout")
    p.set_defaults(run=cmd_campaign)




def cmd_campaign(args: argparse.Namespace) -> int:
    from .. import campaign as c

    if args.runs is None and args.only is None:
        raise UsageError("--runs N is required (or --only K for one run)")
    wind = args.wind if args.wind is not None else [c.DEFAULT_WIND_MEAN_MPS, c.DEFAULT_WIND_GUST_MPS]
    failure = args.rotor_failure or [0.0]
    spec = c.CampaignSpec(
        disturbances=c.Disturbances(
            wind_mean_mps=wind[0], wind_gust_mps=wind[1], noise_position_std_m=args.noise,
            motor_lag_s=args.motor_lag, rotor_failure_probability=failure[0],
            rotor_failure_efficiency=failure[1] if len(failure) > 1 else 0.0,
            loss_probability=args.loss, link_rate_hz=args.setpoint_rate),
        seed=args.seed, profile=args.profile, settle_s=args.settle, on_breach=args.on_breach)
    if args.only is not None:
        return _campaign_only(args, spec)
    progress = _CampaignProgress(args.runs)
    echo = to_stderr
    try:
        result = c.run_campaign(args.source, args.output, args.runs, spec, scheduler=args.scheduler,
                                workers=args.workers, batch=args.batch, resume=args.resume,
                                progress=progress, echo=echo)
    except KeyboardInterrupt:
        done = len(c.read_runs(FilePath(args.output) / c.RUNS_FILE))
        raise Refused(f"interrupted: {done} runs are written to {args.output}/{c.RUNS_FILE}; "
                      f"the same command with --resume continues", kind="interrupted",
                      exit_status=EXIT_INTERRUPTED, lead="\n", runs_written=done) from None
    if not args.no_report:
        from ..report import write_report

        echo(f"  writing {args.output}/report.html")
        write_report(args.output)
    if args.json:
        write_json(result)
    else:
        print("\n".join(_campaign_lines(result, args.output)))
    return EXIT_OK


def _campaign_only(args: argparse.Namespace, spec) -> int:
    """--only K: run K alone, in this process, recorded: DIR/run-K.npz."""
    from .. import campaign as c
    from ..run import SIM_RECORD_SAMPLES

    if args.only < 0 or (args.runs is not None and args.only >= args.runs):
        raise UsageError(f"--only {args.only}: runs are numbered 0..{(args.runs or 1) - 1}")
    plan, resolved, *_ = c.prepare(args.source, args.output, spec, write=False)
    duration = plan.tf - plan.t0
    rate = min(50.0, max(0.5, SIM_RECORD_SAMPLES / (len(plan.agent_ids) * max(duration, 1e-9))))
    print(f"flying run {args.only} of the campaign (seed {spec.seed}) alone...", file=sys.stderr)
    record, result = c.run_record(plan, resolved, args.only, record_rate_hz=rate)
    out = FilePath(args.output)
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"run-{args.only}.npz"
    result.save(path)
    stored = c.read_runs(out / c.RUNS_FILE).get(args.only)
    same = None
    if stored is not None:
        def strip(r):
            return {k: v for k, v in r.items() if k not in c.VOLATILE_KEYS}
        same = strip(json.loads(json.dumps(record))) == strip(stored)
    record = dict(record, output=str(path), matches_campaign_record=same)
    if args.json:
        write_json(record)
    else:
        print(f"run {args.only} (seed {record['seed']}): max tracking error "
              f"{record['max_tracking_error_m']} m (agent {record['max_tracking_error_agent']}), min distance "
              f"{record['min_distance_m']} m (agents {record['min_distance_pair']}); delta "
              f"{'EXCEEDED' if record['delta_exceeded'] else 'held'}, separation "
              f"{'BROKEN' if record['separation_broken'] else 'held'}; first failure {record['first_failure']}")
        print(f"  drawn: {json.dumps(record['drawn'])}")
        if same is not None:
            print(f"  {'identical to' if same else 'DIFFERENT FROM'} run {args.only} in {out / c.RUNS_FILE}")
        print(f"wrote {path} (dcdc report-figures {path} -o FIGURES)")
    return EXIT_OK if same is not False else EXIT_NOT_CERTIFIED


