"""Emulated autopilots, one module per flavour behind `base.Autopilot`."""

from __future__ import annotations

from sim_bridge.autopilot.ardupilot import ArduCopter
from sim_bridge.autopilot.base import Autopilot, Behaviour, Setpoint, SetpointIn
from sim_bridge.autopilot.px4 import Px4

FLAVOURS: dict[str, type[Autopilot]] = {"px4": Px4, "ardupilot": ArduCopter}

__all__ = ["FLAVOURS", "ArduCopter", "Autopilot", "Behaviour", "Px4", "Setpoint", "SetpointIn"]
