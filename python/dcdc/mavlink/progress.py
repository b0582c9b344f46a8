"""The mission's own clock during a flight: how far along its timeline the
team is, as a monotone function of the bridge's clock (docs/mavlink.md,
"Flying a mission").

The bridge flies p(tau(t)): the mission's desired positions at mission
time tau, where t is the bridge's (mission-clock) time. While all goes
well tau runs at rate 1. Everything else the bridge does to the timeline is
a monotone retiming (tau' in [0, 1]), which keeps every configuration the
team passes through one of the mission's own, and so keeps the mission
certificate (dcdc.mission.stop):

- ``pause``: tau stands still (only where the mission is at rest: the end
  of the take-off, waiting for the slowest vehicle);
- ``stop``: the certified stop, tau' falling from 1 to 0 along
  1 - s(u), s = 10u^3 - 15u^4 + 6u^5, in T seconds (stop.stop_clock);
- ``move``: rest to rest from tau = a to tau = b along s(u) in D seconds
  (from a stop, on to the point where the landing is certified).

The desired velocity and acceleration follow by the chain rule:
v = p'(tau) tau', a = p''(tau) tau'^2 + p'(tau) tau''.
"""

from __future__ import annotations

from dataclasses import dataclass

SMOOTH_PEAK = 1.875       # max s'(u)
SMOOTH_CURVE = 5.7735027  # max |s''(u)| = 10 / sqrt(3)


def _s(u: float) -> tuple[float, float, float]:
    """s(u), s'(u), s''(u) of the rest-to-rest quintic, u clamped to [0, 1]."""
    u = min(max(u, 0.0), 1.0)
    return (10 * u**3 - 15 * u**4 + 6 * u**5, 30 * u**2 - 60 * u**3 + 30 * u**4,
            60 * u - 180 * u**2 + 120 * u**3)


@dataclass
class _Piece:
    kind: str      # run | pause | stop | move
    t0: float      # bridge time it starts
    tau0: float    # mission time then
    span: float = 0.0      # stop: T; move: D
    target: float = 0.0    # move: b; run: where it comes to rest (the mission's end at most)


class Progress:
    """tau(t), tau'(t) and tau''(t): a sequence of pieces, each starting
    where the last one is at the bridge time it starts. Times only go
    forward (a piece starts no earlier than the last)."""

    def __init__(self, t0: float = 0.0, tau0: float = 0.0, end: float = float("inf")):
        """At rest at mission time tau0 from bridge time t0."""
        self.end = float(end)  # tau never passes the mission's end
        self.pieces = [_Piece("pause", float(t0), float(tau0))]

    @property
    def kind(self) -> str:
        return self.pieces[-1].kind

    def at(self, t: float) -> tuple[float, float, float]:
        """(tau, tau', tau'') at bridge time t (of the current piece)."""
        p = self.pieces[-1]
        dt = max(0.0, t - p.t0)
        if p.kind == "run":
            tau = p.tau0 + dt
            return (p.target, 0.0, 0.0) if tau >= p.target else (tau, 1.0, 0.0)
        if p.kind == "pause":
            return p.tau0, 0.0, 0.0
        if p.kind == "stop":
            T = p.span
            u = min(dt / T, 1.0)
            s, ds, _ = _s(u)
            # integral of 1 - s over [0, u], times T
            tau = p.tau0 + T * (u - (2.5 * u**4 - 3.0 * u**5 + u**6))
            return min(tau, self.end), (1.0 - s) if tau < self.end else 0.0, -ds / T
        D, a, b = p.span, p.tau0, p.target
        s, ds, dds = _s(dt / D)
        return a + (b - a) * s, (b - a) * ds / D, (b - a) * dds / D**2

    def done(self, t: float) -> bool:
        """The current piece has come to rest: a run at its `until`, a stop
        or move at its end (a pause always has)."""
        p = self.pieces[-1]
        if p.kind == "run":
            return p.tau0 + (t - p.t0) >= p.target
        return p.kind == "pause" or t - p.t0 >= p.span

    def _start(self, kind: str, t: float, **extra) -> None:
        tau, _, _ = self.at(t)
        self.pieces.append(_Piece(kind, float(t), float(tau), **extra))

    def run(self, t: float, until: float | None = None) -> None:
        """tau at rate 1 from bridge time t up to mission time `until` (the
        mission's end by default), where it stands still: only from rest and
        to rest (a pause, a finished stop or move; `until` where the mission
        is at rest), or the velocity would jump."""
        self._start("run", t, target=self.end if until is None else min(float(until), self.end))

    def pause(self, t: float) -> None:
        self._start("pause", t)

    def stop(self, t: float, duration_s: float) -> float:
        """Start the certified stop at bridge time t, lasting duration_s (T);
        returns the mission time the team comes to rest at (tau + T / 2, at
        most the end). From a pause or a finished stop: stays at rest."""
        if self.kind != "run" or self.at(t)[1] == 0.0:
            self.pause(t)
            return self.pieces[-1].tau0
        if not duration_s > 0:
            raise ValueError(f"stop duration must be positive, got {duration_s!r}")
        self._start("stop", t, span=float(duration_s))
        return min(self.pieces[-1].tau0 + duration_s / 2.0, self.end)

    def move(self, t: float, target: float, duration_s: float) -> None:
        """From rest at bridge time t, on along the mission to tau = target,
        rest to rest in duration_s."""
        self._start("move", t, span=float(duration_s), target=float(min(target, self.end)))


def move_duration(distance_s: float, stop_s: float) -> float:
    """A rest-to-rest move over d = `distance_s` of mission time whose clock
    rate never exceeds 1 (tau' <= 1.875 d / D: speeds stay the mission's) and
    whose rate changes no faster than the certified stop's (|tau''| <=
    5.774 d / D^2 <= 1.875 / T): D = max(1.875 d, T, sqrt(3.08 d T))."""
    d = max(distance_s, 0.0)
    return max(SMOOTH_PEAK * d, stop_s, (SMOOTH_CURVE / SMOOTH_PEAK * d * stop_s) ** 0.5, 1e-3)
