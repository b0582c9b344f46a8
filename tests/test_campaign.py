"""Robustness campaigns (dcdc.campaign, `dcdc campaign`) on a real
dask.distributed LocalCluster of two worker processes: a small campaign
completes; the same seeds give the same aggregates; a worker killed in the
middle has its runs retried and the campaign completes with the same
records; --resume after an interruption (and a torn last line) computes
only what was missing; `dcdc campaign` on its own LocalCluster writes a
report whose campaign section opens in headless Chromium. Small team (the
paper's 16 agents), an 8 s plan, a dozen runs."""

import json
import os
import re
import signal
import time

import numpy as np
import pytest
from conftest import make_short_plan

from dcdc import campaign as c

SPEC = c.CampaignSpec(
    disturbances=c.Disturbances(wind_mean_mps=3.0, wind_gust_mps=1.5, noise_position_std_m=0.02,
                                rotor_failure_probability=0.05, loss_probability=0.1),
    seed=7, settle_s=1.0)
RUNS = 12


@pytest.fixture(scope="module")
def plan_path(tmp_path_factory):
    return make_short_plan(tmp_path_factory.mktemp("campaign-plan"))


@pytest.fixture(scope="module")
def cluster():
    from dask.distributed import Client, LocalCluster

    local = LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0")
    client = Client(local)
    yield local, client
    client.close()
    local.close()


@pytest.fixture(scope="module")
def reference(plan_path, cluster, tmp_path_factory):
    """A clean campaign through the cluster's address (as --scheduler)."""
    local, _ = cluster
    out = tmp_path_factory.mktemp("campaign") / "a"
    result = c.run_campaign(str(plan_path), out, RUNS, SPEC, scheduler=local.scheduler_address, batch=2)
    return out, result


def records(out):
    return c.read_runs(out / c.RUNS_FILE)


def stable(record):
    return {k: v for k, v in record.items() if k not in c.VOLATILE_KEYS}


def test_clopper_pearson_is_exact():
    from scipy.stats import binom

    lo, hi = c.clopper_pearson(3, 20)
    assert (round(lo, 4), round(hi, 4)) == (0.0321, 0.3789)  # the textbook interval
    # Its definition: each end puts 2.5% of the binomial's mass beyond k.
    assert binom.sf(2, 20, lo) == pytest.approx(0.025, rel=1e-9)
    assert binom.cdf(3, 20, hi) == pytest.approx(0.025, rel=1e-9)
    assert c.clopper_pearson(0, 10) == (0.0, pytest.approx(1 - 0.025 ** (1 / 10)))
    assert c.clopper_pearson(10, 10) == (pytest.approx(0.025 ** (1 / 10)), 1.0)
    assert c.clopper_pearson(0, 0) == (0.0, 1.0)
    with pytest.raises(ValueError, match="k = 5, n = 3"):
        c.clopper_pearson(5, 3)


def fake_record(run, error, distance, clearance=None, agents=(0.1, 0.2)):
    return {"run": run, "seed": 1000 + run, "drawn": {"rotor_failures": [], "wind_heading_deg": 0.0},
            "max_tracking_error_m": error, "max_tracking_error_agent": 1, "max_tracking_error_time_s": 1.0,
            "agent_max_tracking_error_m": list(agents), "min_distance_m": distance,
            "min_distance_pair": [1, 2], "min_distance_time_s": 2.0, "min_obstacle_clearance_m": clearance,
            "delta_exceeded": error is None or error > 0.5, "separation_broken": distance <= 0.6,
            "first_failure": None, "saturated": False, "setpoint_updates": 10, "setpoint_updates_lost": 1}


def test_aggregates_of_records():
    rows = [fake_record(0, 0.2, 3.0), fake_record(1, 0.9, 0.5, agents=(0.9, 0.1)),
            fake_record(2, None, 2.0, agents=(None, 0.3)), fake_record(3, 0.4, 4.0)]
    a = c.aggregate(reversed(rows), delta_m=0.5, epsilon_m=0.3)
    assert a["runs"] == 4
    assert (a["delta_exceeded_runs"], a["p_delta_exceeded"]) == (2, 0.5)
    assert a["p_delta_exceeded_ci"] == list(c.clopper_pearson(2, 4))
    assert (a["separation_broken_runs"], a["p_separation_broken"]) == (1, 0.25)
    assert a["max_tracking_error_m"]["quantiles"]["1"] is None  # a diverged run: non-finite
    assert a["max_tracking_error_m"]["quantiles"]["0"] == 0.2
    assert a["min_distance_m"]["quantiles"]["0.5"] == pytest.approx(2.5)
    assert [r["run"] for r in a["worst_runs"]["max_tracking_error"]] == [2, 1, 3, 0]
    assert [r["run"] for r in a["worst_runs"]["min_distance"]] == [1, 2, 0, 3]
    assert a["delta_exceeded_by_agent"] == [2, 0]
    assert a["setpoint_updates_lost_fraction"] == 0.1
    assert a["min_obstacle_clearance_m"] is None and "p_obstacle_hit" not in a
    # The obstacle hook: where runs report a clearance, it is reduced too.
    with_obstacles = [fake_record(0, 0.2, 3.0, clearance=1.0), fake_record(1, 0.2, 3.0, clearance=-0.1)]
    b = c.aggregate(with_obstacles, delta_m=0.5, epsilon_m=0.3)
    assert (b["obstacle_hit_runs"], b["p_obstacle_hit"]) == (1, 0.5)
    assert b["min_obstacle_clearance_m"]["quantiles"]["0"] == -0.1


def test_a_small_campaign_completes(reference):
    out, result = reference
    assert result["complete"] and result["runs"] == RUNS and result["runs_requested"] == RUNS
    rows = records(out)
    assert sorted(rows) == list(range(RUNS))
    assert len((out / c.RUNS_FILE).read_text().splitlines()) == RUNS
    assert len({r["seed"] for r in rows.values()}) == RUNS
    on_disk = json.loads((out / c.AGGREGATE_FILE).read_text())
    assert c.comparable(on_disk) == json.loads(json.dumps(c.comparable(result)))
    for name in ("delta_exceeded", "separation_broken"):
        k = sum(r[name] for r in rows.values())
        assert result[f"{name}_runs"] == k and result[f"p_{name}"] == k / RUNS
        lo, hi = result[f"p_{name}_ci"]
        assert lo <= k / RUNS <= hi and hi - lo > 0.1  # 12 runs cannot pin it down
    # The disturbances were drawn: failed rotors, lost setpoints near 10%, winds from all sides.
    assert result["rotor_failures_injected"] == sum(len(r["drawn"]["rotor_failures"]) for r in rows.values()) > 0
    n = sum(r["setpoint_updates"] for r in rows.values())
    assert abs(result["setpoint_updates_lost_fraction"] - 0.1) < 5 * np.sqrt(0.1 * 0.9 / n)
    assert np.ptp([r["drawn"]["wind_heading_deg"] for r in rows.values()]) > 90
    errors = [r["max_tracking_error_m"] for r in rows.values()]
    assert None not in errors  # a failed rotor makes metres of error, not a divergence
    assert result["max_tracking_error_m"]["quantiles"]["0.5"] == pytest.approx(np.median(errors))
    assert result["max_tracking_error_m"]["quantiles"]["1"] == max(errors)
    worst = result["worst_runs"]["max_tracking_error"][0]
    assert worst["seed"] == rows[worst["run"]]["seed"]
    for name in result["histograms"]:
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert json.loads((out / c.SPEC_FILE).read_text())["spec"]["disturbances"]["link_rate_hz"] == 50.0


def test_the_same_seeds_give_the_same_aggregates(plan_path, cluster, reference, tmp_path):
    out, result = reference
    _, client = cluster
    again = c.run_campaign(str(plan_path), tmp_path / "b", RUNS, SPEC, client=client, batch=3)
    assert c.comparable(again) == c.comparable(result)
    first = records(out)
    assert {k: stable(r) for k, r in records(tmp_path / "b").items()} == {k: stable(r) for k, r in first.items()}
    # Run k alone (what --only k flies) is the campaign's run k.
    plan, resolved, *_ = c.prepare(str(plan_path), out, SPEC, write=False)
    alone, _ = c.run_record(plan, resolved, 5)
    assert stable(json.loads(json.dumps(alone))) == stable(first[5])
    # Another seed, other flights.
    other = c.run_campaign(str(plan_path), tmp_path / "c", 4, c.CampaignSpec(SPEC.disturbances, seed=8,
                                                                             settle_s=1.0), client=client)
    assert other["runs"] == 4
    for k, r in records(tmp_path / "c").items():
        assert r["seed"] != first[k]["seed"]
        assert r["max_tracking_error_m"] != first[k]["max_tracking_error_m"]


def test_a_killed_worker_has_its_runs_retried(plan_path, cluster, reference, tmp_path):
    _, client = cluster
    pids_before = set(client.run(os.getpid).values())
    killed = {}

    def kill_one(done, total, batch):
        if killed:
            return
        busy = {w: keys for w, keys in client.processing().items() if keys}
        worker = sorted(busy)[0]
        killed["pid"] = client.run(os.getpid, workers=[worker])[worker]
        killed["runs"] = [int(m.group(1)) for k in busy[worker]
                          if (m := re.search(r"-runs-(\d+)-\d+$", str(k)))]
        os.kill(killed["pid"], signal.SIGKILL)

    result = c.run_campaign(str(plan_path), tmp_path / "k", RUNS, SPEC, client=client, batch=1,
                            progress=kill_one)
    assert killed["runs"], "no run was in flight on the killed worker"
    assert result["complete"] and result["runs"] == RUNS
    rows = records(tmp_path / "k")
    for k in killed["runs"]:
        assert rows[k]["worker_pid"] != killed["pid"]  # flown again elsewhere
    assert {k: stable(r) for k, r in rows.items()} == {k: stable(r) for k, r in records(reference[0]).items()}
    assert c.comparable(result) == c.comparable(reference[1])
    deadline = time.monotonic() + 30  # the nanny restarts the worker
    while len(client.scheduler_info()["workers"]) < 2 and time.monotonic() < deadline:
        time.sleep(0.2)
    assert killed["pid"] in pids_before and killed["pid"] not in set(client.run(os.getpid).values())


def test_resume_after_an_interruption_recomputes_nothing(plan_path, cluster, reference, tmp_path):
    _, client = cluster
    out = tmp_path / "r"
    batches = []

    def stop_after_two(done, total, batch):
        batches.append([r["run"] for r in batch])
        if len(batches) == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        c.run_campaign(str(plan_path), out, RUNS, SPEC, client=client, batch=2, progress=stop_after_two)
    written = (out / c.RUNS_FILE).read_bytes()
    first = sorted(r for b in batches for r in b)
    assert sorted(records(out)) == first and len(first) == 4
    assert json.loads((out / c.AGGREGATE_FILE).read_text())["complete"] is False
    with pytest.raises(c.CampaignError, match="--resume"):
        c.run_campaign(str(plan_path), out, RUNS, SPEC, client=client)
    changed = c.CampaignSpec(c.Disturbances(wind_mean_mps=5.0), seed=7, settle_s=1.0)
    with pytest.raises(c.CampaignError, match="wind_mean_mps 3.0 there, 5.0 now"):
        c.run_campaign(str(plan_path), out, RUNS, changed, client=client, resume=True)
    assert (out / c.RUNS_FILE).read_bytes() == written
    with open(out / c.RUNS_FILE, "ab") as f:  # a crash in the middle of a write
        f.write(b'{"run": 11, "seed": 12')

    computed = []
    result = c.run_campaign(str(plan_path), out, RUNS, SPEC, client=client, batch=2, resume=True,
                            progress=lambda done, total, batch: computed.extend(r["run"] for r in batch))
    assert sorted(computed) == sorted(set(range(RUNS)) - set(first))
    assert result["timing"]["reused"] == 4 and result["timing"]["computed"] == RUNS - 4
    assert (out / c.RUNS_FILE).read_bytes().startswith(written)  # the finished runs untouched
    assert {k: stable(r) for k, r in records(out).items()} == {k: stable(r) for k, r in records(reference[0]).items()}
    assert c.comparable(result) == c.comparable(reference[1])
    # Nothing left to do: a second resume flies nothing (and starts no cluster).
    assert c.run_campaign(str(plan_path), out, RUNS, SPEC, resume=True)["timing"]["computed"] == 0


def test_bad_input_is_named(plan_path, tmp_path, capsys, monkeypatch):
    from dcdc.campaign import cluster
    from dcdc.cli import main

    def run(*args):
        try:
            code = main(["campaign", *args])
        except SystemExit as stop:  # argparse's own errors
            code = stop.code
        return code, capsys.readouterr().err

    plan = str(plan_path)
    for args, needle in ((["--runs", "3", "--wind", "3"], "--wind"), (["--runs", "3", "--loss", "1.5"], "--loss 1.5"),
                         (["--runs", "3", "--rotor-failure", "2"], "--rotor-failure 2"),
                         (["--runs", "0"], "--runs 0"), (["--runs", "3", "--noise", "-1"], "--noise -1.0"),
                         (["--runs", "3", "--seed", "-2"], "--seed -2"), ([], "--runs N is required")):
        code, err = run(plan, "-o", str(tmp_path / "x"), *args)
        assert code == 2 and needle in err, (args, err)
    code, err = run(str(tmp_path / "missing.npz"), "--runs", "3", "-o", str(tmp_path / "y"))
    assert code == 2 and "missing.npz" in err
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "notes.txt").write_text("mine")
    code, err = run(plan, "--runs", "3", "-o", str(tmp_path / "full"))
    assert code == 2 and "not empty" in err
    monkeypatch.setattr(cluster, "CONNECT_TIMEOUT_S", 1.0)
    code, err = run(plan, "--runs", "3", "-o", str(tmp_path / "z"), "--scheduler", "tcp://127.0.0.1:9")
    assert code == 2 and "--scheduler tcp://127.0.0.1:9: cannot connect" in err
    for name in "xyz":  # nothing written
        assert not (tmp_path / name).exists(), name


def test_cli_campaign_on_its_own_local_cluster(plan_path, tmp_path, run_dcdc):
    out = tmp_path / "cli"
    common = [str(plan_path), "-o", str(out), "--seed", "3", "--noise", "0.02", "--settle", "1"]
    r = run_dcdc("campaign", *common, "--runs", "4", "--workers", "1", "--json", timeout=180)
    assert r.returncode == 0, r.stderr
    result = json.loads(r.stdout)
    assert result["runs"] == 4 and result["complete"]
    assert result["timing"]["scheduler"] == "LocalCluster of 1 worker process"
    assert "4/4 runs" in r.stderr  # the progress bar
    page = (out / "report.html").read_text()
    assert 'id="campaign"' in page and "Robustness campaign" in page
    assert page.count("data:image/png;base64") >= 3
    from test_report import chromium_path, load_in_browser

    if chromium_path():  # the page, campaign data embedded, opens and its script runs cleanly
        seen = load_in_browser(chromium_path(), out / "report.html", tmp_path / "browser")
        assert seen["status"] == "ok" and seen["console"] == [], seen
    worst = result["worst_runs"]["max_tracking_error"][0]["run"]
    r = run_dcdc("campaign", *common, "--only", str(worst), "--json")
    assert r.returncode == 0, r.stderr
    alone = json.loads(r.stdout)
    assert alone["matches_campaign_record"] is True and alone["run"] == worst
    assert (out / f"run-{worst}.npz").exists()


def test_a_run_measures_the_obstacle_clearance_of_a_scenario_with_obstacles():
    # gap.toml's wall, on the plan fitted around it: each run records positions
    # and reports the smallest clearance of a vehicle's box to the wall.
    from pathlib import Path

    import dcdc

    scenario = dcdc.load_scenario(Path(__file__).resolve().parent.parent / "examples" / "gap.toml")
    plan = dcdc.fit_plan(scenario)
    resolved = c.CampaignSpec(c.Disturbances(wind_mean_mps=1.0, wind_gust_mps=0.5), seed=2,
                              settle_s=1.0).resolved(plan)
    record, result = c.run_record(plan, resolved, 0)
    clearance = record["min_obstacle_clearance_m"]
    assert clearance is not None and clearance == result.summary["min_obstacle_clearance_m"]
    # In this light wind every vehicle keeps well within delta of a plan certified clear.
    assert clearance > 0
    assert c.obstacle_clearance(plan, {"min_obstacle_clearance_m": None}) is None


def test_a_breach_flies_the_certified_stop_and_the_campaign_counts_it(plan_path):
    """--on-breach stop (the default, as dcdc-mavlink): the run is flown again
    with its own draws on the stop's clock from DETECTION_S after the first
    breach, so the team comes to rest on its paths; continue flies on."""
    from dataclasses import replace

    plan = c.load_source(str(plan_path))
    spec = c.CampaignSpec(disturbances=c.Disturbances(wind_mean_mps=3.0, wind_gust_mps=1.5), seed=3,
                          settle_s=1.0).resolved(plan)
    assert spec.on_breach == "stop" and spec.stop_duration_s > 0
    record, result = c.run_record(plan, spec, 0, record_rate_hz=20.0)
    con = record["contingency"]
    assert record["delta_exceeded"] and record["first_failure"]["kind"] == "delta"
    assert con["breach_time_s"] == record["first_failure"]["time_s"]
    assert con["stop_from_s"] == pytest.approx(con["breach_time_s"] + c.DETECTION_S)
    assert con["within_plan"] and con["separation_held"] == (not record["separation_broken"])
    t = np.asarray(result.t)
    rest = t >= con["at_rest_s"] + 1e-9
    assert rest.any() and np.max(np.abs(np.asarray(result.desired_velocity)[rest])) == 0.0
    flown_on, result_on = c.run_record(plan, replace(spec, on_breach="continue"), 0, record_rate_hz=20.0)
    assert flown_on["contingency"] is None and flown_on["first_failure"] == record["first_failure"]
    assert np.max(np.abs(np.asarray(result_on.desired_velocity)[rest])) > 0.1
    before = t < con["stop_from_s"] - 1e-9  # the same flight up to the stop
    assert np.array_equal(np.asarray(result.position)[before], np.asarray(result_on.position)[before])
    a = c.aggregate([record, {**flown_on, "run": 1}], delta_m=0.5, epsilon_m=0.3)
    assert (a["contingency_runs"], a["p_contingency"]) == (1, 0.5)
    assert a["separation_held_after_contingency_runs"] == int(con["separation_held"])
    assert a["contingency_too_late_runs"] == 0
    with pytest.raises(c.CampaignError, match="--on-breach 'land'"):
        replace(spec, on_breach="land").check()
