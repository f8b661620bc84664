"""The real ArduCopter flight that flew away from the car, replayed through the predictive law.

The app's own controller CSV (tests/data/README.md) holds, per control step, the vehicle's
pose, the estimator's target and the setpoint sent. Flying those rows through the law as the
app built it (configs/ardupilot-sitl.toml, law = "predictive", the nose camera) gives the
recorded setpoints back to 0.1 m/s on the code of that flight: the closing speed stayed near 0
at d 25-50 m and then went negative (flying backwards, nose on the car) while the car drove off
at 8 m/s. The law must now close on the car outside the band: over any 1 s (the issue's
rule) in which its command is slower toward the car than the car drives off, that command
must grow toward the car (the acceleration limit lets it grow by 0.08 m/s a step from a hover).
"""

from __future__ import annotations

import csv
import itertools
import math
from dataclasses import replace
from pathlib import Path

from companion.config import load_config
from companion.control import CameraView, make_controller
from companion.values import OwnMotion, TargetState

ROOT = Path(__file__).resolve().parents[1]
RECORDING = ROOT / "tests" / "data" / "arducopter-4.7dev-predictive-flies-away.controller.csv"
TARGET_FIELDS = ("target_north", "target_east", "target_heading", "target_speed", "target_yaw_rate")


def test_the_recorded_fly_away_closes_on_the_car_now() -> None:
    cfg = load_config(ROOT / "configs" / "ardupilot-sitl.toml")
    cam = cfg.camera
    view = CameraView(math.radians(cam.tilt_deg), math.radians(cam.vfov_deg), cfg.vehicle.altitude_m)
    # no wall-clock guard on the solver: a loaded test machine must not decide the plan
    predictive = replace(cfg.predictive, solver_budget_ms=0.0)
    ctl = make_controller("predictive", cfg.law, cfg.limits, "ardupilot", predictive, view)
    rows = [r for r in csv.DictReader(RECORDING.open()) if r["mode"] == "TRACK"]
    band_out_m = cfg.law.R + cfg.law.R_max
    window = 50  # 1 s of 50 Hz control steps
    checked, opening, behind = 0, [], []  # behind: (t, d, closing) of the steps losing ground
    for prev, row in itertools.pairwise(rows):
        dt_s = float(row["t_s"]) - float(prev["t_s"])
        if not 0.0 < dt_s < 0.1:
            continue
        vn = (float(row["north"]) - float(prev["north"])) / dt_s
        ve = (float(row["east"]) - float(prev["east"])) / dt_s
        own = OwnMotion(float(row["north"]), float(row["east"]), float(row["yaw"]), vn, ve)
        car = TargetState(*(float(row[k]) for k in TARGET_FIELDS))
        out = ctl.step(own, car, dt_s)
        if out.distance_m <= band_out_m + 2.0:
            continue
        bearing = math.atan2(car.east - own.east, car.north - own.north) - own.yaw
        closing = out.vx * math.cos(bearing) + out.vy * math.sin(bearing)
        car_away = car.speed * math.cos(car.heading - bearing - own.yaw)
        checked += 1
        behind = [*behind, (row["t_s"], round(out.distance_m, 1), closing)] if closing <= car_away else []
        if len(behind) > window and behind[-1][2] <= behind[-1 - window][2]:
            opening.append(behind[-1])
    assert checked > 400  # the recording spends about 10 s in TRACK beyond the band
    assert not opening, f"{len(opening)} of {checked} steps let the car get away, first: {opening[:3]}"
