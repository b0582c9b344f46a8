"""The ``[vehicle]`` table ``dcdc calibrate`` writes: the profile and the
overrides it fitted, each number with a comment naming the log ([k], listed
in the header) and the fit it came from; the replay table and what was not
fitted as comments above it. A scenario uses it with ``[vehicle] file =
"vehicle.toml"`` (docs/scenario.md) or by pasting the table.
"""
from __future__ import annotations

import math
from typing import Any

from ..profiles import BODY_KEYS


def _value(value: Any) -> str:
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_value(v) for v in value) + "]"
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    x = float(value)
    if not math.isfinite(x):
        raise ValueError(f"cannot write the non-finite value {value!r}")
    return repr(round(x, 6))


def vehicle_toml(calibration) -> str:
    c = calibration
    kind = {"px4": "PX4 ULog", "ardupilot": "ArduPilot DataFlash"}[c.autopilot]
    lines = ["# dcdc calibrate: a [vehicle] table fitted from flight logs.",
             "# Use it in a scenario with  [vehicle] file = \"THIS FILE\"  (or paste the table).",
             "# Logs fitted:"]
    for k, log in enumerate(c.logs):
        lines.append(f"#   [{k + 1}] {log.path} ({kind}, {log.duration_s:.1f} s, "
                     f"{log.controlled_s:.1f} s on external setpoints"
                     f"{', with the simulator truth' if log.truth_position is not None else ''})")
    for k, log in enumerate(c.checks):
        lines.append(f"#   [c{k + 1}] {log.path} (held out: replayed, not fitted)")
    lines.append("# Fits:")
    for name, f in c.fits.items():
        lines.append(f"#   {name}: {f.summary}")
    if c.rows:
        lines.append("# Replay: each log's setpoints flown on this profile; tracking error (m):")
        lines += ["#   " + line for line in c.table()]
    for warning in c.warnings:
        lines.append(f"# Not used: {warning}")
    lines += ["", "[vehicle]", f'profile = "{c.autopilot}"  # the profile the overrides below apply to']
    body = [k for k in c.overrides if k in BODY_KEYS or k == "layout"]
    rest = [k for k in c.overrides if k not in body]
    for key in body + rest:
        lines.append(f"{key} = {_value(c.overrides[key])}  # {c.notes.get(key, '')}")
    return "\n".join(lines) + "\n"
