"""The HTML report (dcdc.report, `dcdc report`): its structure, and the page
loaded in a real browser (Debian's headless chromium): no console errors, the
page's own status element says ok, and a screenshot shows the 3-D view's
canvas drawn. Broken reports must be caught by the same checks."""

import json
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

import dcdc
from dcdc.report import CLOSE_FACTOR, MAX_FRAMES, write_report

# The 3-D view's background (the script fills the canvas with it; CSS does not).
CANVAS_BG = (0x10, 0x15, 0x1D)
PHASES = np.array(["wait", "ground", "climb", "lead-in", "plan", "hold", "land", "done"])


def make_output_folder(out: Path, flight: bool = True, simulation: bool = True,
                       telemetry_log: bool = False) -> dcdc.Plan:
    """What `dcdc run` leaves: plan, certificates, a short simulation, a synthetic flight."""
    out.mkdir(parents=True, exist_ok=True)
    scenario = dcdc.load_scenario("paper")
    plan = dcdc.fit_plan(scenario)
    plan.save(out / "plan.npz")
    cert = plan.certify()
    (out / "certificate.json").write_text(json.dumps(cert))
    bounds = {"certificate": dcdc.certify_bounds(scenario), "alpha_min": dcdc.alpha_min(scenario)}
    (out / "bounds.json").write_text(json.dumps(bounds))
    if simulation:
        dcdc.simulate(plan, duration_s=5, rate_hz=500, record_rate_hz=20).save(out / "simulation.npz")
    if flight:
        # climb (hovering at the start), the plan's first 8 s with 5 cm noise, hold.
        rng = np.random.default_rng(0)
        t_plan = np.linspace(plan.t0, plan.t0 + 8, 81)
        desired = plan.positions(t_plan)
        t_start = 20.0
        t = np.concatenate([np.linspace(0, 19.9, 20), t_plan - plan.t0 + t_start,
                            t_start + 8 + np.linspace(0.1, 5, 5)])
        des = np.concatenate([np.repeat(desired[:1], 20, 0), desired, np.repeat(desired[-1:], 5, 0)])
        phase = np.array([2] * 20 + [4] * 81 + [5] * 5)  # climb, plan, hold
        actual = des + rng.normal(0, 0.05, des.shape)
        actual[40:43, 2] = np.nan  # agent 3's telemetry missing for three samples (as the bridge logs it)
        # Time-stamped telemetry, as the bridge logs it: the true positions every 0.05 s.
        tel_t = np.arange(t_start - 2, t_start + 8.5, 0.05)
        tel_p = plan.positions(np.clip(tel_t - t_start + plan.t0, plan.t0, plan.tf))
        telemetry = {f"telemetry_{i}": np.column_stack([tel_t, tel_p[:, k]])
                     for k, i in enumerate(plan.agent_ids)}
        np.savez(out / "flight.npz", **(telemetry if telemetry_log else {}), t=t, actual_enu=actual,
                 desired_enu=des, phase=phase, phases=PHASES, agent_ids=np.array(plan.agent_ids),
                 t_plan_start=t_start)
    summary = {"certified": bool(cert["safe"]), "scenario": "paper", "agents": len(plan.agent_ids),
               "flight_max_tracking_error_m": 0.2, "sim_max_tracking_error_m": 0.01, "clearance_lower_bound_m": cert["clearance_lower_bound_m"],
               "required_m": cert["required_m"], "delta_m": cert["delta_m"],
               "seconds_per_stage": {"plan": 0.1, "simulate": 1.0}}
    (out / "summary.json").write_text(json.dumps(summary))
    return plan


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    out = tmp_path_factory.mktemp("run")
    plan = make_output_folder(out)
    report = write_report(out)
    return out, plan, report


def embedded_data(text: str) -> dict:
    match = re.search(r'<script type="application/json" id="dcdc-data">(.*?)</script>', text, re.S)
    assert match, "no embedded data"
    return json.loads(match.group(1))


# ---------------------------------------------------------------- structure

def test_report_is_self_contained(folder):
    out, plan, report = folder
    assert report == out / "report.html"
    text = report.read_text()
    # No network: no external src/href, no stylesheet links, every image a data URI.
    assert not re.search(r'''(?:src|href)\s*=\s*["']?\s*(?:https?:)?//''', text, re.I)
    assert "<link" not in text.lower()
    images = re.findall(r'<img[^>]*src="([^"]*)"', text)
    assert len(images) >= 12 and all(s.startswith("data:image/png;base64,") for s in images)
    for name in ("formation.png", "quad6_x.png", "quad6_y.png", "quad6_thrust.png",
                 "quad6_rotors.png", "tracking_error.png", "min_distance.png", "plan_weights.png",
                 "flight_x.png", "flight_y.png", "flight_tracking_error.png",
                 "flight_min_distance.png"):
        assert (out / "figures" / name).stat().st_size > 1000, name
    for section in ("summary", "view3d", "team", "weights", "certificate", "figures"):
        assert f'<section id="{section}">' in text
    assert text.count("<circle") == len(plan.agent_ids)  # the team graph
    assert "seconds_per_stage.simulate" in text  # the summary table, flattened


def test_embedded_data(folder):
    out, plan, report = folder
    data = embedded_data(report.read_text())
    anim = data["animation"]
    n = len(plan.agent_ids)
    assert anim["ids"] == list(plan.agent_ids) and anim["agents"] == n
    frames = np.array(anim["cm"])
    assert frames.shape == (len(anim["t"]), n, 3) and 2 <= frames.shape[0] <= MAX_FRAMES
    assert frames.dtype.kind == "i"  # centimetres
    np.testing.assert_allclose(frames / 100, plan.positions(np.array(anim["t"])), atol=0.006)
    required = plan.scenario.required_m
    assert anim["close_m"] == pytest.approx(CLOSE_FACTOR * required)
    for f in (0, len(anim["t"]) // 2):  # highlighted pairs are exactly those within close_m
        p = frames[f] / 100
        d = np.abs(p[:, None] - p[None]).max(-1)
        expected = {(i, j) for i in range(n) for j in range(i + 1, n) if d[i, j] <= anim["close_m"] - 0.02}
        got = {tuple(sorted(pr)) for pr in anim["close"][f]}
        assert expected <= got
    # Actual positions for the rings: the simulation's first 5 s, the flight's plan phase (0-8 s).
    t = np.array(anim["t"])
    for key, end, noise in (("sim_cm", 5.0, 0.3), ("flight_cm", 8.0, 0.3)):
        present = np.array([f is not None for f in anim[key]])
        np.testing.assert_array_equal(present, t <= end + 1e-9)
        rings = np.array([[p if p is not None else [np.nan] * 3 for p in f]
                          for f in anim[key] if f is not None], dtype=float) / 100
        error = np.abs(rings - frames[present] / 100)
        assert np.nanmax(error) < noise, key
        assert np.isnan(error).any() == (key == "flight_cm")  # the missing samples stay missing
    # The closest pairs against brute force on the same grid.
    pairs = data["closest_pairs"]
    assert len(pairs) == 10
    grid = np.linspace(plan.t0, plan.tf, 241)
    pos = plan.positions(grid)
    d = np.abs(pos[:, :, None] - pos[:, None]).max(-1)
    iu = np.triu_indices(n, 1)
    minima = d[:, iu[0], iu[1]].min(axis=0)
    np.testing.assert_allclose([p["min_distance_m"] for p in pairs], np.sort(minima)[:10])
    cert = json.loads((out / "certificate.json").read_text())
    assert pairs[0]["min_distance_m"] >= cert["clearance_lower_bound_m"] - 1e-9
    assert data["certificate"]["safe"] == cert["safe"]
    assert data["bounds"]["alpha_min"]["alpha_min"] is not None


def test_flight_telemetry_replaces_the_per_tick_log(tmp_path):
    make_output_folder(tmp_path, simulation=False, telemetry_log=True)
    text = write_report(tmp_path).read_text()
    assert "time-stamped telemetry interpolated" in text
    anim = embedded_data(text)["animation"]
    frames = np.array(anim["cm"]) / 100
    rings = [(k, f) for k, f in enumerate(anim["flight_cm"]) if f is not None]
    assert len(rings) >= 70  # 8 s of the 60 s plan, 600 frames
    for k, f in rings:  # the telemetry is the plan itself: rings on the agents, no 5 cm noise
        assert np.abs(np.array(f) / 100 - frames[k]).max() <= 0.011


def test_report_without_simulation_or_flight(tmp_path):
    make_output_folder(tmp_path, flight=False, simulation=False)
    (tmp_path / "summary.json").unlink()
    text = write_report(tmp_path).read_text()
    anim = embedded_data(text)["animation"]
    assert anim["sim_cm"] is None and anim["flight_cm"] is None
    assert "no simulation.npz" in text and "no flight.npz" in text
    assert "no run summary" in text
    assert embedded_data(text)["summary"] is None


def test_mission_section_shows_every_phase_of_the_mission(tmp_path):
    """A folder with mission.json (dcdc run's mission stage) gets the whole
    mission's section: a row per phase with its bound and verdict, and a
    link in the page's navigation; a folder without one has neither."""
    from dcdc.jsonsafe import jsonable
    from dcdc.mission import build_mission

    make_output_folder(tmp_path, flight=False, simulation=False)
    text = write_report(tmp_path).read_text()
    assert 'id="mission"' not in text and 'href="#mission"' not in text
    mission = build_mission(dcdc.load_plan(tmp_path / "plan.npz"), "grid:3")
    (tmp_path / "mission.json").write_text(json.dumps(jsonable(mission.certificate)))
    text = write_report(tmp_path).read_text()
    assert 'href="#mission"' in text
    section = text[text.index('<section id="mission">'):]
    section = section[:section.index("</section>")]
    rows = re.findall(r"<tr><td>([a-z-]+)</td><td>([0-9.]+)</td>", section)
    assert [r[0] for r in rows] == [name for name, _, _ in mission.phases]
    assert [float(r[1]) for r in rows] == [round(a, 2) for _, a, _ in mission.phases]
    assert section.count("badge ok") == len(mission.phases) + 1  # each phase and the whole


def test_cli_report(folder, run_dcdc, tmp_path):
    out, _, _ = folder
    target = tmp_path / "elsewhere.html"
    result = run_dcdc("report", str(out), "-o", str(target), check_rc=0)
    assert str(target) in result.stdout and target.stat().st_size > 10_000
    result = run_dcdc("report", str(tmp_path / "missing"), check_rc=2)
    assert "no plan.npz" in result.stderr



# ---------------------------------------------------------------- the page's own code

def packaged(name: str) -> str:
    from importlib import resources

    path = resources.files("dcdc.report") / name
    assert path.is_file(), f"{name} is not package data of dcdc.report"
    return path.read_text(encoding="utf-8")


def test_page_code_is_package_data_inlined(folder):
    """report.html (the skeleton), report.css and report.js are package data,
    found through importlib.resources; the written page is the skeleton with
    the CSS and the script inlined as they are, and nothing fetched."""
    _, _, report = folder
    text = report.read_text()
    skeleton, css, js = packaged("report.html"), packaged("report.css"), packaged("report.js")
    assert "var A = data.animation" in js and "#status" in css  # the real files, not stubs
    assert f"<style>\n{css}</style>" in text and f"<script>\n{js}</script>" in text
    # Every marker of the skeleton filled, its fixed text kept, in order.
    markers = re.findall(r"\$\{(\w+)\}", skeleton)
    assert sorted(markers) == ["css", "data", "header", "js", "nav_extra", "sections", "title"]
    at = 0
    for piece in re.split(r"\$\{\w+\}", skeleton):
        found = text.find(piece, at)
        assert found >= at, piece[:80]
        at = found + len(piece)
    assert text.endswith(skeleton.rsplit("}", 1)[1])
    assert "${" not in text  # no marker left unfilled
    # No reference out of the file: no script or stylesheet by address, no import or fetch.
    assert not re.search(r"<script[^>]*\ssrc\s*=", text, re.I)
    assert "@import" not in css and "url(" not in css
    assert not re.search(r"\bfetch\s*\(|XMLHttpRequest|\bimport\s*\(", js)


def test_report_js_is_valid_javascript(tmp_path):
    """node --check parses report.js; a copy with a stray brace must not parse."""
    node = shutil.which("node")
    if node is None:
        pytest.skip("node is not installed")
    js = packaged("report.js")
    good, bad = tmp_path / "report.js", tmp_path / "broken.js"
    good.write_text(js)
    bad.write_text(js.replace("function draw() {", "function draw() {{", 1))
    ok = subprocess.run([node, "--check", str(good)], capture_output=True, text=True, timeout=60)
    assert ok.returncode == 0, ok.stderr
    broken = subprocess.run([node, "--check", str(bad)], capture_output=True, text=True, timeout=60)
    assert broken.returncode != 0 and "SyntaxError" in broken.stderr, broken.stderr


# ---------------------------------------------------------------- the browser

def chromium_path() -> str | None:
    for name in ("chromium", "chromium-browser", "google-chrome"):
        path = shutil.which(name)
        if path:
            return path
    return None


@pytest.fixture(scope="module")
def chromium():
    path = chromium_path()
    if path is None:
        pytest.skip("headless chromium is not installed (Debian: apt-get install chromium, "
                    "or DCDC_SETUP_TESTS=1 scripts/setup.sh)")
    return path


def load_in_browser(chromium: str, page: Path, work: Path, query: str = "") -> dict:
    """Load `page` from disk twice: --dump-dom (the DOM after its scripts ran
    for a second of virtual time, with the console on stderr) and a
    screenshot of the page's top 3000 px, where the 3-D view is. Returns
    status, console lines, the time label, canvas pixels."""
    work.mkdir(parents=True, exist_ok=True)
    base = [chromium, "--headless", "--no-sandbox", "--disable-gpu", "--no-first-run",
            "--hide-scrollbars", "--mute-audio", f"--user-data-dir={work / 'profile'}"]
    url = page.resolve().as_uri() + query
    dom = subprocess.run(base + ["--enable-logging=stderr", "--v=0", "--virtual-time-budget=1000",
                                 "--dump-dom", url],
                         capture_output=True, text=True, timeout=60, stdin=subprocess.DEVNULL)
    status = re.search(r'<div id="status" data-status="([^"]*)">([^<]*)<', dom.stdout)
    label = re.search(r'<span id="time">([^<]*)<', dom.stdout)
    console = [line for line in dom.stderr.splitlines() if ":CONSOLE" in line or "Uncaught" in line]
    shot = work / "shot.png"
    # A tall window instead of report.html#view3d: headless chromium's screenshot does not
    # reliably follow the anchor, and the view is the second section, well inside 3000 px.
    subprocess.run(base + ["--window-size=1000,3000", f"--screenshot={shot}", url],
                   capture_output=True, text=True, timeout=60, stdin=subprocess.DEVNULL)
    return {"status": status.group(1) if status else None,
            "message": status.group(2) if status else dom.stdout[:300],
            "frame_label": label.group(1) if label else None,
            "console": console, "canvas": canvas_pixels(shot)}


def canvas_pixels(png: Path) -> dict:
    """Find the canvas by its background colour in the screenshot; count the
    pixels inside its bounding box that are not background (agents, path, text)."""
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    assert png.exists(), "chromium wrote no screenshot"
    rgb = np.round(plt.imread(png)[..., :3] * 255).astype(int)
    bg = np.all(np.abs(rgb - np.array(CANVAS_BG)) <= 2, axis=2)
    if bg.sum() < 10_000:
        return {"background": int(bg.sum()), "drawn": 0}
    rows, cols = np.nonzero(bg)
    box = rgb[rows.min():rows.max() + 1, cols.min():cols.max() + 1]
    inside = ~bg[rows.min():rows.max() + 1, cols.min():cols.max() + 1]
    colourful = inside & (box.max(axis=2) - box.min(axis=2) > 60)  # layer colours, red pairs
    return {"background": int(bg.sum()), "drawn": int(inside.sum()), "colourful": int(colourful.sum())}


@pytest.mark.parametrize("query", ["", "?frame=300&follow=1&paused"])
def test_report_in_browser(folder, chromium, tmp_path, query):
    _, _, report = folder
    seen = load_in_browser(chromium, report, tmp_path, query)
    assert seen["status"] == "ok", seen
    assert seen["console"] == [], seen["console"]
    assert seen["canvas"]["background"] > 100_000, seen["canvas"]
    assert seen["canvas"]["drawn"] > 500 and seen["canvas"]["colourful"] > 100, seen["canvas"]
    if query:  # paused at frame 300 of 600: the DOM shows that frame's time
        assert seen["frame_label"] == "t = 30.05 s", seen


def test_closest_pairs_match_a_brute_force_with_their_times():
    """closest_pairs: the k pairs with the smallest minimum over the grid,
    each with the first time of its minimum, as the scan of all pairs says."""
    from dcdc.report import closest_pairs

    rng = np.random.default_rng(7)
    n, steps = 40, 30
    pos = rng.uniform(0, 20, size=(steps, n, 3)).round(1)  # ties in distance happen
    times = np.arange(steps) * 0.5
    ids = list(range(101, 101 + n))
    d = np.abs(pos[:, :, None] - pos[:, None]).max(-1)
    iu = np.triu_indices(n, 1)
    per_pair = d[:, iu[0], iu[1]]
    minima, first = per_pair.min(axis=0), per_pair.argmin(axis=0)
    got = closest_pairs(pos, times, ids, k=10)
    np.testing.assert_allclose([p["min_distance_m"] for p in got], np.sort(minima)[:10])
    for p in got:
        a, b = ids.index(p["pair"][0]), ids.index(p["pair"][1])
        k = np.flatnonzero((iu[0] == a) & (iu[1] == b))[0]
        assert p["min_distance_m"] == pytest.approx(minima[k])
        assert p["time_s"] == times[first[k]]


def broken(text: str, how: str) -> str:
    if how == "script-error":  # a typo: data.animaton is undefined -> TypeError
        assert "var A = data.animation" in text
        return text.replace("var A = data.animation", "var A = data.animaton", 1)
    if how == "bad-data":  # a stray brace in the embedded JSON -> JSON.parse throws
        assert 'id="dcdc-data">{' in text
        return text.replace('id="dcdc-data">{', 'id="dcdc-data">{{', 1)
    if how == "no-script":  # the viewer's script is gone: nothing draws, nothing reports
        return re.sub(r"<script>.*?</script>", "", text, flags=re.S)
    raise ValueError(how)


@pytest.mark.parametrize("how", ["script-error", "bad-data", "no-script"])
def test_broken_report_is_detected(folder, chromium, tmp_path, how):
    _, _, report = folder
    page = tmp_path / "broken.html"
    page.write_text(broken(report.read_text(), how))
    seen = load_in_browser(chromium, page, tmp_path)
    assert seen["status"] != "ok", seen
    if how != "no-script":
        assert seen["status"] == "error" and any("Uncaught" in c for c in seen["console"]), seen
    assert seen["canvas"]["drawn"] == 0 or seen["canvas"]["background"] < 100_000, seen["canvas"]


def test_show_scale_report_opens(chromium, tmp_path):
    """A 10,000-agent report: the 3-D view draws a decimated team, the
    closest-pairs tables stay tables, and the page stays under 50 MB and
    loads without errors (its load time is in bench/RESULTS.md)."""
    scenario = dcdc.layered_team(10_000, spacing_m=8.0, beta=(0.47, 0.53))
    plan = dcdc.Plan(scenario, scenario.deformation().reference_parameters())
    out = tmp_path / "run"
    out.mkdir()
    plan.save(out / "plan.npz")
    (out / "certificate.json").write_text(json.dumps(plan.certify()))
    dcdc.simulate(plan, duration_s=2, rate_hz=100, record_rate_hz=2).save(out / "simulation.npz")
    report = write_report(out)
    assert report.stat().st_size < 50e6, report.stat().st_size
    data = embedded_data(report.read_text())
    # At most 2,000 drawn, and always the five primary leaders.
    assert len(data["animation"]["ids"]) <= 2_005 and data["animation"]["agents"] == 10_000
    assert len(data["closest_pairs"]) <= 20
    seen = load_in_browser(chromium, report, tmp_path / "browser")
    assert seen["status"] == "ok", seen
    assert seen["console"] == [], seen["console"]
    assert seen["canvas"]["drawn"] > 500, seen["canvas"]
