"""``dcdc calibrate``: a vehicle profile fitted from the user's own flight logs.

PX4 ULog (``ulog``) and ArduPilot DataFlash (``dataflash``) logs are read
into one :class:`FlightLog` form (``log``); the fits (``fit``) take what
the logs can tell: the autopilot's recorded parameters, drag, hover thrust,
the loops' response (a check of the model) and the estimator's error; each
log's setpoints are flown again on the fitted profile (``replay``); and the
profile is written as a ``[vehicle]`` table with a comment naming the log and
the fit behind each number (``writer``). Logs named with ``check`` are
replayed on the fitted profile but not fitted: a prediction of a flight the
profile did not see.

A log that cannot be used raises :class:`LogError` (a ValueError) naming the
file and what is missing; nothing is fitted to nothing.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

from .. import profiles as _profiles
from . import fit as _fit
from .log import FlightLog, LogError
from .replay import compare, table_lines

__all__ = ["AUTOPILOTS", "Calibration", "FlightLog", "LogError", "calibrate", "detect", "read_log"]

AUTOPILOTS = ("px4", "ardupilot")
MIN_CONTROLLED_S = 2.0


def detect(path: str | Path) -> str:
    """'px4' or 'ardupilot' from the file's first bytes; LogError otherwise."""
    from .dataflash import HEADER
    from .ulog import ULOG_MAGIC

    try:
        with Path(path).open("rb") as f:
            head = f.read(8)
    except OSError as error:
        raise LogError(f"{path}: cannot read: {error.strerror or error}") from None
    if not head:
        raise LogError(f"{path}: empty file, not a flight log")
    if head.startswith(ULOG_MAGIC[:4]):
        return "px4"
    if head.startswith(HEADER):
        return "ardupilot"
    raise LogError(f"{path}: not a flight log (neither a PX4 ULog nor an ArduPilot DataFlash log)")


def read_log(path: str | Path, autopilot: str | None = None) -> FlightLog:
    """One log, read by the reader of `autopilot` (default: from the file)."""
    if autopilot is not None and autopilot not in AUTOPILOTS:
        raise ValueError(f"autopilot must be one of {', '.join(AUTOPILOTS)}, got {autopilot!r}")
    kind = detect(path)
    if autopilot is not None and autopilot != kind:
        raise LogError(f"{path}: --autopilot {autopilot}, but this is a {kind} log")
    if kind == "px4":
        from .ulog import read_ulog
        log = read_ulog(path)
    else:
        from .dataflash import read_dataflash
        log = read_dataflash(path)
    what = "OFFBOARD (vehicle_status.nav_state 14)" if kind == "px4" else "GUIDED (MODE 4)"
    if log.controlled_s < MIN_CONTROLLED_S:
        raise LogError(f"{path}: {log.controlled_s:.1f} s of flight in {what}; at least "
                       f"{MIN_CONTROLLED_S:g} s on external setpoints is needed to calibrate from")
    return log


@dataclass
class Calibration:
    """What ``dcdc calibrate`` found: the profile (name and overrides, each
    with its note), the fits, the replay rows, and what was not fitted."""

    autopilot: str
    logs: list[FlightLog]
    checks: list[FlightLog]
    overrides: dict[str, Any]
    notes: dict[str, str]
    fits: dict[str, _fit.Fitted]
    rows: list[dict[str, Any]] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)

    @property
    def vehicle(self) -> _profiles.Profile:
        return _profiles.profile(self.autopilot, self.overrides)

    def labels(self) -> dict[str, str]:
        """[k] for the fitted logs, [c k] for the held-out ones."""
        out = {log.path: f"[{k + 1}] {log.name}" for k, log in enumerate(self.logs)}
        out.update({log.path: f"[c{k + 1}] {log.name}" for k, log in enumerate(self.checks)})
        return out

    def table(self) -> list[str]:
        return table_lines(self.rows, self.labels())

    def to_toml(self) -> str:
        from .writer import vehicle_toml
        return vehicle_toml(self)

    def to_json(self) -> dict[str, Any]:
        return {"autopilot": self.autopilot, "profile": self.autopilot,
                "logs": [log.summary() for log in self.logs],
                "checks": [log.summary() for log in self.checks],
                "overrides": self.overrides, "notes": self.notes,
                "fits": {name: {"summary": f.summary, "samples": f.samples, "values": f.values,
                                "details": f.details} for name, f in self.fits.items()},
                "replay": self.rows, "warnings": self.warnings}


def calibrate(paths: Sequence[str | Path], autopilot: str | None = None,
              check: Sequence[str | Path] = (), min_speed: float = 1.0,
              replay: bool = True) -> Calibration:
    """Reads `paths` (and `check`), fits, and replays. Raises LogError /
    ValueError for logs that cannot be used."""
    if not paths:
        raise ValueError("no log given")
    logs = [read_log(p, autopilot) for p in paths]
    checks = [read_log(p, autopilot) for p in check]
    kinds = {log.autopilot for log in logs + checks}
    if len(kinds) > 1:
        listing = ", ".join(f"{log.path} ({log.autopilot})" for log in logs + checks)
        raise ValueError(f"the logs are of different autopilots: {listing}")
    kind = kinds.pop()
    if autopilot is not None and autopilot != kind:
        raise ValueError(f"--autopilot {autopilot}, but {logs[0].path} is a {kind} log")

    overrides: dict[str, Any] = {}
    notes: dict[str, str] = {}
    warnings: list[str] = []

    def take(fitted: _fit.Fitted) -> None:
        for key, value in fitted.values.items():
            trial = {**overrides, key: value}
            try:
                _profiles.profile(kind, trial)
            except ValueError as error:
                warnings.append(f"{fitted.name}: {key} = {value} not used: {error}")
                continue
            overrides[key] = value
            notes[key] = fitted.notes.get(key, fitted.summary)

    fits: dict[str, _fit.Fitted] = {}
    fits["parameters"] = _fit.parameters(logs, kind)
    take(fits["parameters"])
    fits["hover"] = _fit.hover(logs, _profiles.profile(kind, overrides), kind)
    take(fits["hover"])
    fits["drag"] = _fit.drag(logs, _profiles.profile(kind, overrides))
    take(fits["drag"])
    fits["estimator"] = _fit.estimator(logs, kind)
    take(fits["estimator"])
    fits["loops"] = _fit.loops(logs, _profiles.profile(kind, overrides), kind)
    if not any(fits[n].values for n in ("hover", "drag", "estimator")) and not overrides:
        raise LogError(f"{logs[0].path}: nothing could be fitted from "
                       f"{'this log' if len(logs) == 1 else 'these logs'}: "
                       + "; ".join(f.summary for f in fits.values()))
    result = Calibration(autopilot=kind, logs=logs, checks=checks, overrides=overrides, notes=notes,
                         fits=fits, warnings=warnings)
    if replay:
        vehicle, default = result.vehicle, _profiles.profile(kind)
        for use, group in (("fitted", logs), ("held out", checks)):
            for k, log in enumerate(group):
                row = compare(log, vehicle, min_speed=min_speed, stream=k, baseline=default)
                row["use"] = use
                result.rows.append(row)
    return result
