"""The mission certificate in words: the lines ``dcdc mission``, ``dcdc
certify MISSION.npz`` and ``dcdc run`` print."""

from __future__ import annotations

from typing import Any


def _m(value) -> str:
    return "inf" if value is None or value == float("inf") else f"{value:.4f}"


def certificate_lines(cert: dict[str, Any], mission) -> list[str]:
    """The mission certificate in words: the phase table, the verdict with
    the worst pair, phase and time, and the ground, obstacle and geofence
    lines."""
    lines = [f"  {'phase':<12} {'start s':>8} {'end s':>8} {'duration s':>10}  {'clearance >= m':>14}"
             f"  {'closest pair':>13}  {'lowest z >= m':>13}  verdict"]
    for p in cert["phases"]:
        pair = f"{p['worst_pair'][0]} and {p['worst_pair'][1]}" if p["worst_pair"] else "-"
        lines.append(f"  {p['phase']:<12} {p['t_start_s']:8.2f} {p['t_end_s']:8.2f} "
                     f"{p['duration_s']:10.2f}  {_m(p['clearance_lower_bound_m']):>14}  {pair:>13}  "
                     f"{round(p['ground']['min_height_lower_bound_m'], 3) + 0.0:13.3f}  "
                     f"{'safe' if p['safe'] else 'NOT CERTIFIED'}")
    required = cert["required_m"]
    verdict = "SAFE" if cert["safe"] else "NOT CERTIFIED"
    lines.append(f"  whole mission: {verdict}: guaranteed clearance (Chebyshev, desired positions, "
                 f"all t in [0, {mission.duration_s:.2f}] s) >= {_m(cert['clearance_lower_bound_m'])} m, "
                 f"required 2 (delta + epsilon) = 2 ({cert['delta_m']:g} + {cert['epsilon_m']:g}) = "
                 f"{required:g} m")
    if cert.get("worst_pair"):
        a, b = cert["worst_pair"]
        sa, sb = cert["sampled_pair"]
        lines.append(f"  closest pair: agents {a} and {b} in {cert['worst_phase']} near t = "
                     f"{cert['worst_time_s']:.2f} s; sampled minimum {_m(cert['sampled_min_m'])} m "
                     f"(agents {sa} and {sb} in {cert['sampled_phase']} at t = "
                     f"{cert['sampled_time_s']:.2f} s)")
    for p in cert["phases"]:
        if not p["pairs_ok"] and p["worst_pair"]:
            a, b = p["worst_pair"]
            lines.append(f"  NOT CERTIFIED in {p['phase']}: agents {a} and {b} near t = "
                         f"{p['worst_time_s']:.2f} s, clearance >= {_m(p['clearance_lower_bound_m'])} m"
                         f" <= {required:g} m")
    bad = [p for p in cert["phases"] if not p["ground"]["ok"]]
    if bad:
        for p in bad:
            g = p["ground"]
            where = (f"agent {g['off_spot_agent']} leaves its spot" if "off_spot_agent" in g else
                     f"agent {g['agent']} near t = {g['time_s']:.2f} s: z >= "
                     f"{g['min_height_lower_bound_m']:.3f} m")
            lines.append(f"  ground: NOT CLEAR in {p['phase']} ({g['rule']}): {where}")
    else:
        lines.append("  ground: clear (desired z >= 0 over each agent's own home and pad, z > 0 "
                     "everywhere else)")
    if cert["obstacles"]:
        worst = min(cert["phases"], key=lambda p: p["obstacles"]["clearance_lower_bound_m"])
        o = worst["obstacles"]
        lines.append(f"  obstacles: {'clear' if cert['obstacles_ok'] else 'NOT CLEAR'}: every "
                     f"vehicle's box stays >= {_m(o['clearance_lower_bound_m'])} m beyond delta + "
                     f"epsilon from {cert['obstacles']} obstacle(s); nearest: agent {o['agent']} and "
                     f"obstacle {o['obstacle']} in {worst['phase']} near t = "
                     f"{o['time_s']:.2f} s (outside the plan every obstacle counts as active)"
                     if o["agent"] is not None else
                     f"  obstacles: {cert['obstacles']}, none active")
    else:
        lines.append("  obstacles: none in the scenario")
    if cert["geofence"]:
        worst = min(cert["phases"], key=lambda p: p["geofence"]["depth_lower_bound_m"])
        g = worst["geofence"]
        lines.append(f"  geofence: {'inside' if cert['geofence_ok'] else 'BREACHED'}: every "
                     f"vehicle's box stays >= {_m(g['depth_lower_bound_m'])} m inside beyond delta + "
                     f"epsilon; nearest the fence: agent {g['agent']} in {worst['phase']} near t = "
                     f"{g['time_s']:.2f} s (its floor not checked on the ground, take-off and landing)")
    else:
        lines.append("  geofence: none in the scenario")
    plan = next(p for p in cert["phases"] if p["phase"] == "plan")
    others = [p for p in cert["phases"] if p["phase"] != "plan"]
    lines.append(f"  plan phase: the plan certificate, containment "
                 f"{'ok' if plan['containment_ok'] else 'VIOLATED'}; other phases: "
                 f"{sum(p['segments'] for p in others)} segments, largest interpolation error "
                 f"bound {max(p['max_interpolation_error_m'] for p in others):.2e} m; "
                 f"{cert['seconds']:.2f} s")
    return lines


def stop_lines(stop: dict[str, Any], limit: int = 8) -> list[str]:
    """The stop-and-land certificate (dcdc.mission.stop.certify_stops) in
    words: the stop, its acceleration bound, the landing and where a
    vertical descent is not certified (at most `limit` windows named)."""
    lines = [f"  stop from any instant: certified by retiming (T = {stop['duration_s']:.2f} s, "
             f"at rest {stop['tau_end_offset_s']:.2f} s of mission time later, |a| <= "
             f"{stop['accel_bound_xy_ms2']:.3f} m/s^2 horizontal, <= {stop['accel_bound_z_ms2']:.3f} "
             f"m/s^2 vertical; braking <= {stop['braking_bound_xy_ms2']:.3f} m/s^2 against the "
             f"profile's {stop['accel_limit_xy_ms2']:g} m/s^2)"]
    for note in stop["acceleration_notes"]:
        lines.append(f"    note: {note}")
    windows = stop["windows"]
    if not windows:
        lines.append(f"  landing from a stop: vertical descent at {stop['descent_speed_ms']:g} m/s "
                     f"safe at every instant (every pair always horizontally > {stop['required_m']:g} "
                     "m apart)")
    else:
        spans = ", ".join(f"[{a:.2f}, {b:.2f}] s" for a, b in stop["unsafe_intervals_s"])
        lines.append(f"  landing from a stop: vertical descent at {stop['descent_speed_ms']:g} m/s "
                     f"safe at every instant except {spans}: {len(windows)} pair window(s) apart "
                     f"only vertically")
        for w in windows[:limit]:
            a, b = w["pair"]
            lower = f"agent {w['lower']} lower" if w["lower"] is not None else "order not fixed"
            lines.append(f"    agents {a} and {b} in {'/'.join(w['phases'])}: t in "
                         f"[{w['t_start_s']:.2f}, {w['t_end_s']:.2f}] s, horizontal >= "
                         f"{w['least_bound_m']:.3f} m, {lower}")
        if len(windows) > limit:
            lines.append(f"    ... and {len(windows) - limit} more (--json lists them all)")
        lines.append(f"    rule: {stop['landing_rule']}")
    for p in stop["not_certified"]:
        where = (f" in {p['phase']}" if p["phase"] else "") + \
            (f": agents {p['pair'][0]} and {p['pair'][1]} from t = {p['time_s']:.2f} s"
             if p["pair"] else "")
        lines.append(f"  stop-and-land NOT CERTIFIED{where}: {p['reason']}")
    return lines


def _spans(intervals, limit: int = 4) -> str:
    text = ", ".join(f"[{a:.2f}, {b:.2f}]" for a, b in intervals[:limit])
    return text + (f" and {len(intervals) - limit} more" if len(intervals) > limit else "")


def _reach(r: dict[str, Any]) -> str:
    x, y, z = r["reach_m"]
    return f"; envelope reach <= {x:.1f}, {y:.1f}, {z:.1f} m (x, y, z)" if r["kind"] not in (
        "operator-stop", "push") else ""


def failure_lines(results: list[dict[str, Any]], limit: int = 6) -> list[str]:
    """The failure certificates (dcdc.mission.failures.certify_failures, one
    per kind) in words: the verdict of each kind, and for each failed agent
    that is not certified when it fails and whom it may come near (at most
    `limit` agents named per kind)."""
    if not results:
        return []
    first = results[0]
    lines = [f"  failures: the team starts the certified stop {first['latency_s']:g} s after "
             f"(T = {first['stop_duration_s']:.2f} s); every pair, the failed vehicle included, "
             f"must stay > 2 epsilon = {first['required_m']:g} m apart (actual positions)"]
    for r in results:
        kind = r["kind"]
        if r["certified"]:
            bound = r["least_bound_m"]
            near = (f"; least bound {bound:.3f} m" if bound is not None else
                    f"; no pair within {r.get('broad_phase_threshold_m', 0.0):g} m")
            what = "from every instant" if kind == "operator-stop" else "at every failure instant"
            lines.append(f"    {kind}: certified {what}{near}"
                         + (f" ({r['note']})" if r.get("note") else _reach(r)))
            continue
        a, b = r["least_pair"] or (None, None)
        lines.append(f"    {kind}: NOT CERTIFIED: {len(r['unsafe'])} agent(s) can fail at an instant "
                     f"that brings a pair within {r['required_m']:g} m (least bound "
                     f"{r['least_bound_m']:.3f} m: agent {a} failing near t = {r['least_time_s']:.2f} s "
                     f"in {r['least_phase']}, with agent {b}); failure time not covered "
                     f"{r['unsafe_time_s']:.1f} agent-seconds{_reach(r)}")
        for u in r["unsafe"][:limit]:
            others = ", ".join(map(str, u["others"][:8])) + (" ..." if len(u["others"]) > 8 else "")
            lines.append(f"      agent {u['failed']} failing at t in {_spans(u['intervals_s'])} s "
                         f"({'/'.join(u['phases'])}): near {others} (least {u['least_bound_m']:.3f} m, "
                         f"agent {u['closest']})")
        if len(r["unsafe"]) > limit:
            lines.append(f"      ... and {len(r['unsafe']) - limit} more agents (--json lists them all)")
    return lines
