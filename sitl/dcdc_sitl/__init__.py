"""dcdc-sitl: a loopback MAVLink harness of N simulated PX4 or ArduPilot
vehicles (the C++ vehicle bank under the SE(3) controller) on UDP.

``Harness(HarnessOptions(...), bank=None)`` then ``start()`` and ``run()``;
see docs/mavlink.md.
"""

from .harness import Harness, HarnessOptions, grid_spawns
from .vehicle import Vehicle

__all__ = ["Harness", "HarnessOptions", "Vehicle", "grid_spawns"]
