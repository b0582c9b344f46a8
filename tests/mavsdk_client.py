"""A MAVSDK-Python (4.x native binding) client flying one harness vehicle:
connect, wait for health, arm, offboard with a position setpoint, watch the
position converge, stop offboard, land, wait for disarm. Prints one JSON line
with what it saw; exit status 0 when every step passed.

    python mavsdk_client.py PORT
"""

import asyncio
import json
import sys
import time


async def main(port: int) -> dict:
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.offboard import OffboardAsync, PositionNedYaw
    from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

    seen = {}
    config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(config) as mavsdk:
        await mavsdk.add_any_connection(f"udpin://127.0.0.1:{port}")
        system = await mavsdk.first_autopilot(timeout_s=10.0)
        seen["connected"] = system is not None
        if system is None:
            return seen
        seen["system_id"] = await system.get_system_id()
        telemetry, action, offboard = TelemetryAsync(system), ActionAsync(system), OffboardAsync(system)
        end = time.monotonic() + 15
        async for health in telemetry.subscribe_health():
            if (health.is_local_position_ok and health.is_global_position_ok
                    and health.is_home_position_ok and health.is_armable):
                seen["healthy"] = True
                break
            if time.monotonic() > end:
                seen["healthy"] = False
                seen["health"] = str(health)
                return seen
        home = await telemetry.home()
        seen["home"] = [home.latitude_deg, home.longitude_deg, home.absolute_altitude_m]
        await action.arm()
        async for armed in telemetry.subscribe_armed():
            if armed:
                seen["armed"] = True
                break
        await offboard.set_position_ned(PositionNedYaw(1.0, -1.0, -2.5, 0.0))
        await offboard.start()
        seen["flight_mode_offboard"] = str(await telemetry.flight_mode())
        end = time.monotonic() + 20
        async for pv in telemetry.subscribe_position_velocity_ned():
            p = pv.position
            seen["position"] = [p.north_m, p.east_m, p.down_m]
            if abs(p.north_m - 1) < 0.2 and abs(p.east_m + 1) < 0.2 and abs(p.down_m + 2.5) < 0.2:
                seen["converged"] = True
                break
            if time.monotonic() > end:
                seen["converged"] = False
                break
        await offboard.stop()
        await action.land()
        end = time.monotonic() + 30
        async for armed in telemetry.subscribe_armed():
            if not armed:
                seen["disarmed"] = True
                break
            if time.monotonic() > end:
                seen["disarmed"] = False
                break
    return seen


if __name__ == "__main__":
    result = asyncio.run(main(int(sys.argv[1])))
    print(json.dumps(result))
    ok = all(result.get(k) for k in ("connected", "healthy", "armed", "converged", "disarmed"))
    sys.exit(0 if ok else 1)
