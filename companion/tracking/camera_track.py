"""The camera's own tracker, started when the app takes command and stopped at its end. Pure.

``[camera] start_tracker = "on_engage"``, for a MAVLink camera that tracks (a gimbal camera, an
onboard detector; camera protocol v2): the pilot frames the car and selects OFFBOARD/GUIDED
(or the app's bring-up does). The app is then in command, but the camera reports nothing until
it is told what to track: so each time the app takes command, it asks the camera to track what
is at the image centre (MAV_CMD_CAMERA_TRACK_POINT 0.5, 0.5, ``tracker_radius``). The camera's
answer is said (a refusal as a warning: it found nothing there). At the safe stop the app
stops the track it started (MAV_CMD_CAMERA_STOP_TRACKING), never one a ground station started.
``"off"``: nothing is sent; the camera reports by itself or a ground station starts it.
"""

from __future__ import annotations

from companion import events as ev
from companion.actions import Action, CameraStopTracking, CameraTrackPoint, Notice
from companion.values import CameraConfig

IMAGE_CENTRE = (0.5, 0.5)
WARNING, INFO = 4, 6  # MAV_SEVERITY of the answers' notices


class CameraTrack:
    """What the app asks the camera's tracker, and whether it holds a track the app started."""

    def __init__(self, cam: CameraConfig) -> None:
        self.on_engage = cam.start_tracker == "on_engage"
        self.radius = cam.tracker_radius
        self.started = False  # the camera accepted our last track point

    def on_engaged(self) -> list[Action]:
        """The app has just taken command."""
        if not self.on_engage:
            return []
        x, y = IMAGE_CENTRE
        return [CameraTrackPoint(x, y, self.radius)]

    def on_answer(self, done: ev.CameraCommandDone) -> list[Action]:
        """The camera's answer (after the command's retries), said."""
        if done.kind == "stop_tracking":
            self.started = False
            if done.accepted:
                return [Notice("camera: tracker stopped", INFO)]
            return [Notice(f"camera: stop tracking failed: {done.reason}", WARNING)]
        self.started = done.accepted
        if done.accepted:
            return [Notice("camera: tracking the image centre", INFO)]
        return [Notice(f"camera: no track at the centre: {done.reason}", WARNING)]

    def on_release(self) -> list[Action]:
        """The safe stop: the track the app started, stopped."""
        return [CameraStopTracking()] if self.started else []
