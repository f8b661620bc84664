"""The camera's gimbal: found over MAVLink (``tracker.gimbal = "auto"``), taken and pointed at
where the car is. Pure.

"auto" asks the autopilot for GIMBAL_MANAGER_INFORMATION (gimbal protocol v2; PX4 and
ArduPilot 4.3+ run the manager) at the first vehicle state, again every GIMBAL_ASK_PERIOD_S;
a manager that answers is taken (MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE) and pointed, as "track"
does at once. No answer within GIMBAL_DISCOVERY_S of vehicle time: the camera is the fixed
mount of [camera] (pan_deg, tilt_deg), as "fixed" says from the start. A manager that answers
later is still taken. Vehicle time, not the host's: a lockstep flight finds the same.
"""

from __future__ import annotations

import math

from companion.actions import Action, GimbalPoint, GimbalTake, Notice, RequestGimbalInformation
from companion.control import law
from companion.events import GimbalManager
from companion.values import CameraConfig, TargetState, VehiclePose

GIMBAL_PERIOD_S = 0.1  # 10 Hz is plenty for a gimbal's own loop
GIMBAL_ASK_PERIOD_S = 1.0  # MAV_CMD_REQUEST_MESSAGE again after this long without an answer
GIMBAL_DISCOVERY_S = 3.0  # no gimbal manager answered this long after the first ask: a fixed camera


class GimbalPointer:
    """Finds the gimbal (in "auto"), takes it once, then points it at its look point every
    GIMBAL_PERIOD_S. ``moves``: the camera turns toward the car (the law need not keep it in
    a fixed frame)."""

    def __init__(self, setting: str, cam: CameraConfig) -> None:
        self.setting = setting
        self.cam = cam
        self.moves = setting == "track"
        self.manager: GimbalManager | None = None
        self.searching = setting == "auto"
        self.first_ask_t_s: float | None = None
        self.last_ask_t_s = -math.inf
        self.taken = False
        self.last_t_s = -math.inf

    def on_state(self, t_s: float) -> list[Action]:
        """The discovery's schedule, on vehicle time: ask, ask again, or settle on the fixed mount."""
        if not self.searching:
            return []
        if self.first_ask_t_s is None:
            self.first_ask_t_s = t_s
        if t_s - self.first_ask_t_s >= GIMBAL_DISCOVERY_S:
            self.searching = False
            c = self.cam
            return [
                Notice(
                    f"camera: no gimbal announced (GIMBAL_MANAGER_INFORMATION) in {GIMBAL_DISCOVERY_S:g} s:"
                    f" a fixed camera at pan {c.pan_deg:g} deg, tilt {c.tilt_deg:g} deg"
                )
            ]
        if t_s - self.last_ask_t_s < GIMBAL_ASK_PERIOD_S:
            return []
        self.last_ask_t_s = t_s
        return [RequestGimbalInformation()]

    def on_manager(self, m: GimbalManager) -> list[Action]:
        """The autopilot announced a gimbal manager: in "auto" the camera is that gimbal's."""
        if self.manager is not None or self.setting != "auto":
            return []
        self.manager, self.moves, self.searching = m, True, False
        pitch = f"{math.degrees(m.pitch_min_rad):.0f}..{math.degrees(m.pitch_max_rad):.0f}"
        yaw = f"{math.degrees(m.yaw_min_rad):.0f}..{math.degrees(m.yaw_max_rad):.0f}"
        return [Notice(f"camera: gimbal {m.device_id} (pitch {pitch} deg, yaw {yaw} deg): taking it")]

    def point(self, t_s: float, pose: VehiclePose, look: TargetState, height_m: float) -> list[Action]:
        if not self.moves:
            return []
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
        m = self.manager
        if m is not None:  # within what the manager said it can do
            pitch = min(max(pitch, m.pitch_min_rad), m.pitch_max_rad)
            yaw = min(max(yaw, m.yaw_min_rad), m.yaw_max_rad)
        out.append(GimbalPoint(pitch, yaw))
        return out
