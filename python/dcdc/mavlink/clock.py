"""The bridge's clock: mission seconds that follow the vehicles' clock.

A vehicle's clock is not the ground station's. PX4 SITL's ran 1.7% slower
than the wall clock on a loaded machine; a simulator started with
``--speedup 10`` (ArduPilot) or ``PX4_SIM_SPEED_FACTOR=10`` (PX4) runs ten
times faster; a simulator in lockstep runs exactly as fast as its ground
station lets it. The bridge times everything — setpoint ticks, phase
durations, command timeouts, loss detection — in *mission seconds* from
:class:`MissionClock`, which runs at the vehicles' rate:

* **free** (the default): each vehicle's ``time_boot_ms`` is observed on
  arrival; its rate against the wall clock is the slope over a sliding
  window (``WINDOW_S``), and the mission clock runs at the median rate of
  the vehicles heard lately (1 before any is). The rate is re-estimated
  every ``UPDATE_S`` and the clock re-anchored, so it never jumps.
* **lockstep** (``dcdc-mavlink --lockstep``, with ``dcdc-sitl --lockstep``):
  the clock *is* the vehicles' time carried by their TIMESYNC requests; it
  never runs ahead of them, so the bridge ticks exactly where the simulator
  waits. If no request arrives for ``FALLBACK_S`` of wall time (the
  simulator gone), it runs on at the wall clock's rate so that timeouts
  still expire.

Telemetry is compared with the plan on the mission clock. Each vehicle's
samples ``(t_rx, t_vehicle)`` are mapped by :func:`map_to_mission`: the
lower envelope of arrival time against the vehicle's stamp (the least
delayed samples, per ``BIN_S`` of vehicle time), so network delay and a
clock that runs at another rate or drifts do not count as tracking error.
In lockstep the map is exact: mission = vehicle time + the clock's offset.
"""

from __future__ import annotations

import math
import statistics
import time
from collections import deque

import numpy as np

WINDOW_S = 3.0     # wall seconds of each vehicle's clock history for its rate
UPDATE_S = 0.25    # wall seconds between rate estimates
RATE_CHANGE = 0.05  # a new rate estimate this far off the last one restarts the live delays
LIVE_SLACK_S = 0.5  # wall s: how late a live sample may be, until its delays are known
LIVE_DELAYS = 5     # delays seen before their spread says how uncertain a sample's time is
MIN_SPAN_S = 0.5   # wall seconds of history before a vehicle's rate counts
STALE_S = 1.0      # a vehicle not heard for this long (wall) does not vote
FALLBACK_S = 5.0   # lockstep: wall seconds without the simulator before running on the wall clock
BIN_S = 2.0        # vehicle seconds per lower-envelope knot in map_to_mission


#: Entries of a vehicle's clock history at most: they are WINDOW_S long at
#: most and at least 0.05 s apart (observe).
_HISTORY = 64
_FEW = 8  # observe_many: fewer samples than this go one at a time


class MissionClock:
    """Mission seconds since :meth:`start`, at the vehicles' rate.

    ``rate`` is vehicle seconds per wall second (1 in real time, about K at
    ``--speedup K``). Call :meth:`observe` with every time-stamped sample
    (or :meth:`observe_many` with many that arrived together) and, in
    lockstep, :meth:`mark` with every TIMESYNC request's time. A vehicle is
    a key: a small integer (the bridge's vehicle index), so that every
    vehicle's clock history is a row of one array.
    """

    def __init__(self, lockstep: bool = False, grid_s: float = 0.0, wall=time.monotonic):
        self.lockstep = lockstep
        self.grid_s = grid_s  # lockstep: mission - vehicle time is a multiple of this
        self.wall = wall
        self.start()

    def start(self) -> None:
        self.rate = 1.0
        self._w0 = self.wall()
        self._m0 = 0.0
        # Each vehicle's clock history, a ring of (wall, vehicle time) entries:
        # row key, its `_count` newest ending at `_head` - 1.
        self._hist_wall = np.zeros((0, _HISTORY))
        self._hist_vehicle = np.zeros((0, _HISTORY))
        self._head = np.zeros(0, dtype=np.int64)
        self._count = np.zeros(0, dtype=np.int64)
        self._last_update = self._w0
        self._offset = None         # lockstep: mission = vehicle time + offset
        self._mark_vehicle = None
        self._mark_wall = None
        self._last = 0.0
        self._live: dict = {}       # key -> _Delays: its delays (mission - vehicle time) lately
        # ... and, for map_live_many, every key's count, least and greatest of them, as arrays
        self._delay_count = np.zeros(0, dtype=np.int64)
        self._delay_low = np.zeros(0)
        self._delay_high = np.zeros(0)

    def now(self) -> float:
        w = self.wall()
        if self.lockstep and self._offset is not None:
            t = self._mark_vehicle + self._offset
            stale = w - self._mark_wall - FALLBACK_S
            if stale > 0:
                t += stale * self.rate
        else:
            t = self._m0 + self.rate * (w - self._w0)
        self._last = t = max(t, self._last)  # never backwards
        return t

    @property
    def attached(self) -> bool:
        """Lockstep: the simulator's clock has been seen."""
        return self._offset is not None

    @property
    def stalled(self) -> bool:
        """Lockstep: no TIMESYNC request from the simulator for FALLBACK_S."""
        return self._offset is not None and self.wall() - self._mark_wall > FALLBACK_S

    def mark(self, t_vehicle_s: float) -> bool:
        """A lockstep simulator's TIMESYNC request at vehicle time t; returns
        True the first time (the clock is then the vehicles')."""
        first = self._offset is None
        if first or (self.stalled and t_vehicle_s + self._offset < self.now()):
            # First mark, or the first after a fallback ran the clock on: mission
            # time continues from now (never backwards, never frozen).
            offset = self.now() - t_vehicle_s
            if self.grid_s > 0:  # ticks on multiples of grid_s fall on the vehicles' grid too
                offset = math.ceil(offset / self.grid_s - 1e-9) * self.grid_s
            self._offset = offset if first else max(self._offset, offset)
        if self._mark_vehicle is None or t_vehicle_s > self._mark_vehicle:
            self._mark_vehicle = t_vehicle_s
        self._mark_wall = self.wall()
        return first

    def observe(self, key, t_vehicle_s: float, now: float | None = None,
                wall: float | None = None) -> None:
        """A sample stamped t_vehicle_s (the vehicle's clock) arrived now
        (`now` and `wall`: this clock's and the wall clock's reading then, if
        the caller has them)."""
        w = self.wall() if wall is None else wall
        if self._keeps_lag:
            self._lag(key, w, (self.now() if now is None else now) - t_vehicle_s)
        self._record_one(key, t_vehicle_s, w)
        if w - self._last_update >= UPDATE_S:
            self._update(w)

    @property
    def _keeps_lag(self) -> bool:
        """The delays map_live uses: not in lockstep once attached (it maps exactly, and
        stays attached)."""
        return not (self.lockstep and self._offset is not None)

    def _lag(self, key, w: float, lag_s: float) -> None:
        lag = self._live.get(key)
        if lag is None:
            lag = self._live[key] = _Delays()
        count, low, high = lag.add(w, lag_s)
        k = int(key)
        if k >= len(self._delay_count):
            self._grow(k + 1)
        self._delay_count[k], self._delay_low[k], self._delay_high[k] = count, low, high

    def _lag_many(self, keys: np.ndarray, w: float, lags: np.ndarray) -> None:
        """_lag of distinct keys (M,) int at one wall time, their arrays set at once."""
        live, got = self._live, []
        for key, lag_s in zip(keys.tolist(), lags.tolist()):
            lag = live.get(key)
            if lag is None:
                lag = live[key] = _Delays()
            got.append(lag.add(w, lag_s))
        if got:
            top = int(keys.max()) + 1
            if top > len(self._delay_count):
                self._grow(top)
            count, low, high = zip(*got)
            self._delay_count[keys], self._delay_low[keys], self._delay_high[keys] = count, low, high

    def observe_many(self, keys: np.ndarray, t_vehicle_s: np.ndarray, now: float | None = None,
                     wall: float | None = None) -> None:
        """observe() of samples that arrived together, in order (keys (M,)
        int, t_vehicle_s (M,)): the same clock. At one wall time only the
        first sample can find a rate update due, and vehicles do not share
        history: so each vehicle's first sample goes all at once (the very
        first alone when an update is due), its later ones after, in turn."""
        if not len(keys):
            return
        w = self.wall() if wall is None else wall
        now = self.now() if now is None else now
        keys = np.asarray(keys, dtype=np.int64)
        t = np.asarray(t_vehicle_s, dtype=float)
        if w - self._last_update >= UPDATE_S:
            self.observe(int(keys[0]), float(t[0]), now, w)
            keys, t = keys[1:], t[1:]
        if len(keys) < _FEW:  # (numpy's fixed cost is more than a few in turn)
            for key, tv in zip(keys.tolist(), t.tolist()):
                self.observe(key, tv, now, w)
            return
        once = np.zeros(len(keys), dtype=bool)  # each vehicle's first sample here
        once[np.unique(keys, return_index=True)[1]] = True
        if self._keeps_lag:
            self._lag_many(keys[once], w, now - t[once])
        self._record(keys[once], t[once], w)
        for r in np.flatnonzero(~once).tolist():
            self.observe(int(keys[r]), float(t[r]), now, w)

    def _grow(self, top: int) -> None:
        """Room for keys below top."""
        if top > len(self._head):
            more = top - len(self._head)
            self._hist_wall = np.vstack([self._hist_wall, np.zeros((more, _HISTORY))])
            self._hist_vehicle = np.vstack([self._hist_vehicle, np.zeros((more, _HISTORY))])
            self._head = np.r_[self._head, np.zeros(more, dtype=np.int64)]
            self._count = np.r_[self._count, np.zeros(more, dtype=np.int64)]
        if top > len(self._delay_count):
            more = top - len(self._delay_count)
            self._delay_count = np.r_[self._delay_count, np.zeros(more, dtype=np.int64)]
            self._delay_low = np.r_[self._delay_low, np.zeros(more)]
            self._delay_high = np.r_[self._delay_high, np.zeros(more)]

    def _record_one(self, key: int, t_vehicle_s: float, w: float) -> None:
        """The history part of observe(): vehicle key's clock read t_vehicle_s at wall time w."""
        self._grow(key + 1)
        head, count = int(self._head[key]), int(self._count[key])
        walls, stamps = self._hist_wall[key], self._hist_vehicle[key]
        newest = (head - 1) % _HISTORY
        if count and t_vehicle_s < stamps[newest] - 1.0:  # its clock went back: it rebooted
            count = 0
        if not count or w - walls[newest] >= 0.05:
            walls[head], stamps[head] = w, t_vehicle_s
            head, count = (head + 1) % _HISTORY, count + 1
        while w - walls[(head - count) % _HISTORY] > WINDOW_S:  # (never the newest: w - w = 0)
            count -= 1
        self._head[key], self._count[key] = head, count

    def _record(self, keys: np.ndarray, t_vehicle_s: np.ndarray, w: float) -> None:
        """_record_one for many distinct keys at once."""
        if not len(keys):
            return
        self._grow(int(keys.max()) + 1)
        head, count = self._head[keys], self._count[keys]
        newest = head - 1
        # (a vehicle's clock gone back more than a second: it rebooted, its history goes)
        count[(count > 0) & (t_vehicle_s < self._hist_vehicle[keys, newest] - 1.0)] = 0
        add = (count == 0) | (w - self._hist_wall[keys, newest] >= 0.05)
        k, at = keys[add], head[add]
        self._hist_wall[k, at] = w
        self._hist_vehicle[k, at] = t_vehicle_s[add]
        self._head[k] = (at + 1) % _HISTORY
        count[add] += 1
        head[add] += 1
        while True:  # entries older than the window go (the newest never: w - w = 0)
            old = w - self._hist_wall[keys, (head - count) % _HISTORY] > WINDOW_S
            if not old.any():
                break
            count[old] -= 1
        self._count[keys] = count

    def _update(self, w: float) -> None:
        self._last_update = w
        count = self._count
        newest = (self._head - 1) % _HISTORY
        oldest = (self._head - count) % _HISTORY
        rows = np.arange(len(count))
        w_new, w_old = self._hist_wall[rows, newest], self._hist_wall[rows, oldest]
        use = (count >= 2) & (w - w_new < STALE_S) & (w_new - w_old >= MIN_SPAN_S)
        if not use.any():
            return
        rates = ((self._hist_vehicle[rows, newest] - self._hist_vehicle[rows, oldest])[use]
                 / (w_new - w_old)[use])
        rate = min(1000.0, max(0.001, statistics.median(rates.tolist())))
        if not self.lockstep or self._offset is None:
            self._m0 = self._m0 + self.rate * (w - self._w0)
            self._w0 = w
        if abs(rate / self.rate - 1.0) > RATE_CHANGE:
            # The delays seen so far were on a clock of another rate: map_live
            # would place new samples by them, off by up to the window times the
            # change (seconds, at the first estimate of a 3x clock).
            self._live.clear()
            self._delay_count[:] = 0
        self.rate = rate

    def map_live(self, key, t_rx: float, t_vehicle: float) -> float:
        """One sample's mission time, now: exact in lockstep; otherwise its
        stamp plus the least delay seen from that vehicle lately (the live
        counterpart of map_samples' lower envelope)."""
        if self.lockstep and self._offset is not None:
            return t_vehicle + self._offset
        lag = self._live.get(key)
        return t_vehicle + lag.low[0][1] if lag else t_rx

    def map_live_many(self, keys: np.ndarray, t_rx: np.ndarray,
                      t_vehicle: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """map_live of many vehicles' samples at once, and how uncertain each
        is: (mission times (M,), slack (M,) s) — the sample was taken in
        [time - slack, time]. Exact in lockstep (slack 0); otherwise the
        spread of the delays map_live chose from, once there are LIVE_DELAYS
        of them; before, LIVE_SLACK_S of wall time at the clock's rate.
        Keys are the small integers of observe(); every vehicle's least and
        greatest delay are kept as they come (_Delays), so this is a few
        array operations however many vehicles there are."""
        t_vehicle = np.asarray(t_vehicle, dtype=float)
        if self.lockstep and self._offset is not None:
            t = t_vehicle + self._offset
            return t, np.zeros_like(t)
        keys = np.asarray(keys, dtype=np.int64)
        t_rx = np.broadcast_to(np.asarray(t_rx, dtype=float), t_vehicle.shape)
        unknown = LIVE_SLACK_S * self.rate
        known = keys < len(self._delay_count)
        count = np.zeros(len(keys), dtype=np.int64)
        low, high = np.zeros(len(keys)), np.zeros(len(keys))
        count[known] = self._delay_count[keys[known]]
        low[known], high[known] = self._delay_low[keys[known]], self._delay_high[keys[known]]
        heard = count > 0
        times = np.where(heard, t_vehicle + low, t_rx)
        slack = np.where(count >= LIVE_DELAYS, np.minimum(high - low, unknown), unknown)
        return times, slack

    def map_samples(self, t_rx: np.ndarray, t_vehicle: np.ndarray) -> np.ndarray:
        """Mission times of one vehicle's samples (arrival times t_rx on this
        clock, stamps t_vehicle on the vehicle's)."""
        if self.lockstep and self._offset is not None:
            return np.asarray(t_vehicle, dtype=float) + self._offset
        return map_to_mission(t_rx, t_vehicle)


class _Delays:
    """One vehicle's delays (mission - vehicle time) of the last WINDOW_S of
    wall time, as they come: their count, and their least and greatest by
    monotone queues (each delay enters and leaves each queue once), the
    same values as a scan of the window, in constant time a sample."""

    __slots__ = ("high", "low", "walls")

    def __init__(self):
        self.walls: deque = deque()  # every entry's wall time, oldest first
        self.low: deque = deque()    # (wall, delay), delays increasing: the least first
        self.high: deque = deque()   # (wall, delay), delays decreasing: the greatest first

    def add(self, w: float, delay: float) -> tuple[int, float, float]:
        """A delay seen at wall time w; drops what is older than WINDOW_S
        (never the newest); returns (count, least, greatest) of the window."""
        self.walls.append(w)
        while self.low and self.low[-1][1] >= delay:
            self.low.pop()
        self.low.append((w, delay))
        while self.high and self.high[-1][1] <= delay:
            self.high.pop()
        self.high.append((w, delay))
        while w - self.walls[0] > WINDOW_S:
            self.walls.popleft()
        for q in (self.low, self.high):
            while w - q[0][0] > WINDOW_S:
                q.popleft()
        return len(self.walls), self.low[0][1], self.high[0][1]

    def __len__(self) -> int:
        return len(self.walls)


def map_to_mission(t_rx, t_vehicle, bin_s: float = BIN_S) -> np.ndarray:
    """Place samples stamped on a vehicle's clock on the receiver's clock.

    A sample cannot arrive before it was sent, so the earliest arrivals
    bound the clocks' relation: the slope of arrival against stamp (least
    squares) detrends, then in each ``bin_s`` of vehicle time the sample
    with the smallest detrended delay is a knot; the map is the
    piecewise-linear line through the knots (extended with the slope).
    A rate difference or drift between the clocks is followed; the delay of
    the fastest sample in each bin is all that remains (sub-millisecond on
    loopback)."""
    t_rx = np.asarray(t_rx, dtype=float)
    tv = np.asarray(t_vehicle, dtype=float)
    if len(tv) == 0:
        return tv.copy()
    span = tv[-1] - tv[0]
    slope = 1.0
    if len(tv) >= 3 and span > 0.5:
        slope = float(np.polyfit(tv - tv[0], t_rx - t_rx[0], 1)[0])
        if not math.isfinite(slope) or slope <= 0:
            slope = 1.0
    delay = t_rx - slope * tv
    bins = np.floor((tv - tv[0]) / bin_s).astype(int)
    knots_v, knots_r = [], []
    for b in np.unique(bins):
        idx = np.nonzero(bins == b)[0]
        k = idx[np.argmin(delay[idx])]
        knots_v.append(tv[k])
        knots_r.append(slope * tv[k] + delay[k])
    kv, kr = np.array(knots_v), np.array(knots_r)
    out = np.interp(tv, kv, kr)
    out = np.where(tv < kv[0], kr[0] + slope * (tv - kv[0]), out)
    return np.where(tv > kv[-1], kr[-1] + slope * (tv - kv[-1]), out)
