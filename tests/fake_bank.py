"""A test double with the VehicleBank interface, for protocol tests only.

It is not a vehicle model: an armed vehicle's position relaxes toward its
position setpoint with time constant TAU (velocity feed-forward added), and
a disarmed one stays put. Protocol tests need telemetry that responds to
setpoints, not dynamics; flights that measure tracking use dcdc.VehicleBank.
"""

import numpy as np

TAU = 0.3


class FakeBank:
    def __init__(self, n, rate_hz=500.0, layout="plus", ground_z=0.0, params=None):
        self.n, self.rate_hz, self.ground_z = n, rate_hz, ground_z
        self.pos = np.zeros((n, 3))
        self.vel = np.zeros((n, 3))
        self.sp = np.zeros((n, 3))
        self.ff = np.zeros((n, 3))
        self.arm = np.zeros(n, dtype=bool)
        self.time_s = 0.0
        self.failed = []
        self.calls = 0

    def set_positions(self, p):
        self.pos = np.array(p, dtype=float)
        self.sp = self.pos.copy()

    def set_spawn(self, i, p):
        self.pos[i] = p

    def set_armed(self, mask):
        self.arm = np.array(mask, dtype=bool)

    def set_setpoints(self, position, velocity, acceleration, yaw):
        self.sp = np.array(position, dtype=float)
        self.ff = np.nan_to_num(np.array(velocity, dtype=float))

    def fail_rotor(self, i, rotor):
        self.failed.append((i, rotor))

    def step(self, duration_s):
        self.calls += 1
        steps = int(round(duration_s * self.rate_hz))
        dt = steps / self.rate_hz
        k = 1.0 - np.exp(-dt / TAU)
        new = self.pos + k * (self.sp - self.pos) + self.ff * dt
        new[:, 2] = np.maximum(new[:, 2], self.ground_z)
        new[~self.arm] = self.pos[~self.arm]
        self.vel = (new - self.pos) / dt if dt > 0 else self.vel * 0
        self.pos = new
        self.time_s += dt

    def state(self):
        n = self.n
        return {"position": self.pos.copy(), "velocity": self.vel.copy(),
                "quaternion": np.tile([1.0, 0, 0, 0], (n, 1)), "angular_velocity": np.zeros((n, 3)),
                "thrust": np.zeros(n), "rotor_speed": np.zeros((n, 4)), "armed": self.arm.copy(),
                "on_ground": self.pos[:, 2] <= self.ground_z + 0.02, "saturated": np.zeros(n, bool),
                "time_s": self.time_s}
