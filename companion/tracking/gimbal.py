"""Pointing a gimbal we have taken (tracker.gimbal = "track") at where the car is. Pure."""

from __future__ import annotations

import math

from companion.actions import Action, GimbalPoint, GimbalTake
from companion.control import law
from companion.values import TargetState, VehiclePose

GIMBAL_PERIOD_S = 0.1  # 10 Hz is plenty for a gimbal's own loop


class GimbalPointer:
    """Takes the gimbal once, then points it at its look point every GIMBAL_PERIOD_S."""

    def __init__(self) -> None:
        self.taken = False
        self.last_t_s = -math.inf

    def point(self, t_s: float, pose: VehiclePose, look: TargetState, height_m: float) -> list[Action]:
        out: list[Action] = []
        if not self.taken:
            self.taken = True
            out.append(GimbalTake())
        if t_s - self.last_t_s < GIMBAL_PERIOD_S:
            return out
        self.last_t_s = t_s
        dn, de = look.north - pose.north_m, look.east - pose.east_m
        pitch = -math.atan2(height_m, max(math.hypot(dn, de), 1e-3))
        yaw = law.wrap_pi(math.atan2(de, dn) - pose.yaw_rad)
        out.append(GimbalPoint(pitch, yaw))
        return out
