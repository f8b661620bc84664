"""Scenario files (TOML): the target's drive, the vehicle's start, the camera, events. Pure.

Unknown tables and keys are errors, never ignored: a typo in a scenario must not quietly
fly a different test. Every error is a ScenarioError whose message names the key.
"""

from __future__ import annotations

import math
import os
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from sim_bridge.models.camera import CAMERA_SOURCES, Camera
from sim_bridge.models.camera_tracker import TRACKER_MODES
from sim_bridge.models.target import Segment, TargetModel
from sim_bridge.models.vehicle import AirframeLimits, Vehicle, VehicleState
from strict_toml import Table, TomlError, did_you_mean, toml_text

EVENT_KINDS = ("link_drop", "pilot_takeover", "plant_freeze", "target_jump")


class ScenarioError(ValueError):
    """A bad scenario file; the message is one line naming the key."""


@dataclass(frozen=True, slots=True)
class VehicleStart:
    north: float = 0.0
    east: float = 0.0
    alt: float = 10.0  # m above home
    yaw_deg: float = 0.0
    limits: AirframeLimits = field(default_factory=AirframeLimits)


@dataclass(frozen=True, slots=True)
class TargetStart:
    north: float = 20.0
    east: float = 0.0
    heading_deg: float = 0.0
    speed: float | None = None  # initial speed, m/s; default: the first segment's
    segments: tuple[Segment, ...] = ()


@dataclass(frozen=True, slots=True)
class Home:
    """Geodetic origin of the local NED frame (PX4 SITL's default home)."""

    lat_deg: float = 47.397742
    lon_deg: float = 8.545594
    alt_m: float = 488.0  # AMSL


@dataclass(frozen=True, slots=True)
class Event:
    at_s: float
    kind: str
    duration_s: float = 0.0
    forward_m: float = 0.0  # target_jump: the target moves this far along its course, m ...
    right_m: float = 0.0  # ... and this far to its right (a re-identified car, a new detection source)


@dataclass(frozen=True, slots=True)
class Scenario:
    name: str
    description: str
    duration_s: float
    settle_s: float
    seed: int
    vehicle: VehicleStart
    target: TargetStart
    R: float
    home: Home = field(default_factory=Home)
    camera: Camera = field(default_factory=Camera)
    events: tuple[Event, ...] = ()

    def make_target(self) -> TargetModel:
        t = self.target
        return TargetModel(t.north, t.east, math.radians(t.heading_deg), list(t.segments), t.speed)

    def make_vehicle(self) -> Vehicle:
        """The airframe at its start (airborne at alt); an autopilot model flies it."""
        v = self.vehicle
        state = VehicleState(north=v.north, east=v.east, down=-v.alt, yaw=math.radians(v.yaw_deg))
        return Vehicle(state, v.limits, self.seed)


def _describe(e: TomlError) -> str:
    """A TomlError in this file's words: the key's path, then what is wrong with it."""
    a, v = e.allowed, e.value
    if e.problem == "unknown":
        return f"{e.path}: unknown key{did_you_mean(e.path.split('.')[-1], e.known)}"
    if a.kind in ("table", "tables"):
        if e.problem == "missing":
            return f"{e.path}: missing table"
        return f"{e.path}: must be {'a table' if a.kind == 'table' else 'an array of tables'}"
    what = {"number": "a number", "integer": "an integer", "string": "a string"}.get(a.kind, "true or false")
    if e.problem == "missing":
        return f"{e.path}: missing ({what} is required)"
    if e.problem == "type":
        return f"{e.path}: {toml_text(v)} is not {what}"
    if a.choices:
        return f"{e.path}: {toml_text(v)} is not one of {', '.join(a.choices)}"
    return f"{e.path}: {toml_text(v)} is out of range [{a.lo}, {a.hi}]"


def _vehicle(top: Table) -> VehicleStart:
    tv = top.table("vehicle")
    yaw_rate_deg = tv.optional_number("max_yaw_rate_deg", 1.0, 720.0)
    limits = AirframeLimits(
        max_speed=tv.optional_number("max_speed", 0.1, 100.0),
        max_accel=tv.optional_number("max_accel", 0.1, 50.0),
        max_yaw_rate=math.radians(yaw_rate_deg) if yaw_rate_deg is not None else None,
        max_climb_rate=tv.optional_number("max_climb_rate", 0.1, 20.0),
    )
    vehicle = VehicleStart(
        north=tv.number("north", 0.0),
        east=tv.number("east", 0.0),
        alt=tv.number("alt", 10.0, 0.5, 1000.0),
        yaw_deg=tv.number("yaw_deg", 0.0, -360.0, 360.0),
        limits=limits,
    )
    tv.done()
    return vehicle


def _segment(ts: Table) -> Segment:
    segment = Segment(
        duration_s=ts.number("duration_s", lo=0.0, hi=86400.0),
        speed=ts.number("speed", lo=0.0, hi=60.0),
        yaw_rate=math.radians(ts.number("yaw_rate_deg", 0.0, -360.0, 360.0)),
        accel=ts.number("accel", 0.0, 0.0, 20.0),
        visible=ts.boolean("visible", True),
    )
    ts.done()
    return segment


def _target(top: Table) -> TargetStart:
    tt = top.table("target", required=True)
    segments = tuple(_segment(ts) for ts in tt.tables("segment"))
    if not segments:
        raise ScenarioError("target.segment: at least one [[target.segment]] is required")
    speed0 = tt.number("speed", -1.0, lo=-1.0, hi=60.0)
    target = TargetStart(
        north=tt.number("north", 20.0),
        east=tt.number("east", 0.0),
        heading_deg=tt.number("heading_deg", 0.0, -360.0, 360.0),
        speed=None if speed0 < 0.0 else speed0,
        segments=segments,
    )
    tt.done()
    return target


def _home(top: Table) -> Home:
    th = top.table("home")
    hd = Home()  # a slots dataclass: its class attributes are descriptors, not the defaults
    home = Home(
        lat_deg=th.number("lat_deg", hd.lat_deg, -90.0, 90.0),
        lon_deg=th.number("lon_deg", hd.lon_deg, -180.0, 180.0),
        alt_m=th.number("alt_m", hd.alt_m, -500.0, 9000.0),
    )
    th.done()
    return home


def _camera(top: Table) -> Camera:
    tc = top.table("camera")
    cd = Camera()
    camera = Camera(
        source=tc.string("source", cd.source, CAMERA_SOURCES),
        rate_hz=tc.number("rate_hz", cd.rate_hz, 0.1, 1000.0),
        latency_s=tc.number("latency_s", cd.latency_s, 0.0, 5.0),
        noise_px=tc.number("noise_px", cd.noise_px, 0.0, 500.0),
        noise_m=tc.number("noise_m", cd.noise_m, 0.0, 100.0),
        dropout=tc.number("dropout", cd.dropout, 0.0, 1.0),
        false_rate=tc.number("false_rate", cd.false_rate, 0.0, 1.0),
        width_px=tc.integer("width_px", cd.width_px, 16, 16384),
        height_px=tc.integer("height_px", cd.height_px, 16, 16384),
        hfov_deg=tc.number("hfov_deg", cd.hfov_deg, 1.0, 179.0),
        vfov_deg=tc.number("vfov_deg", cd.vfov_deg, 1.0, 179.0),
        pan_deg=tc.number("pan_deg", cd.pan_deg, -180.0, 180.0),
        tilt_deg=tc.number("tilt_deg", cd.tilt_deg, -90.0, 90.0),
        gimbal=tc.boolean("gimbal", cd.gimbal),
        tracker=tc.string("tracker", cd.tracker, TRACKER_MODES),
    )
    if camera.tracker == "commanded" and camera.source == "follow_target":
        raise ScenarioError('camera.tracker: "commanded" is for source "image" or "geo", not a beacon')
    tc.done()
    return camera


def _event(te: Table, duration_s: float) -> Event:
    event = Event(
        at_s=te.number("at_s", lo=0.0, hi=duration_s),
        kind=te.string("kind", choices=EVENT_KINDS),
        duration_s=te.number("duration_s", 0.0, 0.0, 86400.0),
        forward_m=te.number("forward_m", 0.0, -1000.0, 1000.0),
        right_m=te.number("right_m", 0.0, -1000.0, 1000.0),
    )
    if event.kind != "target_jump" and (event.forward_m or event.right_m):
        raise ScenarioError(f'{te.path}: forward_m and right_m are for kind = "target_jump" only')
    te.done()
    return event


def _scenario(top: Table) -> Scenario:
    name = top.string("name")
    description = top.string("description", "")
    duration_s = top.number("duration_s", lo=0.1, hi=86400.0)
    settle_s = top.number("settle_s", 0.0, lo=0.0, hi=duration_s)
    seed = top.integer("seed", 0, 0, 2**31)
    vehicle, target = _vehicle(top), _target(top)
    tm = top.table("metrics")
    R = tm.number("R", 10.0, 0.1, 1000.0)
    tm.done()
    home, camera = _home(top), _camera(top)
    events = [_event(te, duration_s) for te in top.tables("event")]
    top.done()
    return Scenario(
        name=name,
        description=description,
        duration_s=duration_s,
        settle_s=settle_s,
        seed=seed,
        vehicle=vehicle,
        target=target,
        R=R,
        home=home,
        camera=camera,
        events=tuple(sorted(events, key=lambda e: e.at_s)),
    )


def parse_scenario(data: dict[str, Any]) -> Scenario:
    """Build a Scenario from a parsed TOML document; ScenarioError naming the key."""
    try:
        return _scenario(Table(data))
    except TomlError as exc:
        raise ScenarioError(_describe(exc)) from None


def scenario_dirs() -> list[Path]:
    """Where scenarios are looked up by name: $COMPANION_SCENARIOS, the source tree, /etc, and
    the copy of the demo's scenario installed with the package (a wheel has no scenarios/)."""
    dirs = [Path(p) for p in os.environ.get("COMPANION_SCENARIOS", "").split(os.pathsep) if p]
    dirs.append(Path(__file__).resolve().parents[1] / "scenarios")
    dirs.append(Path("/etc/companion/scenarios"))
    dirs.append(Path(__file__).resolve().parent / "data")
    return dirs


def scenario_names() -> list[str]:
    """Every name find_scenario knows: ``sudden-turn``, and ``suite/zigzag`` for a scenario one
    folder down (the first of each name, in scenario_dirs() order)."""
    names: list[str] = []
    for d in scenario_dirs():
        if not d.is_dir():
            continue
        found = [p.stem for p in d.glob("*.toml")] + [f"{p.parent.name}/{p.stem}" for p in d.glob("*/*.toml")]
        names += [n for n in sorted(found) if n not in names]
    return names


def find_scenario(name_or_path: str) -> Path:
    """A scenario file by path, or by name in scenario_dirs(): ``sudden-turn``, ``suite/zigzag``,
    or ``zigzag`` where one folder down holds the only one of that name."""
    direct = Path(name_or_path)
    if direct.is_file():
        return direct
    stem = name_or_path.removesuffix(".toml")
    for d in scenario_dirs():
        candidate = d / f"{stem}.toml"
        if candidate.is_file():
            return candidate
    below = [p for d in scenario_dirs() if d.is_dir() for p in sorted(d.glob(f"*/{stem}.toml"))]
    if len({f"{p.parent.name}/{p.stem}" for p in below}) == 1:
        return below[0]
    names = scenario_names()
    if below:
        which = ", ".join(sorted({f"{p.parent.name}/{p.stem}" for p in below}))
        raise ScenarioError(f"scenario {name_or_path!r}: more than one, say which: {which}")
    hint = did_you_mean(stem, names + [n.split("/")[-1] for n in names])
    raise ScenarioError(
        f"scenario {name_or_path!r}: no such file, nor a scenario of that name{hint}"
        f" (names: {', '.join(names)})"
    )


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario file; raises ScenarioError with a one-line message."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise ScenarioError(f"{p}: cannot read ({exc.strerror})") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{p}: not valid TOML ({exc})") from None
    try:
        return parse_scenario(data)
    except ScenarioError as exc:
        raise ScenarioError(f"{p}: {exc}") from None
