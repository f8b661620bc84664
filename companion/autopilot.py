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


# PX4 refuses OFFBOARD unless setpoints already stream (about 1 s, COM_OF_LOSS_T).
PX4 = Autopilot("px4", "OFFBOARD", "AUTO.LOITER", 1.0)
ARDUPILOT = Autopilot("ardupilot", "GUIDED", "BRAKE", 0.0)
AUTOPILOTS = {a.name: a for a in (PX4, ARDUPILOT)}
