"""The tracking error a flight will have, predicted before it as an upper
confidence bound, and the retiming that brings it under delta.

One flight. The prediction flies what the bridge watches against delta
(dcdc.mavlink.assurance: every tick from the end of the take-off to the
landing) as the bridge flies it (docs/mavlink.md): every vehicle of the
scenario's profile (dcdc.profiles) in a :class:`dcdc._core.VehicleBank`, at
rest where that stretch begins, commanded by position / velocity /
acceleration setpoints at the bridge's rate (50 Hz), held between them
(``VehicleBank.track``: the ticks in C++). The stretch (:class:`Watched`) is
a mission's transits, lead-in, plan and lead-out (:func:`watched` of a
mission), or, before there is a mission, the plan's own part of it: the
lead-in from rest, the plan, the lead-out to rest. Its tracking error is
the monitor's: the largest per-axis distance between position and the
setpoint, over every vehicle and tick (``skip_s`` leaves out the plan's
first seconds, as the flight summary's plan-phase figure does; 0 by
default, as the monitor does), with each phase's largest beside it.
:func:`predict_flight` is that flight with the profile's own seeds: the
*point estimate*, one sample of a random number.

The bound. What is random in that flight is drawn again for each of n
flights of the whole team (:func:`random_sources` names it: the px4
profile's estimator error, EST_VEL_* / EST_POS_*, one stream per vehicle and
draw; draw d's vehicle j draws from stream d N + j of EST_SEED, so draw 0 is
the point estimate). Wind and gusts and the sensors' noise as such are
neither in the bank nor in a scenario, so they are not drawn
(:data:`NOT_DRAWN`). Of the n per-flight maxima, the order statistic that
bounds their ``quantile`` (default the p99) from above with ``confidence``
(default 95%) is taken (dcdc.confidence: distribution-free; the 95% bound
of the p99 needs n >= 299 flights and is their largest). A profile with
nothing random flies once: its one flight is its distribution.

The margin. The bound is the model's; how far real flights exceeded it on
the logs the profile was calibrated on and held-out ones is the profile's
``model_margin`` (dcdc.profiles.MODEL_MARGINS, bench/margin_bench.py). The
prediction is

    predicted_m = max(bound, point) x (1 + model_margin),

the number ``--retime auto``, the refusal to fly and the summary use. A
profile with no margin measured says so, and its prediction is the bound.

The flights. Draws are flown as banks of many teams at once (one bank of
``draws_per_bank`` teams per task); the tasks run one after another in
this process (each bank steps its vehicles on every thread of the core,
dcdc.threads; ``workers`` > 1 runs that many banks at once on Python
threads, the bank releasing the GIL while it steps) or on a Dask cluster (:class:`DaskPool`, a client injected by the
caller). A vehicle's flight does not depend on the bank it is in, so the
bound is the same however the draws are split. Asked whether the
prediction is within delta (``within_m``), the banks stop as soon as more
draws are above it than the bound allows; the prediction is then a lower
bound (``complete`` False), which is all the answer needs.

:func:`retime_factor` searches the smallest retiming factor K (the plan
flown K times slower, dcdc.retime) whose prediction is within delta
(dcdc.retime.smallest_factor: K doubles until it is, then bisects to
``resolution``).
"""
from __future__ import annotations

import math
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, replace
from typing import Any, Callable, Sequence

import numpy as np

from . import _core
from .confidence import binomial_cdf, bound_rank, min_draws, quantile_upper_bound
from .plan import Plan
from .profiles import Profile, profile as make_profile
from .retime import retime, smallest_factor

SETTLE_S = 3.0   # hover before the lead-in (the autopilots' integrators settle)
CHUNK = 500      # setpoint ticks evaluated at once
STALL_GAIN = 0.05  # retime_factor stops when two doublings take less than this off the error
QUANTILE, CONFIDENCE = 0.99, 0.95
SCREEN = (0.9, 0.9)  # BoundOptions.screen: the quantile and confidence of a screening bound
# demanding_agents: the agents a screen of a large team flies, per measure of demand
DEMANDING_PER_MEASURE = 256
DRAWS_PER_BANK = 32  # teams per bank (a task): 512 vehicles of a 16-agent team

#: What is random in a real flight but not drawn by the prediction.
NOT_DRAWN = ("wind and gusts (the scenario has no wind; the bank has none)",
             "sensor noise as such (only its effect on the estimate, the estimator error, is modelled)")


@dataclass(frozen=True)
class BoundOptions:
    """How the prediction's bound is drawn (``dcdc run --draws/--quantile/
    --confidence/--workers``)."""

    quantile: float = QUANTILE          # the quantile of the per-flight maximum that is bounded, (0, 1)
    confidence: float = CONFIDENCE      # the confidence of its upper bound, (0, 1)
    draws: int | None = None            # flights drawn (the point estimate's among them); None: the fewest
    workers: int | None = None          # Python threads flying banks at once; None: one (each bank uses the core's threads)
    draws_per_bank: int = DRAWS_PER_BANK  # teams flown in one bank (one task)

    def problem(self) -> str:
        """Empty when valid, else what is wrong, naming the option and value."""
        if not (isinstance(self.quantile, (int, float)) and 0.0 < self.quantile < 1.0):
            return f"--quantile {self.quantile!r}: must be in (0, 1)"
        if not (isinstance(self.confidence, (int, float)) and 0.0 < self.confidence < 1.0):
            return f"--confidence {self.confidence!r}: must be in (0, 1)"
        if self.draws is not None:
            if not (isinstance(self.draws, int) and self.draws >= 1):
                return f"--draws {self.draws!r}: must be a positive integer"
            need = min_draws(self.quantile, self.confidence)
            if self.draws < need:
                return (f"--draws {self.draws}: too few for a {100 * self.confidence:g}% upper bound of the "
                        f"p{100 * self.quantile:g} of the tracking error; it needs at least {need} "
                        f"(or a lower --quantile / --confidence)")
        if self.workers is not None and not (isinstance(self.workers, int) and self.workers >= 1):
            return f"--workers {self.workers!r}: must be a positive integer"
        if not (isinstance(self.draws_per_bank, int) and self.draws_per_bank >= 1):
            return f"draws_per_bank {self.draws_per_bank!r}: must be a positive integer"
        return ""

    def count(self) -> int:
        """The number of flights: `draws`, or the fewest the bound needs."""
        return self.draws if self.draws is not None else min_draws(self.quantile, self.confidence)

    def screen(self) -> "BoundOptions":
        """A cheaper bound for screening (dcdc run's retiming search, which
        the mission's full bound then confirms): the SCREEN quantile and
        confidence, or these options' where they are lower, in the fewest
        flights (22 for the 90% bound of the p90, against 299)."""
        return replace(self, quantile=min(self.quantile, SCREEN[0]), confidence=min(self.confidence, SCREEN[1]),
                       draws=None)


def random_sources(vehicle: Profile) -> list[str]:
    """What the profile's flight draws at random (empty: it is deterministic)."""
    if vehicle.px4 is not None:
        p = vehicle.px4
        if max(p.EST_VEL_NOISE_XY, p.EST_VEL_NOISE_Z, p.EST_POS_NOISE_XY, p.EST_POS_NOISE_Z) > 0:
            return [f"estimator error (EST_VEL_NOISE_XY {p.EST_VEL_NOISE_XY:g} m/s, EST_VEL_NOISE_Z "
                    f"{p.EST_VEL_NOISE_Z:g} m/s, EST_POS_NOISE_XY {p.EST_POS_NOISE_XY:g} m, EST_POS_NOISE_Z "
                    f"{p.EST_POS_NOISE_Z:g} m; EST_SEED {p.EST_SEED:g}, one stream per vehicle and draw)"]
    return []


# ---------------------------------------------------------------- flights

class Stop:
    """Shared by the banks of one bound: they stop when more than `allowed`
    draws are above `above_m` (the answer "above" is then known), or when
    `cancel()` is called (Ctrl-C)."""

    def __init__(self, above_m: float | None = None, allowed: int | None = None):
        self.above_m, self.allowed = above_m, allowed
        self.count = 0
        self._lock = threading.Lock()
        self.event = threading.Event()

    def add(self, k: int) -> None:
        with self._lock:
            self.count += k
            if self.allowed is not None and self.count > self.allowed:
                self.event.set()

    def cancel(self) -> None:
        self.event.set()


@dataclass(frozen=True)
class Watched:
    """What the prediction flies and counts: the stretch of the flight the
    bridge watches against delta (dcdc.mavlink.assurance: every tick from
    the end of the take-off to the landing), as `legs` on one clock
    (dcdc.mission.timeline), from rest at `begin_s` to `end_s`; `what` says
    which stretch it is in words."""

    legs: tuple
    begin_s: float
    end_s: float
    what: str

    @property
    def phases(self) -> list[tuple[str, float, float]]:
        """(name, start, end) of each phase inside [begin_s, end_s], in order."""
        from .mission.timeline import phase_spans

        return phase_spans(list(self.legs), self.begin_s, self.end_s)


def watched(plan: Plan, mission: Any = None, lead_accel_ms2: float = 2.0) -> Watched:
    """The watched stretch of `mission` (dcdc.mission.Mission): from the end
    of its take-off to the start of its landing, transits included. Without
    a mission, the plan's own part of any mission: its lead-in from rest
    (the bridge's), the plan and its lead-out to rest, on the plan's clock
    (the lead-in ends at t0)."""
    from .mission.build import core_legs, plan_core

    if mission is None:
        pieces = plan_core(plan, lead_accel_ms2)
        legs = core_legs(plan, pieces, plan.t0 - pieces["lead_in_s"])
        return Watched(tuple(legs), legs[0].t_start_s, legs[-1].t_end_s,
                       "the lead-in, the plan and the lead-out")
    phases = {name: (a, b) for name, a, b in reversed(mission.phases)}  # each name's first
    begin, end = phases["takeoff"][1], phases["landing"][0]
    legs = tuple(leg for leg in mission.legs if leg.t_end_s > begin and leg.t_start_s < end)
    return Watched(legs, begin, end, "the mission from the end of its take-off to its landing")


def demanding_agents(plan: Plan, per_measure: int = DEMANDING_PER_MEASURE, watch: Watched | None = None,
                     rate_hz: float = 10.0) -> np.ndarray:
    """(K,) sorted indices into the plan's agents: the `per_measure` agents
    whose setpoints over `watch` (default the plan's lead-in, plan and
    lead-out) reach the highest peak speed, the highest peak acceleration,
    and the highest peak jerk (finite differences of the acceleration at
    `rate_hz`): at most 3 x per_measure, all of them for a small team. What
    a screen of a large team flies (dcdc run's predict stage); a bound that
    decides flies every agent."""
    from .mission.timeline import legs_derivative

    n = len(plan.agent_ids)
    if 3 * per_measure >= n:
        return np.arange(n)
    watch = watch or watched(plan)
    t = np.linspace(watch.begin_s, watch.end_s, max(3, int(math.ceil((watch.end_s - watch.begin_s) * rate_hz)) + 1))
    legs = list(watch.legs)
    speed = np.linalg.norm(legs_derivative(plan, legs, t, 1), axis=2).max(axis=0)
    acc = legs_derivative(plan, legs, t, 2)
    accel = np.linalg.norm(acc, axis=2).max(axis=0)
    jerk = (np.linalg.norm(np.diff(acc, axis=0), axis=2) / np.diff(t)[:, None]).max(axis=0)
    chosen = set()
    for measure in (speed, accel, jerk):
        chosen.update(np.argsort(-measure, kind="stable")[:per_measure].tolist())
    return np.array(sorted(chosen), dtype=int)


def fly_draws(plan: Plan, vehicle: Profile, draws: Sequence[int], setpoint_hz: float = 50.0,
              physics_hz: float = 500.0, skip_s: float = 0.0, lead_accel_ms2: float = 2.0,
              progress: Callable[[float, float], Any] | None = None,
              stop: Stop | None = None, agents: Sequence[int] | None = None,
              watch: Watched | None = None) -> dict[str, Any]:
    """Fly one copy of the team for each draw number in `draws`, all in one
    bank (draw d's vehicle j on estimator stream d N + j), as the bridge
    flies (module doc): from rest at the start of `watch` (default: the
    plan's lead-in, plan and lead-out, :func:`watched`), every setpoint tick
    of it counted but the plan's first `skip_s`. Returns per draw (arrays
    over `draws`): max_m (D,) the largest tracking error, agent (D,) its
    vehicle index, time_s (D,) (the watched clock's) and phase (D,) of it,
    agent_max_m (D, N), phase_max_m {phase: (D,)}, tilt_max_rad (D,),
    limited (D,) ticks x vehicles at the tilt limit; and counted (ticks
    counted), complete (False when `stop` ended it: max_m are then lower
    bounds), vehicle_steps. With `agents` (indices into the plan's agents),
    only those vehicles fly, each on the estimator stream it has in the
    whole team's flight, so their errors are the whole team's for them
    (vehicles do not interact): a real flight of a few of the plan's
    agents, predicted at their cost (N is then theirs)."""
    from .mission.timeline import legs_derivative

    draws = [int(d) for d in draws]
    team = len(plan.agent_ids)
    sel = np.arange(team) if agents is None else np.asarray(agents, dtype=int)
    n, count = len(sel), len(draws)
    watch = watch or watched(plan, None, lead_accel_ms2)
    legs = list(watch.legs)

    def setpoints(t: np.ndarray) -> tuple[np.ndarray, ...]:
        return tuple(legs_derivative(plan, legs, t, order)[:, sel] for order in (0, 1, 2))

    bank = _core.VehicleBank(n * count, rate_hz=physics_hz, ground_z=None, **vehicle.bank_kwargs())
    first = setpoints(np.array([watch.begin_s]))[0][0]
    bank.set_positions(np.tile(first, (count, 1)))
    for slot, draw in enumerate(draws):
        for j, agent in enumerate(sel.tolist()):
            if slot * n + j != draw * team + agent:  # (the bank seeds vehicle i with stream i)
                bank.seed_estimator(slot * n + j, draw * team + agent)
    bank.set_armed(np.ones(n * count, dtype=bool))
    dt = 1.0 / setpoint_hz
    zeros = np.zeros((n * count, 3))
    bank.set_setpoints(np.tile(first, (count, 1)), zeros, zeros, np.zeros(n * count))
    bank.step(SETTLE_S)
    # Every setpoint tick from the start; the last at the end.
    span = watch.end_s - watch.begin_s
    ticks = np.minimum(watch.begin_s + np.arange(int(math.floor(span / dt + 1e-9)) + 1) * dt, watch.end_s)
    phases = watch.phases
    # Each tick's phase: the phase whose start it has passed (a tick on a boundary is the later one's).
    tick_phase = np.clip(np.searchsorted([a for _, a, _ in phases], ticks, side="right") - 1, 0, len(phases) - 1)
    counted_tick = np.ones(ticks.size, dtype=bool)
    for k, (name, a, b) in enumerate(phases):
        if name == "plan":
            counted_tick &= ~((tick_phase == k) & (ticks < a + min(skip_s, 0.5 * (b - a)) - 1e-9))
    tilt_limit = math.radians(vehicle.tilt_max_deg) - 1e-6
    # Per phase and vehicle of the bank: its largest error so far and the tick of its first.
    vehicle_max = np.zeros((len(phases), n * count))
    vehicle_tick = np.full((len(phases), n * count), -1)
    tilt_max = np.zeros(n * count)
    limited = np.zeros(n * count, dtype=np.int64)
    above = np.zeros(count, dtype=bool)
    complete, steps = True, 0
    # Chunks of at most CHUNK ticks, none across a phase's start.
    cuts = sorted(set(range(0, ticks.size, CHUNK)) | set(np.flatnonzero(np.diff(tick_phase)) + 1) | {ticks.size})
    for c, c_end in zip(cuts[:-1], cuts[1:]):
        t, mask, k = ticks[c:c_end], counted_tick[c:c_end], int(tick_phase[c])
        pos, vel, acc = setpoints(t)
        flown = bank.track(pos, vel, acc, dt, mask, tilt_limit)
        steps += flown["steps"]
        _merge(vehicle_max[k], vehicle_tick[k], flown["max_error_m"],
               np.where(flown["max_tick"] >= 0, flown["max_tick"] + c, -1))
        np.maximum(tilt_max, flown["tilt_max_rad"], out=tilt_max)
        limited += flown["limited_ticks"]
        if stop is not None and stop.above_m is not None:
            so_far = vehicle_max.max(axis=0).reshape(count, n).max(axis=1)
            crossed = ~above & ~(so_far <= stop.above_m)
            if crossed.any():
                above |= crossed
                stop.add(int(np.count_nonzero(crossed)))
        if progress is not None:
            progress(float(t[-1]), watch.end_s)
        if stop is not None and stop.event.is_set():
            complete = False
            break
    overall, overall_tick = vehicle_max[0].copy(), vehicle_tick[0].copy()
    for k in range(1, len(phases)):
        _merge(overall, overall_tick, vehicle_max[k], vehicle_tick[k])
    worst, worst_agent, worst_tick = _per_draw(overall.reshape(count, n), overall_tick.reshape(count, n))
    at = np.maximum(worst_tick, 0)
    phase_max = {}
    for k, (name, _, _) in enumerate(phases):
        per = _per_draw(vehicle_max[k].reshape(count, n), vehicle_tick[k].reshape(count, n))[0]
        phase_max[name] = np.maximum(phase_max.get(name, per), per)
    return {"draws": draws, "max_m": worst, "agent": worst_agent,
            "time_s": np.where(worst_tick >= 0, ticks[at], watch.begin_s),
            "phase": [phases[int(tick_phase[i])][0] for i in at],
            "agent_max_m": overall.reshape(count, n), "phase_max_m": phase_max,
            "tilt_max_rad": tilt_max.reshape(count, n).max(axis=1),
            "limited": limited.reshape(count, n).sum(axis=1), "counted": int(np.count_nonzero(counted_tick)),
            "complete": complete, "vehicle_steps": steps * n * count, "watched": watch.what}


def _merge(worst: np.ndarray, tick: np.ndarray, new: np.ndarray, new_tick: np.ndarray) -> None:
    """Each vehicle's largest error and the tick of its first, over two
    stretches of ticks (the later one `new`; a NaN, a diverged vehicle, is
    kept from its first tick), in place."""
    counted = new_tick >= 0
    later = counted & (tick < 0) | counted & ~np.isnan(worst) & (np.isnan(new) | (new > worst))
    worst[later], tick[later] = new[later], new_tick[later]


def _per_draw(worst: np.ndarray, tick: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per draw (rows of (D, N)): the largest of its vehicles' errors (NaN
    first), the vehicle that reached it first (the lowest index among
    those at one tick) and that tick (-1: none counted)."""
    key = np.where(np.isnan(worst), np.inf, worst)
    top = key.max(axis=1, keepdims=True)
    at_top = (key == top) & (tick >= 0)
    first = np.where(at_top, tick, np.iinfo(np.int64).max)
    agent = np.argmin(first, axis=1)  # argmin: the lowest index among ties
    rows = np.arange(len(worst))
    return worst[rows, agent], agent, np.where(at_top.any(axis=1), tick[rows, agent], -1)


def predict_flight(plan: Plan, vehicle: Profile | None = None, setpoint_hz: float = 50.0,
                   physics_hz: float = 500.0, skip_s: float = 0.0, lead_accel_ms2: float = 2.0,
                   progress: Callable[[float, float], Any] | None = None,
                   watch: Watched | None = None, agents: Sequence[int] | None = None) -> dict[str, Any]:
    """Fly `plan` (its `watch`ed stretch, default the plan's lead-in, plan
    and lead-out) on `vehicle` (default: its scenario's profile) as the
    bridge will, with the profile's own seeds (draw 0): the point estimate
    of the tracking error, where and in which phase it peaks, and each
    phase's largest. `agents`: only those (indices into the plan's agents)
    fly, as in fly_draws; ``agents_flown`` says how many did."""
    vehicle = vehicle or plan.scenario.profile()
    ids = np.array(plan.agent_ids)
    if agents is not None:
        ids = ids[np.asarray(agents, dtype=int)]
    started = time.monotonic()
    flown = fly_draws(plan, vehicle, [0], setpoint_hz, physics_hz, skip_s, lead_accel_ms2, progress, watch=watch,
                      agents=agents)
    a = int(flown["agent"][0])
    return {"profile": vehicle.name, "controller": vehicle.controller,
            "max_tracking_error_m": float(flown["max_m"][0]), "max_tracking_error_agent": int(ids[a]),
            "max_tracking_error_time_s": float(flown["time_s"][0]),
            "max_tracking_error_phase": flown["phase"][0], "watched": flown["watched"],
            "phase_max_tracking_error_m": {k: float(v[0]) for k, v in flown["phase_max_m"].items()},
            "skip_s": skip_s,
            "agent_max_tracking_error_m": {int(i): float(e) for i, e in zip(ids, flown["agent_max_m"][0])},
            "max_tilt_setpoint_deg": math.degrees(float(flown["tilt_max_rad"][0])),
            "tilt_limited_fraction": int(flown["limited"][0]) / max(1, flown["counted"] * ids.size),
            "duration_s": plan.tf - plan.t0, "time_scale": plan.time_scale,
            "setpoint_hz": setpoint_hz, "physics_hz": physics_hz,
            "agents_flown": int(ids.size), "agents": len(plan.agent_ids),
            "seconds": time.monotonic() - started}


# ---------------------------------------------------------------- where draws fly

@dataclass
class Task:
    """One bank of draws: what fly_draws needs."""

    plan: Plan
    vehicle: Profile
    draws: list[int]
    flight: dict[str, Any]   # fly_draws' keyword options (rates, skip_s, lead_accel_ms2)
    stop: Stop


class LocalPool:
    """Banks flown on `workers` threads of this process (default one: each
    bank steps its vehicles on every thread of the core, dcdc.threads, and
    releases the GIL while it steps)."""

    def __init__(self, workers: int | None = None):
        self.workers = workers or 1
        self.label = f"{self.workers} thread{'s' if self.workers != 1 else ''} of this process"

    def run(self, tasks: list[Task], progress: Callable[[float, float], Any] | None = None,
            done: Callable[[int], Any] | None = None) -> list[dict[str, Any]]:
        if self.workers == 1 or len(tasks) == 1:
            out = []
            for k, task in enumerate(tasks):
                out.append(fly_draws(task.plan, task.vehicle, task.draws, progress=progress if k == 0 else None,
                                     stop=task.stop, **task.flight))
                if done:
                    done(len(task.draws))
            return out
        with ThreadPoolExecutor(max_workers=self.workers, thread_name_prefix="dcdc-draws") as pool:
            futures = [pool.submit(fly_draws, t.plan, t.vehicle, t.draws, progress=progress if k == 0 else None,
                                   stop=t.stop, **t.flight) for k, t in enumerate(tasks)]
            try:
                out = []
                for future, task in zip(futures, tasks):
                    out.append(future.result())
                    if done:
                        done(len(task.draws))
                return out
            except BaseException:  # Ctrl-C: the banks still flying stop at their next chunk
                for task in tasks:
                    task.stop.cancel()
                for future in futures:
                    future.cancel()
                raise


def fly_task(payload: dict[str, Any]) -> dict[str, Any]:
    """A Dask worker's task: fly_draws on the plan and profile of `payload`
    (scenario TOML, params, profile name and overrides, draws, flight
    options, above_m and allowed of its own Stop)."""
    from .scenario import load_scenario_text

    _core.set_threads(1)  # a Dask worker runs one task per thread: the bank's loops stay on it
    plan = Plan(load_scenario_text(payload["scenario"], "prediction plan"), np.asarray(payload["params"]))
    vehicle = make_profile(payload["profile"], payload["overrides"])
    out = fly_draws(plan, vehicle, payload["draws"], stop=Stop(payload["above_m"], payload["allowed"]),
                    **payload["flight"])
    return out


class DaskPool:
    """Banks flown as tasks on a dask.distributed `client` (injected: the
    caller opens and closes it, e.g. dcdc.campaign's cluster for ``dcdc run
    --scheduler``). Each task carries its plan as the scenario's TOML and
    the weights, and stops on its own draws only."""

    def __init__(self, client: Any, label: str | None = None):
        self.client = client
        self.label = label or f"Dask at {getattr(client.scheduler, 'address', 'the given client')}"

    def run(self, tasks: list[Task], progress=None, done=None) -> list[dict[str, Any]]:
        from dask.distributed import as_completed

        payloads = [{"scenario": t.plan.scenario.to_toml(), "params": np.asarray(t.plan.params).tolist(),
                     "profile": t.vehicle.name, "overrides": dict(t.vehicle.overrides), "draws": t.draws,
                     "flight": t.flight, "above_m": t.stop.above_m, "allowed": t.stop.allowed}
                    for t in tasks]
        futures = [self.client.submit(fly_task, p, pure=False) for p in payloads]
        index = {f.key: k for k, f in enumerate(futures)}
        out: list[dict[str, Any] | None] = [None] * len(futures)
        try:
            for future in as_completed(futures):
                k = index[future.key]
                out[k] = future.result()
                if done:
                    done(len(tasks[k].draws))
        finally:
            for f in futures:
                f.cancel()
        return out  # type: ignore[return-value]


# ---------------------------------------------------------------- the bound

def predict_bound(plan: Plan, vehicle: Profile | None = None, options: BoundOptions | None = None,
                  pool: Any = None, within_m: float | None = None,
                  progress: Callable[[float, float], Any] | None = None,
                  draws_done: Callable[[int, int], Any] | None = None,
                  point: dict[str, Any] | None = None, **flight) -> dict[str, Any]:
    """The prediction of `plan`'s tracking error on `vehicle` as an upper
    confidence bound with the profile's model margin (module doc).

    options: the quantile, confidence and number of draws (BoundOptions;
      ValueError naming the option when invalid or too few draws).
    pool: where the banks fly (LocalPool by default, or a DaskPool).
    within_m: only whether the prediction is within this many metres is
      wanted: flights stop once it is known to be above (``complete``
      False, ``predicted_m`` then a lower bound of the full answer).
    progress(t, tf): the point flight's and one bank's simulated time.
    draws_done(done, total): after each bank.
    point: the point flight already flown (predict_flight's record).
    flight: predict_flight's options (setpoint_hz, physics_hz, skip_s, lead_accel_ms2,
      watch: the stretch flown, default the plan's lead-in, plan and lead-out).

    Returns predicted_m (the bound with the margin), point_m (the point
    estimate), simulated_bound_m (the bound without it), quantile,
    confidence, draws (flights flown, the point's among them), draws_planned,
    rank (the order statistic, of draws_planned), coverage (its exact
    confidence), margin (None: not measured) and margin_source, random (what
    was drawn) and not_drawn, complete, phase_predicted_m (each phase's
    bound with the margin, the same order statistic of that phase's
    maxima), watched (the stretch in words), draw_max_m (every flight's
    maximum, draw order), point (the point flight's record), pool, seconds."""
    options = options or BoundOptions()
    problem = options.problem()
    if problem:
        raise ValueError(problem)
    vehicle = vehicle or plan.scenario.profile()
    started = time.monotonic()
    point = point or predict_flight(plan, vehicle, progress=progress, **flight)
    point_m = point["max_tracking_error_m"]
    random = random_sources(vehicle)
    margin = vehicle.model_margin
    scale = 1.0 + (margin or 0.0)
    q, c = options.quantile, options.confidence
    record: dict[str, Any] = {"quantile": q, "confidence": c, "margin": margin,
                              "margin_source": vehicle.margin_source, "random": random,
                              "not_drawn": list(NOT_DRAWN), "point_m": point_m, "point": point}
    values = [point_m]
    phase_values = {k: [v] for k, v in point["phase_max_tracking_error_m"].items()}
    label = None
    if not random:
        # Nothing random: the one flight is the distribution, any quantile is its value.
        record.update(draws_planned=1, rank=1, coverage=1.0, complete=True,
                      deterministic=True)
    else:
        n = options.count()
        rank = bound_rank(n, q, c)
        record.update(draws_planned=n, rank=rank, coverage=binomial_cdf(rank - 1, n, q), deterministic=False)
        allowed = n - rank  # draws that may lie above the bound
        above_m = None if within_m is None else within_m / scale
        if above_m is not None and not point_m <= above_m and allowed == 0:
            record["complete"] = False  # the point alone already puts the bound above
        else:
            stop = Stop(above_m, None if above_m is None else allowed)
            if above_m is not None and not point_m <= above_m:
                stop.add(1)
            pool = pool or LocalPool(options.workers)
            label = pool.label
            per = options.draws_per_bank
            tasks = [Task(plan, vehicle, list(range(s, min(s + per, n))), dict(flight), stop)
                     for s in range(1, n, per)]
            done = [1]

            def bank_done(k: int) -> None:
                done[0] += k
                if draws_done:
                    draws_done(done[0], n)

            flown = pool.run(tasks, progress=progress, done=bank_done)
            for f in flown:
                values.extend(float(v) for v in f["max_m"])
                for k, v in f["phase_max_m"].items():
                    phase_values.setdefault(k, []).extend(float(x) for x in v)
            record["complete"] = all(f["complete"] for f in flown) and not stop.event.is_set()
            record["vehicle_steps"] = int(sum(f["vehicle_steps"] for f in flown))
    record["draws"] = len(values)
    bound = _order_bound(values, record, q, c, point_m)
    # Each phase's the same way: the bound of its own maxima (they peak in different flights).
    phases = {k: _order_bound(v, record, q, c, point["phase_max_tracking_error_m"][k]) * scale
              for k, v in phase_values.items()}
    record.update(simulated_bound_m=bound, predicted_m=bound * scale, phase_predicted_m=phases,
                  draw_max_m=values, pool=label, watched=point["watched"], seconds=time.monotonic() - started)
    return record


def _order_bound(values: list[float], record: dict[str, Any], q: float, c: float, point_m: float) -> float:
    """The bound of per-flight maxima `values` (predict_bound's record says
    whether they are all the planned flights and random), not below the
    point estimate."""
    if record["complete"] and not record["deterministic"]:
        bound = quantile_upper_bound(values, q, c)["bound"]
    else:
        # Deterministic: the value. Stopped early: the rank-th of the flights'
        # maxima so far (each a lower bound of its flight's), a lower bound.
        ordered = sorted(math.inf if math.isnan(v) else v for v in values)
        bound = ordered[min(record["rank"], len(ordered)) - 1]
    return math.inf if math.isnan(bound) else max(bound, point_m)


def bound_words(record: dict[str, Any]) -> str:
    """How the prediction was made, in one phrase: "the 95% upper bound of
    the p99 over 299 flights (x 1.2 model margin)"."""
    q, c = record["quantile"], record["confidence"]
    if record["deterministic"]:
        what = "one flight (nothing random in this profile's simulation)"
    elif not record["complete"]:
        what = (f"at least: stopped once above, after {record['draws']} of {record['draws_planned']} "
                f"flights for the {100 * c:g}% bound of the p{100 * q:g}")
    else:
        which = ("their largest" if record["rank"] == record["draws"]
                 else f"the {record['draws'] - record['rank'] + 1}th largest")
        what = f"the {100 * c:g}% upper bound of the p{100 * q:g} over {record['draws']} flights ({which})"
    margin = record["margin"]
    return what + ("; model margin not measured for this profile" if margin is None
                   else f", times 1 + {margin:g} model margin")


# ---------------------------------------------------------------- retiming

def retime_factor(plan: Plan, delta_m: float | None = None, vehicle: Profile | None = None,
                  max_factor: float = 64.0, resolution: float = 0.02,
                  echo: Callable[[str], Any] | None = None, options: BoundOptions | None = None,
                  pool: Any = None, known: dict[float, dict[str, Any]] | None = None,
                  **predict_options) -> dict[str, Any]:
    """The smallest factor K (to `resolution`, relative) whose retimed plan's
    prediction (predict_bound, with its margin) is within delta (default:
    the scenario's). Returns {"factor", "predicted_m", "tries": [(K,
    predicted m), ...], "points": [(K, point estimate m)], "records": {K:
    predict_bound's record}}; factor None when even `max_factor` is not
    enough or slowing down stops helping (its point estimate falls by less
    than STALL_GAIN over two doublings). `known`: records already made, by K."""
    delta = plan.scenario.delta_m if delta_m is None else delta_m
    vehicle = vehicle or plan.scenario.profile()
    tries: list[tuple[float, float]] = []
    points: list[tuple[float, float]] = []
    records: dict[float, dict[str, Any]] = {}
    known = dict(known or {})

    def within(k: float) -> bool:
        record = known.get(k) or predict_bound(retime(plan, k) if k != 1.0 else plan, vehicle, options, pool,
                                               within_m=delta, **predict_options)
        records[k] = record
        tries.append((k, record["predicted_m"]))
        points.append((k, record["point_m"]))
        if echo:
            echo(f"  x{k:.3g} ({(plan.tf - plan.t0) * k:.1f} s): predicted "
                 f"{'>= ' if not record['complete'] else ''}{record['predicted_m']:.3f} m "
                 f"(point {record['point_m']:.3f} m, {record['draws']} flight{'s' if record['draws'] != 1 else ''})")
        return record["complete"] and record["predicted_m"] <= delta

    def not_falling() -> bool:
        # Slowing down no longer helps: the last two doublings took less than
        # STALL_GAIN off the point estimate (its floor is not the speed: e.g.
        # the estimator's wander, or a delta below what the vehicle holds hovering).
        return len(points) >= 3 and points[-1][1] > (1.0 - STALL_GAIN) * points[-3][1]

    factor = smallest_factor(within, max_factor, resolution, give_up=not_falling)
    floor = None
    if factor is None and tries[-1][0] * 2.0 <= max_factor:
        floor = min(e for _, e in tries)
    return {"factor": factor, "predicted_m": None if factor is None else records[factor]["predicted_m"],
            "tries": tries, "points": points, "records": records, "max_factor": max_factor, "floor_m": floor}


def no_factor_reason(search: dict[str, Any], delta_m: float) -> str:
    """Why retime_factor found no factor, in words."""
    if search.get("floor_m") is not None:
        k, e = search["tries"][-1]
        return (f"slowing down does not bring it under delta {delta_m:g} m: x{k:g} predicts "
                f"{e:.3f} m, and the least of any factor tried is {search['floor_m']:.3f} m")
    return f"even x{search.get('max_factor', 64.0):g} is not enough"


def summary_record(record: dict[str, Any]) -> dict[str, Any]:
    """predict_bound's record without its bulky parts, for JSON files."""
    return {k: v for k, v in record.items() if k not in ("point",)}


__all__ = ["BoundOptions", "DaskPool", "LocalPool", "NOT_DRAWN", "Stop", "Task", "bound_words", "fly_draws",
           "fly_task", "no_factor_reason", "predict_bound", "predict_flight", "random_sources", "retime_factor",
           "summary_record", "Watched", "watched"]
