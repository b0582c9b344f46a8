"""The prediction as an upper confidence bound (dcdc.confidence, dcdc.predict):
the order statistic against scipy.stats.beta's Clopper-Pearson limits, the
bound against its point estimate, determinism, the banks split any way
(threads, Dask) against one bank, stopping once the answer is known, the
model margin, and what dcdc run prints and writes."""

import json
import math

import numpy as np
import pytest
from scipy import stats

import dcdc
from dcdc import confidence, predict
from dcdc.scenario import load_scenario

# A cheap bound for the tests: the 80% upper bound of the p80 needs 8 flights.
CHEAP = dict(quantile=0.8, confidence=0.8)


# ---------------------------------------------------------------- the statistics

@pytest.mark.parametrize("k, n, c", [(0, 1, 0.95), (0, 10, 0.95), (3, 10, 0.95), (0, 299, 0.95),
                                     (5, 100, 0.99), (99, 100, 0.95), (40, 1000, 0.9), (7, 20, 0.5)])
def test_clopper_pearson_upper_limit_is_the_beta_quantile(k, n, c):
    assert confidence.clopper_pearson_upper(k, n, c) == pytest.approx(stats.beta.ppf(c, k + 1, n - k),
                                                                      rel=1e-10, abs=1e-13)


def test_clopper_pearson_of_all_successes_is_one():
    assert confidence.clopper_pearson_upper(10, 10, 0.95) == 1.0


@pytest.mark.parametrize("n, q, c", [(299, 0.99, 0.95), (300, 0.99, 0.95), (1000, 0.99, 0.95),
                                     (59, 0.95, 0.95), (200, 0.95, 0.95), (12, 0.8, 0.8), (5000, 0.999, 0.9)])
def test_the_rank_is_the_smallest_whose_exceedance_limit_is_under_1_minus_q(n, q, c):
    """The order statistic X_(r) bounds the q-quantile at confidence c exactly
    when the Clopper-Pearson upper limit (scipy.stats.beta) of P(X > X_(r)),
    from the n - r draws above it, is at most 1 - q; r is the smallest such."""
    r = confidence.bound_rank(n, q, c)
    assert r is not None

    def limit(m):  # the CP upper limit from m exceedances of n
        return 1.0 if m == n else stats.beta.ppf(c, m + 1, n - m)

    assert limit(n - r) <= 1 - q + 1e-12
    if r > 1:
        assert limit(n - r + 1) > 1 - q
    assert confidence.binomial_cdf(r - 1, n, q) >= c > confidence.binomial_cdf(r - 2, n, q)
    assert confidence.binomial_cdf(r - 1, n, q) == pytest.approx(stats.binom.cdf(r - 1, n, q), rel=1e-9)


def test_too_few_draws_for_the_quantile_are_refused_naming_how_many_it_needs():
    assert confidence.min_draws(0.99, 0.95) == 299 and confidence.min_draws(0.95, 0.95) == 59
    assert confidence.bound_rank(298, 0.99, 0.95) is None
    assert confidence.bound_rank(299, 0.99, 0.95) == 299   # the largest of 299
    with pytest.raises(ValueError, match="298 draws are too few .* p99: it needs at least 299"):
        confidence.quantile_upper_bound(np.arange(298.0), 0.99, 0.95)
    with pytest.raises(ValueError, match="--draws 100: too few .* at least 299"):
        predict.predict_bound(None, None, predict.BoundOptions(draws=100))


def test_the_bound_covers_the_quantile_as_often_as_it_says():
    """Monte Carlo: 4,000 sets of 59 exponential draws; the 95% bound of
    the p95 is above the true p95 in at least 95% of them (less a 3-sigma
    allowance for the finite count), and not far more (it is the tight one)."""
    rng = np.random.default_rng(7)
    true = -math.log(0.05)
    hits = [confidence.quantile_upper_bound(rng.exponential(size=59), 0.95, 0.95)["bound"] >= true
            for _ in range(4000)]
    coverage = confidence.binomial_cdf(58, 59, 0.95)
    sigma = math.sqrt(coverage * (1 - coverage) / 4000)
    assert coverage - 3 * sigma <= np.mean(hits) <= coverage + 3 * sigma


# ---------------------------------------------------------------- the flights

@pytest.fixture(scope="module")
def short_px4(tmp_path_factory):
    """The first 6 s of the paper plan on the px4 profile (its estimator error on)."""
    from importlib import resources

    text = (resources.files("dcdc.scenarios") / "paper.toml").read_text()
    text = text.replace("tf = 60.0", "tf = 6.0", 1).replace("[team]", '[vehicle]\nprofile = "px4"\n\n[team]', 1)
    path = tmp_path_factory.mktemp("bound") / "short-px4.toml"
    path.write_text(text)
    scenario = load_scenario(path)
    return dcdc.Plan(scenario, scenario.deformation().reference_parameters())


@pytest.fixture(scope="module")
def cheap_bound(short_px4):
    return predict.predict_bound(short_px4, options=predict.BoundOptions(draws=10, **CHEAP),
                                 pool=predict.LocalPool(1))


def test_the_bound_is_the_order_statistic_times_the_margin_and_not_below_the_point(short_px4, cheap_bound):
    b = cheap_bound
    assert b["draws"] == b["draws_planned"] == 10 and b["complete"] and not b["deterministic"]
    assert b["random"] and "estimator error" in b["random"][0]
    rank = confidence.bound_rank(10, **CHEAP)
    assert b["rank"] == rank
    assert b["simulated_bound_m"] == max(sorted(b["draw_max_m"])[rank - 1], b["point_m"])
    assert b["predicted_m"] == pytest.approx(b["simulated_bound_m"] * (1 + b["margin"]))
    assert b["predicted_m"] >= b["simulated_bound_m"] >= b["point_m"]
    # draw 0 is the point estimate: the profile's own seeds, as dcdc.predict flew it before
    assert b["draw_max_m"][0] == b["point_m"] == predict.predict_flight(short_px4)["max_tracking_error_m"]
    assert len(set(b["draw_max_m"])) == 10   # every flight drew its own estimator error


def test_the_bound_is_the_same_for_the_same_seed_and_moves_with_est_seed(short_px4, cheap_bound):
    again = predict.predict_bound(short_px4, options=predict.BoundOptions(draws=10, **CHEAP),
                                  pool=predict.LocalPool(1))
    assert again["draw_max_m"] == cheap_bound["draw_max_m"]
    other = predict.predict_bound(short_px4, dcdc.profiles.profile("px4", {"EST_SEED": 5}),
                                  predict.BoundOptions(draws=10, **CHEAP), predict.LocalPool(1))
    assert other["draw_max_m"] != cheap_bound["draw_max_m"]


def test_a_few_agents_fly_as_they_do_in_the_whole_team(short_px4):
    """fly_draws(agents=...): the agents a real flight flies (here 4 of the
    16, out of order), each on its estimator stream of the whole team's
    flight: every draw's per-agent maxima are the whole team's for them."""
    draws = [0, 3, 7]
    team = predict.fly_draws(short_px4, short_px4.scenario.profile(), draws)
    few = predict.fly_draws(short_px4, short_px4.scenario.profile(), draws, agents=[3, 0, 1, 2])
    np.testing.assert_array_equal(few["agent_max_m"], team["agent_max_m"][:, [3, 0, 1, 2]])
    assert few["vehicle_steps"] * 4 == team["vehicle_steps"]


def test_a_screen_flies_the_agents_of_the_highest_peak_speed_acceleration_and_jerk(short_px4):
    """demanding_agents: the per_measure agents of each measure's highest
    peak (the whole team when that is all of them); a bound on them is the
    whole team's for those agents (predict_flight's agents, and the bound's
    flights, carry them through)."""
    plan = short_px4
    assert predict.demanding_agents(plan, 6).tolist() == list(range(16))
    chosen = predict.demanding_agents(plan, 2)
    assert 2 <= chosen.size <= 6 and np.all(np.diff(chosen) > 0)
    watch = predict.watched(plan)
    t = np.linspace(watch.begin_s, watch.end_s, 200)
    from dcdc.mission.timeline import legs_derivative
    speed = np.linalg.norm(legs_derivative(plan, list(watch.legs), t, 1), axis=2).max(axis=0)
    accel = np.linalg.norm(legs_derivative(plan, list(watch.legs), t, 2), axis=2).max(axis=0)
    assert int(np.argmax(speed)) in chosen and int(np.argmax(accel)) in chosen
    point = predict.predict_flight(plan, agents=chosen)
    whole = predict.predict_flight(plan)
    assert point["agents_flown"] == chosen.size and point["agents"] == 16
    ids = np.array(plan.agent_ids)[chosen]
    assert point["agent_max_tracking_error_m"] == {int(i): whole["agent_max_tracking_error_m"][int(i)] for i in ids}
    bound = predict.predict_bound(plan, options=predict.BoundOptions(draws=10, **CHEAP), pool=predict.LocalPool(1),
                                  agents=chosen.tolist())
    team = predict.fly_draws(plan, plan.scenario.profile(), list(range(10)))
    assert bound["draw_max_m"] == team["agent_max_m"][:, chosen].max(axis=1).tolist()


def test_the_prediction_counts_what_the_monitor_watches_lead_in_and_plan_start_included(short_px4):
    """The bridge's monitor holds every tick from the end of the take-off to
    the landing to delta, so the prediction counts the lead-in, the plan
    from its first tick and the lead-out, each phase's largest beside the
    whole: leaving out the plan's first 5 s (the flight summary's plan
    figure) hid a transient on the px4 profile that real PX4s were stopped
    for. Each phase is a stretch of the same flight."""
    vehicle = short_px4.scenario.profile()
    whole = predict.fly_draws(short_px4, vehicle, [0, 1])
    late = predict.fly_draws(short_px4, vehicle, [0, 1], skip_s=2.0)
    assert list(whole["phase_max_m"]) == ["lead-in", "plan", "lead-out"]
    np.testing.assert_array_equal(whole["max_m"], np.max(list(whole["phase_max_m"].values()), axis=0))
    # The same flight: the phases other than the plan are the same bits; the plan's is
    # larger counted from its start, here by more than the estimator's spread.
    for phase in ("lead-in", "lead-out"):
        np.testing.assert_array_equal(whole["phase_max_m"][phase], late["phase_max_m"][phase])
    assert (whole["phase_max_m"]["plan"] > late["phase_max_m"]["plan"]).all()
    assert whole["counted"] > late["counted"]
    # Where the largest is: its phase and its time on the plan's clock (the lead-in ends at t0).
    for k in range(2):
        phase, t = whole["phase"][k], whole["time_s"][k]
        a, b = next((a, b) for name, a, b in predict.watched(short_px4).phases if name == phase)
        assert a - 1e-9 <= t <= b + 1e-9 and whole["phase_max_m"][phase][k] == whole["max_m"][k]
    point = predict.predict_flight(short_px4)
    assert point["max_tracking_error_m"] == whole["max_m"][0]
    assert point["phase_max_tracking_error_m"] == {k: v[0] for k, v in whole["phase_max_m"].items()}


def test_a_screening_bound_is_the_p90_at_90_percent_or_the_options_own_if_lower():
    """dcdc run's retiming search screens with 22 flights (the 90% bound of
    the p90) and the mission's full bound decides; cheaper options stay."""
    full = predict.BoundOptions()
    screen = full.screen()
    assert (screen.quantile, screen.confidence, screen.count()) == (0.9, 0.9, 22)
    cheap = predict.BoundOptions(draws=12, workers=2, **CHEAP).screen()
    assert (cheap.quantile, cheap.confidence, cheap.draws, cheap.workers) == (0.8, 0.8, None, 2)
    assert cheap.count() == confidence.min_draws(0.8, 0.8) and not cheap.problem()


def test_a_mission_is_watched_from_the_end_of_its_take_off_to_its_landing(short_px4):
    """With a mission, the prediction flies its transits too, from rest at
    the top of the take-off, on the mission's clock: the bound the run
    decides on (dcdc run's mission stage)."""
    from dcdc.mission import build_mission

    homes = short_px4.positions([short_px4.t0])[0] * np.array([1.0, 1.0, 0.0])
    mission = build_mission(short_px4, homes, certify=False)
    w = predict.watched(short_px4, mission)
    spans = {name: (a, b) for name, a, b in mission.phases}
    assert (w.begin_s, w.end_s) == (spans["takeoff"][1], spans["landing"][0])
    assert [name for name, _, _ in w.phases] == ["transit-in", "lead-in", "plan", "lead-out", "transit-out"]
    flown = predict.fly_draws(short_px4, short_px4.scenario.profile(), [0], watch=w)
    assert list(flown["phase_max_m"]) == ["transit-in", "lead-in", "plan", "lead-out", "transit-out"]
    assert all(0.0 < v[0] < 5.0 for v in flown["phase_max_m"].values())
    assert flown["counted"] == int(np.floor((w.end_s - w.begin_s) * 50.0 + 1e-9)) + 1
    bound = predict.predict_bound(short_px4, options=predict.BoundOptions(draws=10, **CHEAP),
                                  pool=predict.LocalPool(1), watch=w)
    assert bound["watched"] == w.what and bound["point_m"] == flown["max_m"][0]
    assert set(bound["phase_predicted_m"]) == set(flown["phase_max_m"])
    # A phase's bound is the same order statistic of its own maxima: at most the whole's.
    assert 0.0 < max(bound["phase_predicted_m"].values()) <= bound["predicted_m"]


def test_parallel_banks_equal_one_serial_bank(short_px4, cheap_bound):
    """Threads and banks of 3 draws give every flight the same maximum as one thread."""
    parallel = predict.predict_bound(short_px4, options=predict.BoundOptions(draws=10, draws_per_bank=3, **CHEAP),
                                     pool=predict.LocalPool(2))
    assert parallel["draw_max_m"] == cheap_bound["draw_max_m"]
    assert parallel["predicted_m"] == cheap_bound["predicted_m"]


def test_dask_banks_equal_local_ones(short_px4, cheap_bound):
    """Through a scheduler's address, as `dcdc run --scheduler` opens it
    (dcdc.campaign's cluster client; an in-process cluster here): each task
    rebuilds the plan from its TOML and flies the same flights."""
    from types import SimpleNamespace

    from dask.distributed import LocalCluster

    from dcdc.run import RunOptions
    from dcdc.run.stages import _draws_pool

    with LocalCluster(n_workers=1, threads_per_worker=2, processes=False, dashboard_address=":0") as local:
        ctx = SimpleNamespace(options=RunOptions(scheduler=local.scheduler_address))
        with _draws_pool(ctx) as pool:
            assert isinstance(pool, predict.DaskPool) and local.scheduler_address in pool.label
            on_dask = predict.predict_bound(short_px4, options=predict.BoundOptions(draws=10, draws_per_bank=4,
                                                                                    **CHEAP), pool=pool)
    assert on_dask["draw_max_m"] == cheap_bound["draw_max_m"]


def test_asked_only_whether_it_is_within_the_flights_stop_once_it_is_above(short_px4, cheap_bound):
    low = 0.5 * cheap_bound["point_m"]   # the point alone is above: no draw is flown
    above = predict.predict_bound(short_px4, options=predict.BoundOptions(draws=10, **CHEAP),
                                  pool=predict.LocalPool(1), within_m=low * (1 + cheap_bound["margin"]))
    assert not above["complete"] and above["draws"] == 1 and above["predicted_m"] > low
    # between the point and the bound: some flights, then a stop, a lower bound above delta
    middle = 0.5 * (cheap_bound["point_m"] + sorted(cheap_bound["draw_max_m"])[cheap_bound["rank"] - 1])
    delta = middle * (1 + cheap_bound["margin"])
    partial = predict.predict_bound(short_px4, options=predict.BoundOptions(draws=10, draws_per_bank=1, **CHEAP),
                                    pool=predict.LocalPool(1), within_m=delta)
    assert not partial["complete"] and delta < partial["predicted_m"] <= cheap_bound["predicted_m"]
    # above the bound: every flight, the same answer as without the question
    full = predict.predict_bound(short_px4, options=predict.BoundOptions(draws=10, **CHEAP),
                                 pool=predict.LocalPool(1), within_m=2 * cheap_bound["predicted_m"])
    assert full["complete"] and full["draw_max_m"] == cheap_bound["draw_max_m"]


def test_a_profile_with_nothing_random_flies_once(short_px4):
    scenario = short_px4.scenario
    for name in ("paper", "ardupilot"):
        b = predict.predict_bound(short_px4, dcdc.profiles.profile(name), predict.BoundOptions())
        assert b["deterministic"] and b["draws"] == 1 and b["random"] == []
        assert b["simulated_bound_m"] == b["point_m"]
        assert "nothing random" in predict.bound_words(b)
        if name == "paper":
            assert b["predicted_m"] == b["point_m"]
            assert b["margin"] is None and "no" in b["margin_source"]
            assert "not measured" in predict.bound_words(b)
        else:  # the one flight, times 1 + the margin its real flights measured
            assert b["margin"] == 0.15 and "tests/data/flights" in b["margin_source"]
            assert b["predicted_m"] == pytest.approx(b["point_m"] * 1.15, rel=1e-12)
    assert scenario.profile().name == "px4"


# ---------------------------------------------------------------- the margin

def test_the_margin_is_stored_with_the_profile_and_a_scenario_may_set_it(write_scenario):
    px4 = dcdc.profiles.profile("px4")
    assert px4.model_margin is not None and px4.model_margin >= 0
    assert "bench/margin_bench.py" in px4.margin_source
    assert dcdc.profiles.profile("ardupilot").model_margin == 0.15
    assert dcdc.profiles.profile("paper").model_margin is None
    path = write_scenario(("[team]", '[vehicle]\nprofile = "px4"\nmodel_margin = 0.3\n\n[team]'))
    vehicle = load_scenario(path).profile()
    assert vehicle.model_margin == 0.3 and "model_margin" in vehicle.margin_source
    bad = write_scenario(("[team]", '[vehicle]\nprofile = "px4"\nmodel_margin = -0.1\n\n[team]'), name="bad.toml")
    with pytest.raises(dcdc.ScenarioError, match="model_margin"):
        load_scenario(bad)


# ---------------------------------------------------------------- dcdc run

def test_run_refuses_too_few_draws_as_bad_input(run_dcdc, tmp_path):
    result = run_dcdc("run", "paper", "-o", str(tmp_path / "out"), "--draws", "10", "--json", check_rc=2)
    error = json.loads(result.stdout)
    assert error["kind"] == "bad_input" and "--draws 10: too few" in error["error"]
    assert "at least 299" in error["error"] and "Traceback" not in result.stderr
    assert not (tmp_path / "out").exists()
    result = run_dcdc("run", "paper", "-o", str(tmp_path / "out"), "--quantile", "1.5", check_rc=2)
    assert "--quantile 1.5: must be in (0, 1)" in result.stderr


def test_the_summary_and_the_report_show_the_bound_beside_the_point(cheap_bound, short_px4):
    from dcdc.report.sections import tracking_section
    from dcdc.run.summary import _bound_terms, _predicted

    summary = {"delta_predicted_m": cheap_bound["predicted_m"], "predicted_complete": True,
               "predicted_point_m": cheap_bound["point_m"], "prediction_draws": 10,
               "prediction_quantile": 0.8, "prediction_confidence": 0.8,
               "prediction_margin": cheap_bound["margin"]}
    assert _predicted(summary, format) == f"{cheap_bound['predicted_m']:.3f} m"
    terms = _bound_terms(summary, format)
    assert "80% upper bound of the p80 over 10 flights" in terms
    assert f"point estimate {cheap_bound['point_m']:.3f} m" in terms and "model margin" in terms
    stopped = _bound_terms(dict(summary, predicted_complete=False, prediction_draws=3,
                                prediction_draws_planned=10), format)
    assert "stopped above delta after 3 of 10 flights" in stopped
    assert _predicted(dict(summary, predicted_complete=False), format).startswith(">= ")
    once = _bound_terms(dict(summary, prediction_draws=1, prediction_draws_planned=1, prediction_margin=None), format)
    assert "one flight (nothing random on this profile), no model margin (not measured)" in once
    html = tracking_section(1.0, {"prediction": cheap_bound["point"], "bound": predict.summary_record(cheap_bound),
                                  "suggested_factor": 1.0, "applied_factor": 1.0}, None, None, short_px4)
    assert "the bound, predicted_m" in html and "over 10 simulated flights" in html
    assert "estimator error" in html and "wind and gusts" in html and "point estimate" in html
