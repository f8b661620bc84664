"""What the app knows of each autopilot without its wire format: the names of the modes it
flies in, and how it wants to be engaged. The bit layouts are companion.mavlink.flavours'."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class Autopilot:
    name: str  # the config's vehicle.autopilot
    offboard_mode: str  # the mode our setpoints fly in
    hold_mode: str  # the mode we hand the vehicle back in
    stream_before_engage_s: float  # setpoints must stream this long before the mode is taken
    terrain_reports: bool  # sends TERRAIN_REPORT (the ground under the vehicle) when asked


# PX4 refuses OFFBOARD unless setpoints already stream (about 1 s, COM_OF_LOSS_T).
PX4 = Autopilot("px4", "OFFBOARD", "AUTO.LOITER", 1.0, False)
# ArduPilot has terrain data (AP_Terrain) but streams TERRAIN_REPORT to a companion port only
# when asked: the recorded ArduCopter 4.7 SITL sent none.
ARDUPILOT = Autopilot("ardupilot", "GUIDED", "BRAKE", 0.0, True)
AUTOPILOTS = {a.name: a for a in (PX4, ARDUPILOT)}
