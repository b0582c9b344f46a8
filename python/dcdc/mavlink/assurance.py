"""Runtime assurance: what the bridge watches while the team flies, and
the record of what happened (docs/mavlink.md, "Runtime assurance").

The mission certificate rests on two assumptions: every vehicle stays
within delta of its setpoint, and every vehicle follows the setpoints it
is sent. The :class:`Monitor` checks both on every tick:

- *link*: a vehicle heard from last more than ``link_timeout_s`` ago (at
  telemetry rate, 30 Hz asked for: a timeout of a few periods) is lost;
- *tracking*: a vehicle's newest position sample, against the setpoint the
  bridge was sending at that sample's own time (the setpoints of the last
  ticks, interpolated), farther than delta on some axis (Chebyshev, as the
  tracking error everywhere: dcdc.mavlink.tracking);
- *operator*: a stop asked for (SIGINT, SIGTERM, ``request_abort``).

The first breach is the contingency: the bridge flies the certified stop
(dcdc.mission.stop) and lands as that certificate says. Each breach is
recorded with its kind, the agent, the mission-clock time it happened (for
the link: the last time the vehicle was heard), when it was detected and
so the detection latency, and when the first setpoint of the stop left
(the reaction latency).

A tracking breach also records the longest gap between the bridge's own
setpoint ticks in the GAP_WINDOW_S before its sample (``tick_gap_s``).
A gap of several periods means the bridge itself ran late (a loaded
machine): the vehicle was then flying on its last setpoint, and its text
says so, so an operator reading the record can tell a bridge stall from a
vehicle that could not track.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

KINDS = ("link", "tracking", "operator", "error")
HISTORY_TICKS = 256  # setpoints kept for the tracking check (5 s at 50 Hz)
SLACK_STEPS = 10     # times tried over a sample's uncertain interval
GAP_WINDOW_S = 1.0   # how far before a breach's sample the bridge's own tick gaps are looked for
GAP_PERIODS = 3      # a gap of more than this many tick periods is named in the breach's text


@dataclass
class Breach:
    """One breach: `kind` (link | tracking | operator), `agent` (None for
    the operator), `time_s` when it happened and `detected_s` when the
    bridge saw it (mission clock, s), `value` (the tracking error, m; the
    silence, s), `reaction_s` when the stop's first setpoint left (None: no
    reaction, the policy was continue or a contingency was already under
    way), `tau_s` the mission time then, `tick_gap_s` (tracking only) the
    longest gap between the bridge's own setpoint ticks in the GAP_WINDOW_S
    before the sample, s."""

    kind: str
    agent: int | None
    time_s: float
    detected_s: float
    value: float | None = None
    tau_s: float | None = None
    reaction_s: float | None = None
    text: str = ""
    tick_gap_s: float | None = None

    def record(self) -> dict:
        out = {"kind": self.kind, "agent": self.agent, "time_s": round(self.time_s, 3),
               "detected_s": round(self.detected_s, 3),
               "detection_latency_s": round(self.detected_s - self.time_s, 3),
               "mission_time_s": None if self.tau_s is None else round(self.tau_s, 3),
               "value": None if self.value is None else round(float(self.value), 4),
               "reaction_s": None if self.reaction_s is None else round(self.reaction_s, 3),
               "reaction_latency_s": None if self.reaction_s is None
               else round(self.reaction_s - self.detected_s, 3),
               "tick_gap_s": None if self.tick_gap_s is None else round(self.tick_gap_s, 3),
               "text": self.text}
        return out


@dataclass
class Monitor:
    """The checks of one flight for `n` vehicles, with tolerance `delta_m`
    (the scenario's delta), `link_timeout_s` and the bridge's tick period
    `period_s` (what a gap in its own ticks is measured against)."""

    n: int
    delta_m: float
    link_timeout_s: float
    period_s: float = 0.02
    armed: bool = False   # checking tracking (from the end of the take-off to the landing)
    breaches: list = field(default_factory=list)
    worst: np.ndarray = None  # (n,) largest tracking error seen while armed, m
    worst_time: np.ndarray = None

    def __post_init__(self):
        # The setpoints of the last HISTORY_TICKS ticks, a ring: times (H,), (H, n, 3).
        self._t = np.full(HISTORY_TICKS, np.nan)
        self._sp = np.zeros((HISTORY_TICKS, self.n, 3))
        self._count = 0
        self._checked = np.full(self.n, -np.inf)  # each vehicle's newest sample checked (t_rx)
        self._flagged = np.zeros(self.n, dtype=bool)  # a tracking breach recorded already
        self.worst = np.zeros(self.n)
        self.worst_time = np.full(self.n, np.nan)
        self.checked_samples = 0

    def sent(self, t: float, setpoints: np.ndarray) -> None:
        """The setpoints (n, 3) ENU of the tick at mission time t."""
        k = self._count % HISTORY_TICKS
        self._t[k] = t
        self._sp[k] = setpoints
        self._count += 1

    def _order(self) -> np.ndarray:
        """Ring slots, oldest first."""
        if self._count <= HISTORY_TICKS:
            return np.arange(self._count)
        return (np.arange(HISTORY_TICKS) + self._count) % HISTORY_TICKS

    def setpoint_at(self, times: np.ndarray, rows: np.ndarray) -> np.ndarray:
        """(len(rows), 3): the setpoints of vehicles `rows` at mission times
        `times`, linear between ticks (clamped to the kept ones)."""
        order = self._order()
        t = self._t[order]
        k = np.clip(np.searchsorted(t, times), 1, len(t) - 1)
        t0, t1 = t[k - 1], t[k]
        w = np.clip((times - t0) / np.where(t1 > t0, t1 - t0, 1.0), 0.0, 1.0)[:, None]
        a = self._sp[order[k - 1], rows]
        b = self._sp[order[k], rows]
        return a + w * (b - a)

    def tick_gap(self, before: float) -> float:
        """The longest interval between the kept ticks within GAP_WINDOW_S
        before mission time `before` (and the one that spans it), s."""
        t = self._t[self._order()]
        k = np.searchsorted(t, before)  # the first tick at or after `before`
        t = t[max(0, np.searchsorted(t, before - GAP_WINDOW_S) - 1):min(len(t), k + 1)]
        return float(np.diff(t).max()) if len(t) > 1 else 0.0

    def check_tracking(self, rows: np.ndarray, t_rx: np.ndarray, t_sample: np.ndarray,
                       positions: np.ndarray, agents: list[int], now: float,
                       slack: np.ndarray | None = None) -> list[Breach]:
        """The vehicles `rows` whose newest samples (received at t_rx, taken
        at mission time t_sample, positions (M, 3) ENU) are new since the
        last check: their errors against the setpoints; a Breach for each
        vehicle above delta for the first time. Where a sample's time is
        uncertain (taken in [t_sample - slack, t_sample], off lockstep: the
        clock's live mapping), its error is the least over that interval: a
        breach is one no plausible time of the sample explains away."""
        if not self.armed or self._count < 2:
            return []
        new = t_rx > self._checked[rows]
        slack = np.zeros(len(rows)) if slack is None else np.asarray(slack, dtype=float)
        rows, t_rx, t_sample, positions, slack = (rows[new], t_rx[new], t_sample[new],
                                                  positions[new], slack[new])
        if not len(rows):
            return []
        self._checked[rows] = t_rx
        inside = t_sample >= self._t[self._order()[0]]
        rows, t_sample, positions, slack = rows[inside], t_sample[inside], positions[inside], \
            slack[inside]
        if not len(rows):
            return []
        self.checked_samples += len(rows)
        if slack.any():  # every time tried at once: (SLACK_STEPS + 1, M)
            steps = np.arange(SLACK_STEPS + 1)[:, None] / SLACK_STEPS
            times = (t_sample - slack * steps).ravel()
            m = len(rows)
            sp = self.setpoint_at(times, np.tile(rows, SLACK_STEPS + 1)).reshape(-1, m, 3)
            err = np.max(np.abs(positions - sp), axis=2).min(axis=0)
        else:
            err = np.max(np.abs(positions - self.setpoint_at(t_sample, rows)), axis=1)
        higher = err > self.worst[rows]
        self.worst[rows[higher]] = err[higher]
        self.worst_time[rows[higher]] = t_sample[higher]
        out = []
        for k in np.flatnonzero((err > self.delta_m) & ~self._flagged[rows]).tolist():
            i = int(rows[k])
            self._flagged[i] = True
            gap = self.tick_gap(float(t_sample[k]))
            text = f"agent {agents[i]} is {err[k]:.2f} m off its setpoint (delta {self.delta_m:g} m)"
            if gap > GAP_PERIODS * self.period_s:
                text += (f", after a {1000 * gap:.0f} ms gap in the bridge's own setpoints "
                         f"(period {1000 * self.period_s:.0f} ms): the bridge ran late")
            out.append(Breach("tracking", agents[i], float(t_sample[k]), now, float(err[k]),
                              text=text, tick_gap_s=gap))
        return out

    def add(self, breach: Breach) -> Breach:
        self.breaches.append(breach)
        return breach

    def summary(self) -> dict:
        first = self.breaches[0].record() if self.breaches else None
        k = int(np.argmax(self.worst)) if self.n else 0
        return {"breaches": [b.record() for b in self.breaches], "first_breach": first,
                "link_timeout_s": self.link_timeout_s,
                "monitored_samples": int(self.checked_samples),
                "max_setpoint_error_m": round(float(self.worst.max()), 4) if self.n else None,
                "max_setpoint_error_index": k}
