"""Show files out (dcdc.show, docs/shows.md): the Bézier tools, the fit, and
the round trips plan -> export -> read -> certify for .skyc, CSV and
Crazyswarm2, through the library and through ``dcdc export`` (the CLI's own
dispatcher)."""

import json
import math
import zipfile

import numpy as np
import pytest

from conftest import make_short_plan
from dcdc import cli
from dcdc.mission import build_mission, certify_mission
from dcdc.show import export_show, read_show
from dcdc.show.crazyswarm import PIECE_BYTES, read_crazyswarm
from dcdc.show.curves import (bezier_eval, bezier_to_power, elevate, hodograph, power_to_bezier,
                              restrict)
from dcdc.show.fit import fit_show
from dcdc.show.source import load_source

TOL = 0.05


@pytest.fixture(scope="module")
def plan_file(tmp_path_factory):
    return make_short_plan(tmp_path_factory.mktemp("show-plan"))


@pytest.fixture(scope="module")
def timeline(plan_file):
    return load_source(plan_file)[0]


@pytest.fixture(scope="module")
def mission_file(plan_file, tmp_path_factory):
    from dcdc.plan import load_plan

    mission = build_mission(load_plan(plan_file), "grid:3")
    path = tmp_path_factory.mktemp("show-mission") / "mission.npz"
    mission.save(path)
    return path


def dense_error(show, mission, step=0.01):
    t = np.arange(0.0, mission.duration_s, step)
    return float(np.abs(show.positions(t) - mission.positions(t)).max())


# ------------------------------------------------------------ Bézier tools

def test_restrict_elevate_and_power_basis_are_exact():
    rng = np.random.default_rng(1)
    c = rng.normal(size=(50, 4, 3))
    u0, u1 = np.sort(rng.uniform(size=(2, 50)), axis=0)
    part = restrict(c, u0, u1)
    v = rng.uniform(size=50)
    assert np.allclose(bezier_eval(part, v), bezier_eval(c, u0 + v * (u1 - u0)), atol=1e-12)
    assert np.allclose(bezier_eval(elevate(c, 7), v), bezier_eval(c, v), atol=1e-12)
    T = rng.uniform(0.5, 5.0, size=50)
    back = power_to_bezier(bezier_to_power(c, T), T)
    assert np.allclose(back, c, atol=1e-9)
    tau = v * T
    poly = bezier_to_power(c, T)
    horner = sum(poly[..., k] * tau[:, None] ** k for k in range(4))
    assert np.allclose(horner, bezier_eval(c, v), atol=1e-9)
    h = 1e-6
    fd = (bezier_eval(c, np.clip(v + h / T, 0, 1)) - bezier_eval(c, np.clip(v - h / T, 0, 1))) / (2 * h)
    assert np.allclose(bezier_eval(hodograph(c, T), v), fd, atol=1e-4)


# ------------------------------------------------------------ the fit

@pytest.mark.parametrize("degree", [3, 5])
def test_fit_stays_within_the_tolerance_and_keeps_the_legs_ends(timeline, degree):
    show, report = fit_show(timeline, degree=degree, tolerance_m=TOL)
    assert report.max_deviation_m <= TOL
    assert dense_error(show, timeline) <= TOL  # 10 ms grid, not the fit's own samples
    knots = show.drones[0].times
    assert np.all(np.diff(knots) >= 1e-3 - 1e-12) and np.diff(knots).max() <= 65.535
    assert np.allclose(knots * 1000, np.round(knots * 1000), atol=1e-6)  # on the ms grid
    tight, _ = fit_show(timeline, degree=degree, tolerance_m=0.005)
    assert tight.segments >= show.segments
    assert dense_error(tight, timeline) <= 0.005


def test_fit_rejects_bad_arguments(timeline):
    with pytest.raises(ValueError, match="tolerance"):
        fit_show(timeline, tolerance_m=-1)
    with pytest.raises(ValueError, match="degree"):
        fit_show(timeline, degree=4)


# ------------------------------------------------------------ .skyc round trip

def test_skyc_round_trip_of_a_plan(plan_file, timeline, tmp_path):
    out = tmp_path / "show.skyc"
    result = export_show(str(plan_file), "skyc", str(out), tolerance_m=TOL)
    assert result["written"] and result["ok"] and result["source_kind"] == "plan"
    with zipfile.ZipFile(out) as z:
        data = json.loads(z.read("show.json"))
    assert data["version"] == 1 and len(data["swarm"]["drones"]) == timeline.n
    traj = data["swarm"]["drones"][0]["settings"]["trajectory"]
    assert traj["version"] == 1 and traj["points"][0][2] == []
    assert all(len(p[2]) == 2 for p in traj["points"][1:])  # cubic segments
    show = read_show(out)
    assert dense_error(show, timeline) <= TOL
    cert = show_cert = result["certificate"]
    src = certify_mission(timeline)
    # The exported curves' bound is within the fitting tolerance of the timeline's.
    assert abs(cert["clearance_lower_bound_m"] - src["clearance_lower_bound_m"]) <= TOL
    # Certifying the file read back gives the export's bound (the curves as written).
    from dcdc.show import certify_show

    again = certify_show(show, 0.5, 0.3, fit_error_m=result["fit"]["max_deviation_m"])
    assert again["clearance_lower_bound_m"] == pytest.approx(show_cert["clearance_lower_bound_m"],
                                                             abs=1e-9)
    assert again["required_m"] == pytest.approx(2 * (0.8 + result["fit"]["max_deviation_m"]))


def test_crazyswarm_round_trip_of_a_whole_mission_keeps_its_clock(mission_file, tmp_path):
    mission, _ = load_source(mission_file)
    out = tmp_path / "cs2"
    assert export_show(str(mission_file), "crazyswarm2", str(out), tolerance_m=TOL)["ok"]
    show = read_crazyswarm(out)  # time 0 of every trajectory: the mission's 0
    assert dense_error(show, mission) <= TOL


def test_skyc_round_trip_of_a_whole_mission(mission_file, tmp_path):
    mission, kind = load_source(mission_file)
    assert kind == "mission"
    out = tmp_path / "mission.skyc"
    result = export_show(str(mission_file), "skyc", str(out), tolerance_m=TOL,
                         origin={"lat_deg": 47.5, "lon_deg": 19.05, "amsl_m": 120.0,
                                 "orientation_deg": 90.0})
    assert result["ok"]
    show = read_show(out)
    assert dense_error(show, mission) <= TOL
    d = show.drones[0]
    assert d.takeoff_s > 0  # the ground phase before take-off is not keyframes
    assert np.allclose(d.first_point, mission.home_positions[0], atol=1e-3)
    assert np.allclose(d.home, mission.home_positions[0], atol=1e-3)
    assert show.origin["lat_deg"] == 47.5 and show.origin["lon_deg"] == 19.05
    src = mission.certificate
    assert abs(result["certificate"]["clearance_lower_bound_m"] - src["clearance_lower_bound_m"]) <= TOL


# ------------------------------------------------------------ CSV and Crazyswarm2

@pytest.mark.parametrize("long", [False, True])
def test_csv_round_trip(plan_file, timeline, tmp_path, long):
    out = tmp_path / ("show.csv" if long else "csv")
    result = export_show(str(plan_file), "csv", str(out), rate_hz=10.0, long=long)
    assert result["ok"]
    show = read_show(out)
    assert show.interpolation == "linear" and show.n == timeline.n
    assert dense_error(show, timeline) <= result["fit"]["max_deviation_m"] + 1e-3
    rows = show.drones[0].times
    assert np.allclose(np.diff(rows)[:-1], 0.1)
    if not long:
        first = sorted(out.iterdir())[0].read_text().splitlines()
        assert first[0] == "t,x,y,z" and len(first) == len(rows) + 1


def test_crazyswarm_round_trip_and_memory(plan_file, timeline, tmp_path):
    out = tmp_path / "cs2"
    result = export_show(str(plan_file), "crazyswarm2", str(out), tolerance_m=TOL)
    assert result["ok"], result.get("memory")
    assert (out / "crazyflies.yaml").read_text().count("initial_position") == timeline.n
    show = read_crazyswarm(out)
    assert dense_error(show, timeline) <= TOL
    rows = np.loadtxt(out / "trajectories" / "agent-1.csv", delimiter=",", skiprows=1, ndmin=2)
    assert rows.shape[1] == 33 and np.all(rows[:, 25:] == 0.0)  # yaw 0
    # The Crazyflie evaluates in float32 (pptraj's Horner): still within the tolerance.
    t = np.linspace(0.0, rows[:, 0].sum(), 400)
    ends = np.cumsum(rows[:, 0])
    k = np.minimum(np.searchsorted(ends, t, side="right"), len(rows) - 1)
    tau = (t - np.r_[0.0, ends[:-1]][k]).astype(np.float32)
    c = rows[k, 1:25].astype(np.float32).reshape(-1, 3, 8)
    p = np.zeros((len(t), 3), dtype=np.float32)
    for j in range(7, -1, -1):
        p = p * tau[:, None] + c[:, :, j]
    assert np.abs(p - timeline.positions(t)[:, 0]).max() <= TOL
    # Too little memory: refused with the reason, nothing written.
    small = tmp_path / "small"
    refused = export_show(str(plan_file), "crazyswarm2", str(small), tolerance_m=TOL,
                          memory_bytes=2 * PIECE_BYTES)
    assert not refused["written"] and not small.exists()
    assert "holds 2" in refused["memory"]["reason"]


# ------------------------------------------------------------ dcdc export

def test_dcdc_export_command(plan_file, tmp_path, capsys):
    out = tmp_path / "p.skyc"
    assert cli.main(["export", str(plan_file), "--format", "skyc", "-o", str(out)]) == 0
    text = capsys.readouterr().out
    assert "maximum deviation from the timeline" in text and out.exists()
    assert cli.main(["export", str(plan_file), "--format", "skyc", "-o", str(out), "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["certificate"]["safe"] and data["fit"]["max_deviation_m"] <= TOL


def test_dcdc_export_refuses_what_does_not_certify(plan_file, tmp_path, capsys):
    out = tmp_path / "r.skyc"
    args = ["export", str(plan_file), "--format", "skyc", "-o", str(out), "--delta", "10"]
    assert cli.main(args) == 1
    captured = capsys.readouterr()
    assert "do not certify" in captured.err and "nothing written" in captured.err
    assert not out.exists()
    assert cli.main(args + ["--json"]) == 1
    error = json.loads(capsys.readouterr().out)
    assert error["kind"] == "not_certified" and not error["result"]["written"]
    assert cli.main(args + ["--force"]) == 1 and out.exists()


@pytest.mark.parametrize("args, needle", [
    (["--tolerance", "-1"], "tolerance"),
    (["--origin", "95,10"], "latitude"),
    (["--format", "csv", "--rate", "0"], "--rate"),
])
def test_dcdc_export_bad_arguments(plan_file, tmp_path, capsys, args, needle):
    argv = ["export", str(plan_file), "--format", "skyc", "-o", str(tmp_path / "x"), *args]
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert needle in err and "Traceback" not in err
