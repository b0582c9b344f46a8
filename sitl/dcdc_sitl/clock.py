"""The harness's simulated time.

Everything the harness does — physics, mode logic, failsafe timers,
telemetry schedules, the fault queue, the vehicles' ``time_boot_ms`` — runs
on one simulated clock, in seconds from :meth:`Harness.start`. Three ways
to drive it, as PX4 and ArduPilot SITL offer:

* **wall** (``speed = 1``): simulated time follows the wall clock;
* **speed K** (``--speed K``, like ArduPilot's ``--speedup`` and PX4's
  ``PX4_SIM_SPEED_FACTOR``): K simulated seconds per wall second;
* **lockstep** (``--lockstep``): simulated time advances one round
  (``tick_s``) at a time, and only after the ground station has answered
  the round's TIMESYNC request: load can slow a flight, never change it.

In the first two, a late loop (the process descheduled) catches up at most
``MAX_STEP_S`` of simulated time in one physics call; past that the
simulated clock *slips* (falls behind the wall clock) instead of stepping the
vehicles blind on stale setpoints. The slip is counted (``slipped_s`` in
``--stats``), and a bridge that follows the vehicles' clock does not notice
it.

The lockstep handshake uses standard TIMESYNC messages: at the end of each
round the harness sends one TIMESYNC request (``tc1 = 0``, ``ts1`` = the
vehicles' time in ns) from its first answering vehicle, after that round's
telemetry; a ground station answers with ``ts1`` echoed, after it has
handled what it received before the request. The harness waits for that
answer, then takes every datagram that arrived (on loopback a datagram is
in the receiver's buffer when ``sendto`` returns, so everything the ground
station sent before its answer is there) and applies it at the round's end.
Simulated time stays at 0 until a ground station first answers (the request
and every vehicle's HEARTBEAT are sent again every ``RESEND_S`` meanwhile),
so every lockstep flight starts from the same state; a ground station that
never answers TIMESYNC sees the vehicles but never their time move. After
an answered ground station stops answering for ``DETACH_S`` of wall time,
the harness runs free at ``speed`` (1 when lockstep's speed is unlimited)
until one answers again.
"""

from __future__ import annotations

import math
import time

MAX_STEP_S = 0.1     # simulated time a late loop catches up in one physics call
DETACH_S = 5.0       # wall seconds without a TIMESYNC answer before lockstep lets go
RESEND_S = 0.25      # wall seconds before the round's TIMESYNC request is sent again


class SimClock:
    """Simulated seconds since start; see the module's docs for the modes.

    ``speed`` is simulated seconds per wall second (``math.inf`` only with
    lockstep: as fast as the ground station answers). ``vehicle_rate`` is
    how fast the vehicles' own clock (``time_boot_ms``, TIMESYNC) runs
    against simulated time: 1 for a perfect crystal; 1.02 is a clock 2% fast.
    """

    def __init__(self, speed: float = 1.0, lockstep: bool = False, vehicle_rate: float = 1.0,
                 wall=time.monotonic):
        self.speed = speed
        self.lockstep = lockstep
        self.vehicle_rate = vehicle_rate
        self.wall = wall
        self.t = 0.0
        self.slipped_s = 0.0
        self._last_wall = wall()
        self.wall_start = self._last_wall

    @property
    def free_speed(self) -> float:
        """Speed while running free (lockstep not engaged)."""
        return self.speed if math.isfinite(self.speed) else 1.0

    def now(self) -> float:
        return self.t

    def vehicle_s(self, t: float | None = None) -> float:
        """The vehicles' clock at simulated time t (default now), seconds."""
        return (self.t if t is None else t) * self.vehicle_rate

    def vehicle_ms(self, t: float | None = None) -> int:
        """``time_boot_ms`` at simulated time t: uint32, wrapping."""
        return int(self.vehicle_s(t) * 1000.0) & 0xFFFFFFFF

    def vehicle_ns(self, t: float | None = None) -> int:
        return int(round(self.vehicle_s(t) * 1e9))

    def run_free(self) -> float:
        """Advance with the wall clock at the free speed (catching up at
        most MAX_STEP_S); returns the new simulated time."""
        w = self.wall()
        due = (w - self._last_wall) * self.free_speed
        self._last_wall = w
        if due > MAX_STEP_S:
            self.slipped_s += due - MAX_STEP_S
            due = MAX_STEP_S
        self.t += max(0.0, due)
        return self.t

    def step(self, dt: float) -> float:
        """Advance one lockstep round."""
        self.t += dt
        self._last_wall = self.wall()
        return self.t

    def rewind_wall(self) -> None:
        """Forget the wall time spent waiting (before running free again)."""
        self._last_wall = self.wall()

    def real_time_factor(self) -> float | None:
        wall = self.wall() - self.wall_start
        return self.t / wall if wall > 0 else None
