"""The plant without its link: airframe and autopilot, gimbal, target, camera and ground truth,
stepped in one order. Pure: no sockets, no clock (plant time comes in as arguments).

sim_bridge.server puts MAVLink around it; companion's evaluation (``--plant models``) drives
the same object directly, so both fly the same physics, cameras and truth. Per step from
t_s: ``step(t_s, dt_s)`` (autopilot failsafes, modes and airframe, then gimbal, then target),
then ``observe(t_s + dt_s)`` (camera capture, ground-truth sample).
"""

from __future__ import annotations

import math

import numpy as np

from sim_bridge.autopilot import FLAVOURS, Autopilot
from sim_bridge.geodesy import LocalFrame
from sim_bridge.models.camera import CameraModel, in_view, seen_at
from sim_bridge.models.gimbal import Gimbal
from sim_bridge.report import GroundTruth, Sample
from sim_bridge.scenario import Scenario


class World:
    """One scenario's vehicle (flavour ``autopilot``), gimbal, target and camera, and its truth."""

    def __init__(self, scenario: Scenario, autopilot: str, start_airborne: bool) -> None:
        if autopilot not in FLAVOURS:
            raise ValueError(f"autopilot: {autopilot!r} is not one of {', '.join(FLAVOURS)}")
        self.scenario = scenario
        self.vehicle = scenario.make_vehicle()
        self.vehicle.state.down = 0.0  # on the ground at home altitude until start_airborne or takeoff
        self.autopilot: Autopilot = FLAVOURS[autopilot](self.vehicle, scenario.home.alt_m)
        if start_airborne:
            self.autopilot.start_airborne(scenario.vehicle.alt)
        cam = scenario.camera
        self.gimbal = Gimbal(math.radians(cam.pan_deg), math.radians(cam.tilt_deg))
        self.target = scenario.make_target()
        self.rng = np.random.default_rng(scenario.seed)
        self.camera = CameraModel(cam, self.rng)
        self.ground_truth = GroundTruth(scenario.name, autopilot, scenario.R, scenario.settle_s)
        self._geodetic_now: tuple[float, float, float] | None = None  # the vehicle's, this step
        self._home_frame = LocalFrame(scenario.home.lat_deg, scenario.home.lon_deg, scenario.home.alt_m)
        self.truth = self.observe(0.0)

    def step(self, t_s: float, dt_s: float) -> None:
        """Physics from t_s over dt_s: the autopilot (failsafes, mode, airframe), gimbal, target."""
        self.autopilot.step(t_s, dt_s)
        st = self.vehicle.state
        self.gimbal.step(dt_s, st.roll, st.pitch, st.yaw)
        self.target.step(dt_s)

    def observe(self, t_s: float) -> Sample:
        """At t_s (after a step): the camera's capture if one is due, and the truth's sample."""
        st, pose, tgt = self.vehicle.state, self.gimbal.pose, self.target.state
        view = in_view(self.scenario.camera, st, pose, tgt, 0.0)  # one check for capture and truth
        self.camera.capture(t_s, st, pose, tgt, view)
        self._geodetic_now = None
        ap = self.autopilot
        self.truth = Sample(
            t_s=t_s,
            mode=ap.mode,
            armed=ap.armed,
            offboard=ap.in_offboard,
            vehicle=st.copy(),
            target=tgt,
            in_view=view,
            pan_rad=pose.pan,
            tilt_rad=pose.tilt,
        )
        self.ground_truth.record(self.truth)
        return self.truth

    def car_in_image(self) -> tuple[float, float] | None:
        """Where the camera sees the car now (normalised image point), if it does."""
        return seen_at(self.scenario.camera, self.vehicle.state, self.gimbal.pose, self.target.state, 0.0)

    def geodetic(self, north: float, east: float, down: float) -> tuple[float, float, float]:
        """A local NED point (m) as latitude, longitude (deg) and altitude AMSL (m) about home."""
        return self._home_frame.geodetic(north, east, down)

    def vehicle_geodetic(self) -> tuple[float, float, float]:
        """The vehicle's latitude, longitude (deg) and altitude (m AMSL) now, worked out once per
        step (GLOBAL_POSITION_INT and GPS_RAW_INT often fall in the same one)."""
        if self._geodetic_now is None:
            st = self.vehicle.state
            self._geodetic_now = self.geodetic(st.north, st.east, st.down)
        return self._geodetic_now
