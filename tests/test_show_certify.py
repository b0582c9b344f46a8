"""Shows in (dcdc.show, docs/shows.md): the continuous-time certificate over a
show's own curves against brute force, a foreign .skyc whose two drones are
nudged together between two keyframes (the per-keyframe check misses it, the
certificate finds it), the limits, and ``dcdc certify SHOW`` on bad files
(exit status 2 and a message naming the file, the drone and the keyframe)."""

import json
import math
import zipfile

import numpy as np
import pytest

from dcdc import cli
from dcdc.profiles import profile
from dcdc.show import Drone, Show, ShowError, certify_show, read_show, show_limits
from dcdc.show.curves import elevate


def random_show(seed, n=6, box=3.0):
    """Drones with their own knots and segments of degree 1 to 3 (corners
    at the knots: not even C1)."""
    rng = np.random.default_rng(seed)
    drones = []
    for i in range(n):
        k = int(rng.integers(2, 7))
        times = np.r_[rng.uniform(0, 1), 1.0 + np.cumsum(rng.uniform(0.3, 1.5, size=k))]
        ends = rng.uniform(-box, box, size=(k + 1, 3)) + [0, 0, 10]
        segs = []
        for j in range(k):
            deg = int(rng.integers(1, 4))
            inner = rng.uniform(-box, box, size=(deg - 1, 3)) + [0, 0, 10]
            segs.append(elevate(np.stack([ends[j], *inner, ends[j + 1]])[None], 3)[0])
        drones.append(Drone(f"d{i}", times, np.stack(segs)))
    return Show(drones)


def brute_min(show, steps=20001):
    t = np.linspace(show.start_s, show.end_s, steps)
    p = show.positions(t)
    i, j = np.triu_indices(show.n, 1)
    d = np.abs(p[:, i] - p[:, j]).max(axis=2)
    return float(d.min()), t[np.unravel_index(np.argmin(d), d.shape)[0]]


@pytest.mark.parametrize("seed", range(6))
def test_bound_is_below_brute_force_and_tight(seed):
    show = random_show(seed)
    cert = certify_show(show, 0.1, 0.1, tolerance_m=0.01)
    true_min, _ = brute_min(show)
    assert cert["clearance_lower_bound_m"] <= true_min + 1e-9
    # Tightness: within the stated gap (and the brute force's own grid).
    speed = max(np.abs(np.diff(d.control, axis=1)).max() * 3 / np.diff(d.times).min()
                for d in show.drones)
    assert true_min - cert["clearance_lower_bound_m"] <= cert["tightness_gap_m"] + speed * 1e-3
    assert cert["sampled_min_m"] >= cert["clearance_lower_bound_m"]


def test_ground_bound():
    show = random_show(3)
    low = show.drones[0]
    low.control = low.control.copy()
    low.control[0, 1:3, 2] = -20.0  # the first segment dips below the ground between its ends
    cert = certify_show(show, 0.1, 0.1)
    assert not cert["ground"]["ok"] and not cert["safe"] and cert["ground"]["drone"] == "d0"
    assert cert["ground"]["min_height_lower_bound_m"] <= -1.0
    t = np.linspace(low.times[0], low.times[1], 2001)
    assert cert["ground"]["min_height_lower_bound_m"] <= low.derivative(t)[:, 2].min()


def linear_json(points_by_drone, dt=1.0, tweak=None):
    """A show.json made by hand (as another tool writes it): cubic segments
    with their control points on the straight lines between keyframes."""
    drones = []
    for name, pts in points_by_drone.items():
        kf = [[0.0, list(pts[0]), []]]
        for k in range(1, len(pts)):
            a, b = np.array(pts[k - 1]), np.array(pts[k])
            c = [list(a + (b - a) / 3), list(a + 2 * (b - a) / 3)]
            if tweak and tweak[0] == name and tweak[1] == k:
                c = [list(np.array(q) + tweak[2]) for q in c]
            kf.append([k * dt, list(b), c])
        drones.append({"type": "generic", "settings": {
            "name": name, "trajectory": {"version": 1, "points": kf, "takeoffTime": 0.0}}})
    return {"version": 1, "environment": {"type": "outdoor"}, "swarm": {"drones": drones}}


def write_skyc(path, data):
    with zipfile.ZipFile(path, "w") as z:
        z.writestr("show.json", json.dumps(data))
    return path


PARALLEL = {"A": [(x, 0.0, 5.0) for x in range(8)], "B": [(x, 3.0, 5.0) for x in range(8)]}


def test_nudged_between_keyframes_is_found(tmp_path):
    safe = read_show(write_skyc(tmp_path / "safe.skyc", linear_json(PARALLEL)))
    cert = certify_show(safe, 0.5, 0.3)
    assert cert["safe"] and cert["clearance_lower_bound_m"] == pytest.approx(3.0, abs=1e-6)
    # B bulges 2.6 m towards A between keyframes 4 and 5; the keyframes stay put.
    nudged = read_show(write_skyc(tmp_path / "nudged.skyc",
                                  linear_json(PARALLEL, tweak=("B", 5, [0.0, -2.6, 0.0]))))
    keyframes = np.arange(8.0)
    p = nudged.positions(keyframes)
    assert np.abs(p[:, 0] - p[:, 1]).max(axis=1).min() == pytest.approx(3.0)  # per keyframe: fine
    cert = certify_show(nudged, 0.5, 0.3)
    assert not cert["safe"] and cert["worst_pair"] == ["A", "B"]
    assert 4.0 < cert["worst_time_s"] < 5.0
    true_min, when = brute_min(nudged)
    assert true_min == pytest.approx(3.0 - 0.75 * 2.6, abs=1e-3)  # the cubic's bulge: 3/4
    assert cert["clearance_lower_bound_m"] <= true_min < cert["required_m"]


def test_limits_against_a_profile():
    fast = {"A": [(0, 0, 5), (20, 0, 5)]}  # 20 m/s horizontally, above px4's 12 m/s
    show = Show([Drone("A", np.array([0.0, 1.0]),
                       elevate(np.array([[[0, 0, 5], [20, 0, 5]]], dtype=float), 3))])
    lim = show_limits(show, profile("px4"))
    assert not lim["within"] and lim["peak"]["speed_mps"]["value"] == pytest.approx(20.0)
    assert lim["violations"][0]["quantity"] == "speed_mps"
    assert lim["peak"]["speed_mps"]["bound"] >= lim["peak"]["speed_mps"]["value"] - 1e-9
    assert fast


def test_dcdc_certify_show_command(tmp_path, capsys):
    path = write_skyc(tmp_path / "nudged.skyc",
                      linear_json(PARALLEL, tweak=("B", 5, [0.0, -2.6, 0.0])))
    report = tmp_path / "r.html"
    assert cli.main(["certify", str(path), "--report", str(report)]) == 1
    out = capsys.readouterr().out
    assert "NOT CERTIFIED" in out and "A and B near t = 4." in out and report.exists()
    assert '"animation"' in report.read_text()
    assert cli.main(["certify", str(path), "--json", "--delta", "0.1", "--epsilon", "0.1"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["safe"] and data["required_m"] == pytest.approx(0.4)
    assert "limits" in data


def _bad(tmp_path, name, mutate):
    data = linear_json(PARALLEL)
    mutate(data)
    return write_skyc(tmp_path / name, data)


def _points(data, k=1):
    return data["swarm"]["drones"][k]["settings"]["trajectory"]["points"]


BAD_FILES = {
    "not a zip": (lambda p: p.write_text("hello") or p, "not a zip archive"),
    "no show.json": (None, "no show.json"),
    "wrong version": (lambda d: d.update(version=2), "version 2"),
    "trajectory version": (lambda d: d["swarm"]["drones"][1]["settings"]["trajectory"].update(
        version=3), "drone 2 (B): trajectory version 3"),
    "backwards": (lambda d: _points(d)[3].__setitem__(0, 1.5), "keyframe 4: time goes backwards"),
    "stands still": (lambda d: _points(d)[3].__setitem__(0, 2.0), "keyframe 4: time stands still"),
    "nan": (lambda d: _points(d)[2][1].__setitem__(1, float("nan")), "keyframe 3: point"),
    "too long": (lambda d: [p.__setitem__(0, p[0] * 100) for p in _points(d)],
                 "longer than the format's 65.535 s"),
    "empty drone": (lambda d: d["swarm"]["drones"][1]["settings"]["trajectory"].update(points=[]),
                    "drone 2 (B): empty trajectory"),
    "no drones": (lambda d: d["swarm"].update(drones=[]), "no drones"),
    "first has controls": (lambda d: _points(d)[0][2].append([0, 0, 0]),
                           "keyframe 1: the first keyframe must have no control points"),
}


@pytest.mark.parametrize("case", sorted(BAD_FILES))
def test_bad_skyc_files_are_named_errors(tmp_path, capsys, case):
    mutate, needle = BAD_FILES[case]
    path = tmp_path / "bad.skyc"
    if case == "not a zip":
        mutate(path)
    elif case == "no show.json":
        with zipfile.ZipFile(path, "w") as z:
            z.writestr("other.json", "{}")
    else:
        _bad(tmp_path, "bad.skyc", mutate)
    with pytest.raises(ShowError, match=None) as e:
        read_show(path)
    assert needle in str(e.value) and str(path) in str(e.value)
    assert cli.main(["certify", str(path), "--json"]) == 2
    captured = capsys.readouterr()
    error = json.loads(captured.out)
    assert error["kind"] == "bad_input" and needle in error["error"]
    assert "Traceback" not in captured.err


@pytest.mark.parametrize("text, needle", [
    ("t,x,y,z\n0,0,0,0\n1,nan,0,0\n", "row 3: x is nan"),
    ("t,x,y,z\n0,0,0,0\n1,1,0,0\n0.5,2,0,0\n", "time goes backwards at row 4"),
    ("t,x,y,z\n0,0,0,0\n0,1,0,0\n", "time stands still at row 3"),
    ("t,x,y,z\n", "empty drone"),
    ("time,east,north,up\n0,0,0,0\n", "header"),
])
def test_bad_csv_files_are_named_errors(tmp_path, text, needle):
    folder = tmp_path / "csv"
    folder.mkdir()
    (folder / "a.csv").write_text("t,x,y,z\n0,0,0,0\n1,1,0,0\n")
    (folder / "b.csv").write_text(text)
    with pytest.raises(ShowError) as e:
        read_show(folder)
    assert needle in str(e.value) and "b.csv" in str(e.value)


def test_skybrush_csv_in_milliseconds_is_read(tmp_path):
    folder = tmp_path / "sb"
    folder.mkdir()
    (folder / "Drone 1.csv").write_text("Time [msec],x [m],y [m],z [m],Red,Green,Blue\n"
                                         "0,0,0,0,255,0,0\n1000,0,0,2,255,0,0\n")
    show = read_show(folder)
    assert show.names == ["Drone 1"] and show.end_s == pytest.approx(1.0)
    assert show.positions([0.5])[0, 0, 2] == pytest.approx(1.0)
    assert math.isfinite(certify_show(show, 0.1, 0.1)["ground"]["min_height_lower_bound_m"])
