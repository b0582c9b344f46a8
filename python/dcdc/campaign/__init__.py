"""Robustness campaigns: N disturbed closed-loop flights of one plan, on Dask.

A certificate says: if every vehicle stays within delta of its desired
position, no two collide. A campaign measures how often they do. Run k flies
the plan with :func:`dcdc.simulate` under disturbances drawn from its own seed
(the campaign's seed and k, so run k is reproducible alone), and is reduced to
a record (one JSON line of ``DIR/runs.jsonl``); the records are reduced to the
aggregates of ``DIR/campaign.json``: the probability that delta was exceeded
and that the separation broke, each with its exact Clopper-Pearson 95%
interval, quantiles of the max tracking error and of the min distance, and the
worst runs with their seeds. docs/guide.md ("Robustness campaigns") and
docs/simulator.md ("Disturbances") describe every disturbance and its default.

The runs go to a ``dask.distributed`` cluster: an embedded LocalCluster with
one single-threaded worker process per core by default, or an existing
scheduler by address. Runs are batched into tasks of a few seconds; each
batch's records are appended to runs.jsonl (flushed and synced) the moment it
comes back, so an interruption loses no run that came back, and a resumed
campaign computes only the runs that file lacks. A task whose worker dies is
retried by the scheduler on another worker.

Files in DIR: ``campaign-spec.json`` (what the campaign is: plan digest,
disturbances, seed; a resumed campaign must match it), ``plan.npz`` (the plan
flown), ``certificate.json`` (its plan certificate), ``runs.jsonl``,
``campaign.json``, ``figures/campaign_*.png``; ``run-K.npz`` from ``--only K``.
"""

from .cluster import (TASK_TARGET_S, TASKS_PER_WORKER, CampaignIncomplete, PlanPlugin, batch_size,
                      run_batch, run_campaign)
from .spec import (BREACH_POLICIES, DEFAULT_LINK_RATE_HZ, DEFAULT_WIND_GUST_MPS, DEFAULT_WIND_MEAN_MPS,
                   DETECTION_S, VOLATILE_KEYS, CampaignError, CampaignSpec, Disturbances, draw_run,
                   flown_profile, obstacle_clearance, plan_digest, run_record, run_seeds)
from .stats import (CONFIDENCE, QUANTILES, WORST_RUNS, aggregate, clopper_pearson, comparable,
                    describe_first_failure, write_figures)
from .store import AGGREGATE_FILE, FORMAT, RUNS_FILE, SPEC_FILE, load_source, prepare, read_runs

__all__ = [
    "AGGREGATE_FILE", "BREACH_POLICIES", "CONFIDENCE", "DEFAULT_LINK_RATE_HZ", "DEFAULT_WIND_GUST_MPS",
    "DEFAULT_WIND_MEAN_MPS", "DETECTION_S",
    "FORMAT", "QUANTILES", "RUNS_FILE", "SPEC_FILE", "TASKS_PER_WORKER", "TASK_TARGET_S", "VOLATILE_KEYS",
    "WORST_RUNS", "CampaignError", "CampaignIncomplete", "CampaignSpec", "Disturbances", "PlanPlugin",
    "aggregate", "batch_size", "clopper_pearson", "comparable", "describe_first_failure", "draw_run", "flown_profile", "load_source",
    "obstacle_clearance", "plan_digest", "prepare", "read_runs", "run_batch", "run_campaign", "run_record",
    "run_seeds", "write_figures",
]
