"""A campaign on Dask: the worker's task and plan plugin, batching, and
the loop that writes runs as they come back. See dcdc.campaign."""

from __future__ import annotations

import json
import math
import os
import time
import uuid
from pathlib import Path as FilePath
from typing import Any, Callable

try:
    from distributed import WorkerPlugin
except ImportError as error:  # pragma: no cover - a dependency (pyproject.toml, scripts/setup.sh)
    raise ImportError("dcdc campaigns need dask.distributed: run scripts/setup.sh or "
                      "pip install 'dask[distributed]'") from error

from .. import _core
from ..plan import Plan
from ..jsonsafe import jsonable
from .spec import CampaignError, CampaignSpec, plan_digest, run_record
from .stats import aggregate, write_figures
from .store import (AGGREGATE_FILE, FORMAT, RUNS_FILE, SPEC_FILE, _append_runs, _write_json, begin, prepare,
                    read_runs)

# Batching: a task holds runs worth about this much wall time (at the rate
# below), and there are at least this many tasks per worker.
TASK_TARGET_S = 5.0
TASKS_PER_WORKER = 4
VEHICLE_STEPS_PER_S = 2.0e6  # one core, bench/RESULTS.md (sim_bench)
CONNECT_TIMEOUT_S = 20.0  # --scheduler: how long to try to reach it


class CampaignIncomplete(RuntimeError):
    """Some tasks failed for good (e.g. their workers kept dying): their
    runs are missing from runs.jsonl, every other run is written."""


# On a worker process: each registered campaign's plan by digest, as
# (TOML, params) from its plugin, and built once first used (a few kept:
# campaigns of other plans may share the cluster).
_PAYLOADS: dict[str, dict[str, Any]] = {}
_PLANS: dict[str, Plan] = {}
_PLANS_KEPT = 4


def _worker_plan(digest: str) -> Plan:
    plan = _PLANS.get(digest)
    if plan is None:
        from ..scenario import load_scenario_text

        payload = _PAYLOADS.get(digest)
        if payload is None:
            raise RuntimeError(f"campaign plan {digest[:12]} is not on this worker (its plugin did not run)")
        plan = Plan(load_scenario_text(payload["scenario"], "campaign plan"), payload["params"])
        while len(_PLANS) >= _PLANS_KEPT:
            _PLANS.pop(next(iter(_PLANS)))
        _PLANS[digest] = plan
    return plan


def run_batch(digest: str, spec: dict[str, Any], runs: list[int]) -> list[dict[str, Any]]:
    """The task a worker runs: the records of `runs` of the plan `digest`
    (put on every worker by :class:`PlanPlugin`) under `spec` (a resolved
    CampaignSpec dict). The plan is built once per worker process."""
    plan = _worker_plan(digest)
    resolved = CampaignSpec.from_dict(spec)
    return [run_record(plan, resolved, k)[0] for k in runs]


class PlanPlugin(WorkerPlugin):
    """A dask WorkerPlugin that puts a campaign's plan on every worker,
    including those that join or are restarted later (the scheduler sets
    plugins up on each new worker), so tasks carry only the plan's digest
    and go to whichever worker is free."""

    def __init__(self, plan: Plan):
        self.payload = _payload(plan)
        self.name = f"dcdc-campaign-plan-{self.payload['digest'][:16]}"

    def setup(self, worker) -> None:
        _PAYLOADS[self.payload["digest"]] = self.payload
        # A worker runs one task per Dask thread: the core's loops stay on it.
        _core.set_threads(1)

    def teardown(self, worker) -> None:
        _PAYLOADS.pop(self.payload["digest"], None)
        _PLANS.pop(self.payload["digest"], None)


def _payload(plan: Plan) -> dict[str, Any]:
    return {"digest": plan_digest(plan), "scenario": plan.scenario.to_toml(), "params": plan.params}


# ---------------------------------------------------------------- the campaign

def _cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


class _Cluster:
    """A dask.distributed Client on `scheduler` (an address), or on an
    embedded LocalCluster of `workers` single-threaded worker processes."""

    def __init__(self, scheduler: str | None, workers: int | None):
        import logging

        from dask.distributed import Client, LocalCluster

        self.cluster = None
        if scheduler:
            try:
                self.client = Client(scheduler, timeout=f"{CONNECT_TIMEOUT_S}s")
            except (OSError, TimeoutError, ValueError) as error:
                raise CampaignError(f"--scheduler {scheduler}: cannot connect: {error}") from None
            self.label = scheduler
        else:
            n = workers or _cores()
            self.cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                        dashboard_address=":0",  # None would take 8787, shared by all
                                        silence_logs=logging.ERROR)
            self.client = Client(self.cluster)
            self.label = f"LocalCluster of {n} worker process{'es' if n != 1 else ''}"

    def close(self) -> None:
        self.client.close()
        if self.cluster is not None:
            self.cluster.close()


def batch_size(plan: Plan, spec: CampaignSpec, runs: int, workers: int) -> int:
    """Runs per task: about TASK_TARGET_S seconds of simulation each, and at
    least TASKS_PER_WORKER tasks per worker."""
    steps = len(plan.agent_ids) * max(1, round((plan.tf - plan.t0) * spec.rate_hz))
    per_run_s = steps / VEHICLE_STEPS_PER_S + 0.005
    by_time = max(1, int(TASK_TARGET_S / per_run_s))
    by_spread = max(1, math.ceil(runs / (TASKS_PER_WORKER * workers)))
    return min(by_time, by_spread)


Progress = Callable[[int, int, list], Any]


def run_campaign(source: str | os.PathLike | Plan, out_dir: str | os.PathLike, runs: int,
                 spec: CampaignSpec | None = None, scheduler: str | None = None,
                 workers: int | None = None, batch: int | None = None, resume: bool = False,
                 progress: Progress | None = None, client: Any = None,
                 echo: Callable[[str], Any] | None = None) -> dict[str, Any]:
    """Fly `runs` runs of the plan of `source` (PLAN|SCENARIO, see
    :func:`load_source`) under `spec` into `out_dir`; returns the aggregates,
    also written to DIR/campaign.json with the histograms in DIR/figures.

    scheduler: a Dask scheduler address (tcp://HOST:8786); None starts a
      LocalCluster of `workers` processes (default: one per core). client:
      an existing dask.distributed Client to use instead (not closed).
    batch: runs per task (default :func:`batch_size`).
    resume: continue the campaign in DIR: only runs runs.jsonl lacks are
      computed (`runs` may be larger than before).
    progress(done, total, records): after each batch is written (records:
      the batch's); done counts every written run of 0..runs-1.
    Ctrl-C (KeyboardInterrupt) writes the aggregates of what came back
    (``complete`` false) and re-raises; a task that failed for good (e.g. a
    worker killed again and again) leaves its runs missing and raises
    CampaignIncomplete after the others are written. Bad input raises
    CampaignError (or the PlanError / ScenarioError of the source) before
    anything is written."""
    spec = spec or CampaignSpec()
    if not (isinstance(runs, int) and runs >= 1):
        raise CampaignError(f"--runs {runs!r}: must be a positive integer")
    if batch is not None and not (isinstance(batch, int) and batch >= 1):
        raise CampaignError(f"--batch {batch!r}: must be a positive integer")
    if workers is not None and not (isinstance(workers, int) and workers >= 1):
        raise CampaignError(f"--workers {workers!r}: must be a positive integer")
    say = echo or (lambda text: None)
    out = FilePath(out_dir)
    plan, resolved, content, started_before = prepare(source, out, spec, resume=resume)
    runs_path = out / RUNS_FILE
    records = {k: r for k, r in read_runs(runs_path).items() if k < runs}
    missing = [k for k in range(runs) if k not in records]
    started = time.monotonic()
    info: dict[str, Any] = {"computed": 0, "reused": len(records), "scheduler": None, "workers": None,
                            "batch": None, "cluster_start_s": 0.0}
    failures: list[str] = []
    interrupted = False
    if missing:
        own = None
        try:
            if client is None:
                own = _Cluster(scheduler, workers)
                active, label = own.client, own.label
            else:
                active, label = client, str(getattr(client.scheduler, "address", "the given client"))
            info["cluster_start_s"] = round(time.monotonic() - started, 3)
            if not started_before:  # only now: an unreachable scheduler leaves DIR as it was
                begin(out, plan, content)
            n_workers = max(1, len(active.scheduler_info()["workers"]))
            size = batch or batch_size(plan, resolved, len(missing), n_workers)
            info.update(scheduler=label, workers=n_workers, batch=size)
            say(f"campaign: {len(missing)} runs to fly ({len(records)} already in {runs_path}) on "
                f"{label}, {size} runs per task")
            info["computed"], failures = _fly(active, plan, resolved, missing, size, runs_path, records,
                                              runs, progress)
        except KeyboardInterrupt:
            interrupted = True
        finally:
            if own is not None:
                own.close()
    seconds = time.monotonic() - started
    if interrupted and not (out / SPEC_FILE).exists():  # before the campaign began: nothing to sum up
        raise KeyboardInterrupt
    result = _finish(out, plan, content, records, runs, info, seconds, complete=not interrupted and not failures)
    if interrupted:
        raise KeyboardInterrupt
    if failures:
        raise CampaignIncomplete(f"{len(failures)} tasks failed (their runs are missing; --resume "
                                 f"retries them): {failures[0]}")
    return result


def _fly(client, plan: Plan, spec: CampaignSpec, missing: list[int], size: int, runs_path: FilePath,
         records: dict[int, dict[str, Any]], runs: int, progress: Progress | None) -> tuple[int, list[str]]:
    from dask.distributed import as_completed

    token = uuid.uuid4().hex[:8]
    plugin = PlanPlugin(plan)
    try:
        client.register_plugin(plugin, name=plugin.name)
    except (ImportError, AttributeError, TypeError) as error:  # a worker without dcdc
        raise CampaignError(f"the Dask workers cannot load dcdc's campaign plan ({type(error).__name__}: "
                            f"{error}); install dcdc on every worker") from None
    digest = plugin.payload["digest"]
    spec_dict = spec.to_dict()
    futures = []
    for start in range(0, len(missing), size):
        chunk = missing[start:start + size]
        futures.append(client.submit(run_batch, digest, spec_dict, chunk, pure=False,
                                     key=f"dcdc-campaign-{token}-runs-{chunk[0]}-{chunk[-1]}"))
    computed, failures = 0, []
    try:
        for future in as_completed(futures):
            try:
                batch_records = future.result()
            except Exception as error:  # noqa: BLE001 - a task that failed for good
                failures.append(f"{future.key}: {type(error).__name__}: {error}")
                continue
            _append_runs(runs_path, batch_records)
            for r in batch_records:
                records[r["run"]] = r
            computed += len(batch_records)
            if progress is not None:
                progress(len(records), runs, batch_records)
    finally:
        for f in futures:
            f.cancel()
        try:
            client.unregister_worker_plugin(plugin.name)
        except Exception:  # noqa: BLE001 - a cluster going down takes its plugins with it
            pass
    return computed, failures


def _finish(out: FilePath, plan: Plan, content: dict[str, Any], records: dict[int, dict[str, Any]],
            runs: int, info: dict[str, Any], seconds: float, complete: bool) -> dict[str, Any]:
    rows = [records[k] for k in sorted(records)]
    scenario = plan.scenario
    result = {"format": FORMAT, "complete": complete and len(rows) == runs, "runs_requested": runs,
              "plan": content["plan"], "spec": content["spec"]}
    cert_path = out / "certificate.json"
    if cert_path.exists():
        cert = json.loads(cert_path.read_text(encoding="utf-8"))
        result["certificate"] = {k: cert.get(k) for k in ("safe", "clearance_lower_bound_m", "required_m")}
    result.update(aggregate(rows, scenario.delta_m, scenario.epsilon_m))
    paths = write_figures(rows, out / "figures", scenario.delta_m, scenario.epsilon_m, list(plan.agent_ids))
    result["histograms"] = [str(p.relative_to(out)) for p in paths]
    computed = info.get("computed", 0)
    flying = seconds - info.get("cluster_start_s", 0.0)
    result["timing"] = dict(info, seconds=round(seconds, 3),
                            runs_per_second=(computed / flying if computed and flying > 0 else None))
    _write_json(out / AGGREGATE_FILE, jsonable(result))
    return result
