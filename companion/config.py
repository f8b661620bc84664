"""The app's configuration: a strict TOML file, validated once at start.

Every key has a type and a range; an unknown key, a wrong type or a value out of range is a
UsageError whose one line names the key, the value and what is allowed (cli exits 2). The
meaning, unit, range and default of each key are documented in configs/default.toml; the
defaults here and there must agree (tests/test_config.py checks it).
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from companion.control import NAMES, PredictiveParams
from companion.control.law import LawParams
from companion.control.limits import LimitParams
from companion.errors import UsageError
from companion.estimation.estimator import MODELS
from companion.mavlink import signing
from companion.values import CameraConfig

AUTOPILOTS = ("auto", "px4", "ardupilot")
LAWS = NAMES  # companion.control: the paper's law and the baselines
ESTIMATOR_MODELS = MODELS  # companion.estimation.estimator: the filter banks it can run
GIMBAL_MODES = ("fixed", "track")
ENGAGE_POLICIES = ("pilot", "auto")


@dataclass(frozen=True, slots=True)
class VehicleConfig:
    connect: str = "udpin://0.0.0.0:14540"  # MAVSDK or pymavlink URL of the vehicle link
    autopilot: str = "auto"  # "auto": detected from the autopilot's HEARTBEAT
    sysid: int = 1  # autopilot system id
    compid: int = 1  # autopilot component id
    altitude_m: float = 10.0  # height above home held while tracking
    altitude_gain_1_s: float = 1.0  # vz = -gain * height error
    max_climb_m_s: float = 2.0  # bound of the altitude-hold vz
    own_sysid: int = 1  # the companion's system id (same vehicle)
    own_compid: int = 191  # MAV_COMP_ID_ONBOARD_COMPUTER
    signing_key: bytes | None = None  # MAVLink 2 signing key (32 bytes); None: no signing


@dataclass(frozen=True, slots=True)
class EstimatorConfig:
    model: str = "imm"


@dataclass(frozen=True, slots=True)
class DetectionsConfig:
    """Who may send detections and which ones are believed (docs/reliability.md)."""

    peer: str = ""  # the --detections link takes detections from this "host:port" only; "": its first sender
    max_range_m: float = 0.0  # farther from the vehicle: invalid; 0: images by the camera model, fixes none
    max_target_speed_m_s: float = 40.0  # a detection implying a faster target (vs the track): invalid


@dataclass(frozen=True, slots=True)
class TrackerConfig:
    setpoint_rate_hz: float = 50.0
    coast_s: float = 3.0  # follow the prediction this long without a detection, then SEARCH
    search_s: float = 0.0  # search the car's reachable set this long after COAST, then HOLD; 0: no SEARCH
    search_climb_m: float = 0.0  # climb this far above vehicle.altitude_m while searching, m
    detection_timeout_s: float = 0.5  # no detection this long: TRACK -> COAST
    link_timeout_s: float = 3.0  # no HEARTBEAT and no state from the autopilot this long (wall): LINK_LOST
    state_timeout_s: float = 0.5  # no vehicle state this long (wall clock): send zero velocity
    prediction_lead_s: float = 0.02  # the setpoint acts this long after the state it answers
    gimbal: str = "fixed"
    engage: str = "pilot"  # "pilot": wait for OFFBOARD/GUIDED; "auto": switch when ready
    retake_control: bool = False  # after a pilot takeover, stream so the pilot can hand back
    command_retries: int = 3  # refused or unanswered commands are retried this many times
    command_timeout_s: float = 1.0  # wait this long for a COMMAND_ACK


@dataclass(frozen=True, slots=True)
class TelemetryConfig:
    named_value_float: bool = True  # send d, e1, e2 as NAMED_VALUE_FLOAT
    named_value_rate_hz: float = 5.0
    summary_period_s: float = 10.0  # a summary log line this often (vehicle time)
    log_dir: str = ""  # "": no .tlog and CSV


@dataclass(frozen=True, slots=True)
class Config:
    vehicle: VehicleConfig = field(default_factory=VehicleConfig)
    law_name: str = "paper"
    law: LawParams = field(default_factory=LawParams)
    limits: LimitParams = field(default_factory=LimitParams)
    predictive: PredictiveParams = field(default_factory=PredictiveParams)
    estimator: EstimatorConfig = field(default_factory=EstimatorConfig)
    camera: CameraConfig = field(default_factory=CameraConfig)
    detections: DetectionsConfig = field(default_factory=DetectionsConfig)
    tracker: TrackerConfig = field(default_factory=TrackerConfig)
    telemetry: TelemetryConfig = field(default_factory=TelemetryConfig)


def _fmt_range(lo: float, hi: float) -> str:
    return f"a number in [{lo:g}, {hi:g}]"


class _Section:
    """One TOML table: typed, range-checked reads; unknown keys are errors."""

    def __init__(self, data: dict[str, Any], name: str, where: str) -> None:
        value = data.get(name, {})
        if not isinstance(value, dict):
            raise UsageError(f"{where}: [{name}] must be a table")
        self.data = value
        self.name = name
        self.where = where
        self.used: set[str] = set()

    def _err(self, key: str, value: Any, allowed: str) -> UsageError:
        return UsageError(f"{self.where}: {self.name}.{key} = {value!r}: expected {allowed}")

    def number(self, key: str, default: float, lo: float, hi: float) -> float:
        self.used.add(key)
        v = self.data.get(key, default)
        if isinstance(v, bool) or not isinstance(v, int | float):
            raise self._err(key, v, _fmt_range(lo, hi))
        v = float(v)
        if not math.isfinite(v) or not lo <= v <= hi:
            raise self._err(key, v, _fmt_range(lo, hi))
        return v

    def angle(self, key_rad: str, default_rad: float, lo_rad: float, hi_rad: float) -> float:
        """An angle given as key_rad or, in degrees, as the same name with _deg (not both)."""
        key_deg = key_rad.replace("_rad", "_deg", 1)
        if key_rad in self.data and key_deg in self.data:
            raise self._err(key_deg, self.data[key_deg], f"only one of {key_rad} and {key_deg}")
        if key_deg in self.data:
            deg = self.number(key_deg, 0.0, math.degrees(lo_rad), math.degrees(hi_rad))
            self.used.add(key_rad)
            return math.radians(deg)
        self.used.add(key_deg)
        return self.number(key_rad, default_rad, lo_rad, hi_rad)

    def integer(self, key: str, default: int, lo: int, hi: int) -> int:
        self.used.add(key)
        v = self.data.get(key, default)
        if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
            raise self._err(key, v, f"an integer in [{lo}, {hi}]")
        return v

    def string(self, key: str, default: str, allowed: tuple[str, ...] = ()) -> str:
        self.used.add(key)
        v = self.data.get(key, default)
        if not isinstance(v, str) or (allowed and v not in allowed):
            raise self._err(
                key, v, "one of " + ", ".join(f'"{a}"' for a in allowed) if allowed else "a string"
            )
        return v

    def boolean(self, key: str, default: bool) -> bool:
        self.used.add(key)
        v = self.data.get(key, default)
        if not isinstance(v, bool):
            raise self._err(key, v, "true or false")
        return v

    def signing_key(self, key: str) -> bytes | None:
        """ "" (no signing), 64 hex digits or the path of a key file; the key is never echoed."""
        self.used.add(key)
        v = self.data.get(key, "")
        if not isinstance(v, str):
            raise UsageError(f"{self.where}: {self.name}.{key}: expected a string (hex digits or a key file)")
        if not v:
            return None
        try:
            return signing.load_key(v)
        except ValueError as exc:
            raise UsageError(
                f"{self.where}: {self.name}.{key}: {exc}; expected 64 hex digits or a key file"
            ) from None

    def peer(self, key: str, default: str) -> str:
        """ "" or "host:port" (port 1..65535)."""
        v = self.string(key, default)
        if v:
            try:
                parse_peer(v)
            except ValueError:
                raise self._err(key, v, '"" or "host:port" (e.g. "127.0.0.1:14601")') from None
        return v

    def int_list(self, key: str, default: tuple[int, ...], lo: int, hi: int) -> tuple[int, ...]:
        self.used.add(key)
        v = self.data.get(key, list(default))
        allowed = f"a list of integers in [{lo}, {hi}]"
        if not isinstance(v, list) or not v:
            raise self._err(key, v, allowed)
        for item in v:
            if isinstance(item, bool) or not isinstance(item, int) or not lo <= item <= hi:
                raise self._err(key, v, allowed)
        return tuple(v)

    def done(self) -> None:
        unknown = sorted(set(self.data) - self.used)
        if unknown:
            keys = ", ".join(sorted(self.used))
            raise self._err(
                unknown[0],
                self.data[unknown[0]],
                f"no such key (see configs/default.toml); [{self.name}] has {keys}",
            )


SECTIONS = (
    "vehicle", "law", "limits", "predictive", "estimator", "camera", "detections", "tracker", "telemetry"
)


def parse_peer(text: str) -> tuple[str, int]:
    """ "host:port" (an IPv4 address or a host name) to (host, port); ValueError if it is not one."""
    host, sep, port = text.rpartition(":")
    if not sep or not host or ":" in host or not port.isdigit() or not 1 <= int(port) <= 65535:
        raise ValueError(text)
    return host, int(port)


def parse_config(data: dict[str, Any], where: str = "config") -> Config:
    """Build a Config from a parsed TOML document; raises UsageError naming the bad key."""
    unknown = sorted(set(data) - set(SECTIONS))
    if unknown:
        raise UsageError(f"{where}: [{unknown[0]}]: unknown section, expected one of {', '.join(SECTIONS)}")

    s = _Section(data, "vehicle", where)
    d = VehicleConfig()
    vehicle = VehicleConfig(
        connect=s.string("connect", d.connect),
        autopilot=s.string("autopilot", d.autopilot, AUTOPILOTS),
        sysid=s.integer("sysid", d.sysid, 1, 255),
        compid=s.integer("compid", d.compid, 1, 255),
        altitude_m=s.number("altitude_m", d.altitude_m, 1.0, 500.0),
        altitude_gain_1_s=s.number("altitude_gain_1_s", d.altitude_gain_1_s, 0.0, 10.0),
        max_climb_m_s=s.number("max_climb_m_s", d.max_climb_m_s, 0.1, 10.0),
        own_sysid=s.integer("own_sysid", d.own_sysid, 1, 255),
        own_compid=s.integer("own_compid", d.own_compid, 1, 255),
        signing_key=s.signing_key("signing_key"),
    )
    s.done()

    s = _Section(data, "law", where)
    d_law = LawParams()
    law_name = s.string("law", "paper", LAWS)
    law = LawParams(
        R=s.number("R", d_law.R, 0.5, 1000.0),
        R_max=s.number("R_max", d_law.R_max, 1e-3, 1000.0),
        theta_max=s.angle("theta_max_rad", d_law.theta_max, 1e-3, math.pi / 2),
        k1=s.number("k1", d_law.k1, 1e-3, 100.0),
        k2=s.number("k2", d_law.k2, 1e-3, 100.0),
        a1=s.number("a1", d_law.a1, 1e-3, 1000.0),
        b1=s.number("b1", d_law.b1, 1e-3, 100.0),
        a2=s.number("a2", d_law.a2, 1e-3, 1000.0),
        b2=s.number("b2", d_law.b2, 1e-3, 100.0),
    )
    s.done()

    s = _Section(data, "limits", where)
    d_lim = LimitParams()
    limits = LimitParams(
        max_speed_m_s=s.number("max_speed_m_s", d_lim.max_speed_m_s, 0.1, 50.0),
        max_yaw_rate_rad_s=s.angle("max_yaw_rate_rad_s", d_lim.max_yaw_rate_rad_s, 1e-3, 2 * math.pi),
        max_accel_m_s2=s.number("max_accel_m_s2", d_lim.max_accel_m_s2, 0.1, 50.0),
        max_yaw_accel_rad_s2=s.angle("max_yaw_accel_rad_s2", d_lim.max_yaw_accel_rad_s2, 1e-3, 8 * math.pi),
        min_distance_m=s.number("min_distance_m", d_lim.min_distance_m, 0.1, 100.0),
        min_target_speed_m_s=s.number("min_target_speed_m_s", d_lim.min_target_speed_m_s, 0.01, 10.0),
    )
    s.done()

    s = _Section(data, "predictive", where)
    d_pr = PredictiveParams()
    weight = (1e-6, 1e6)
    predictive = PredictiveParams(
        horizon_s=s.number("horizon_s", d_pr.horizon_s, 0.5, 5.0),
        nodes=s.integer("nodes", d_pr.nodes, 4, 40),
        turn_decay_s=s.number("turn_decay_s", d_pr.turn_decay_s, 0.1, 1000.0),
        band_target_m=s.number("band_target_m", d_pr.band_target_m, 0.0, 1000.0),
        distance_weight=s.number("distance_weight", d_pr.distance_weight, *weight),
        band_weight=s.number("band_weight", d_pr.band_weight, *weight),
        band_huber_m=s.number("band_huber_m", d_pr.band_huber_m, 0.01, 100.0),
        pointing_weight=s.number("pointing_weight", d_pr.pointing_weight, *weight),
        pointing_bound_weight=s.number("pointing_bound_weight", d_pr.pointing_bound_weight, *weight),
        accel_weight=s.number("accel_weight", d_pr.accel_weight, *weight),
        yaw_accel_weight=s.number("yaw_accel_weight", d_pr.yaw_accel_weight, *weight),
        terminal_velocity_weight=s.number("terminal_velocity_weight", d_pr.terminal_velocity_weight, *weight),
        min_distance_weight=s.number("min_distance_weight", d_pr.min_distance_weight, *weight),
        caps_weight=s.number("caps_weight", d_pr.caps_weight, *weight),
        psc_jerk_xy_m_s3=s.number("psc_jerk_xy", d_pr.psc_jerk_xy_m_s3, 0.5, 50.0),
        max_iter=s.integer("max_iter", d_pr.max_iter, 1, 10000),
        solver_budget_ms=s.number("solver_budget_ms", d_pr.solver_budget_ms, 0.1, 1000.0),
    )
    s.done()

    s = _Section(data, "estimator", where)
    estimator = EstimatorConfig(model=s.string("model", EstimatorConfig().model, ESTIMATOR_MODELS))
    s.done()

    s = _Section(data, "camera", where)
    c = CameraConfig()
    camera = CameraConfig(
        width_px=s.integer("width_px", c.width_px, 16, 16384),
        height_px=s.integer("height_px", c.height_px, 16, 16384),
        hfov_deg=s.number("hfov_deg", c.hfov_deg, 1.0, 179.0),
        vfov_deg=s.number("vfov_deg", c.vfov_deg, 1.0, 179.0),
        pan_deg=s.number("pan_deg", c.pan_deg, -180.0, 180.0),
        tilt_deg=s.number("tilt_deg", c.tilt_deg, -90.0, 90.0),
        noise_px=s.number("noise_px", c.noise_px, 0.01, 500.0),
        attitude_noise_deg=s.number("attitude_noise_deg", c.attitude_noise_deg, 0.0, 30.0),
        latency_s=s.number("latency_s", c.latency_s, 0.0, 5.0),
        geo_noise_m=s.number("geo_noise_m", c.geo_noise_m, 0.01, 1000.0),
        compids=s.int_list("compids", c.compids, 1, 255),
    )
    s.done()

    s = _Section(data, "detections", where)
    dd = DetectionsConfig()
    detections = DetectionsConfig(
        peer=s.peer("peer", dd.peer),
        max_range_m=s.number("max_range_m", dd.max_range_m, 0.0, 100_000.0),
        max_target_speed_m_s=s.number("max_target_speed_m_s", dd.max_target_speed_m_s, 1.0, 300.0),
    )
    s.done()

    s = _Section(data, "tracker", where)
    t = TrackerConfig()
    tracker = TrackerConfig(
        # PX4 leaves offboard below 2 Hz; 500 Hz is more than any autopilot loop uses.
        setpoint_rate_hz=s.number("setpoint_rate_hz", t.setpoint_rate_hz, 2.0, 500.0),
        coast_s=s.number("coast_s", t.coast_s, 0.0, 60.0),
        search_s=s.number("search_s", t.search_s, 0.0, 600.0),
        search_climb_m=s.number("search_climb_m", t.search_climb_m, 0.0, 100.0),
        detection_timeout_s=s.number("detection_timeout_s", t.detection_timeout_s, 0.01, 10.0),
        link_timeout_s=s.number("link_timeout_s", t.link_timeout_s, 0.5, 60.0),
        state_timeout_s=s.number("state_timeout_s", t.state_timeout_s, 0.05, 10.0),
        prediction_lead_s=s.number("prediction_lead_s", t.prediction_lead_s, 0.0, 1.0),
        gimbal=s.string("gimbal", t.gimbal, GIMBAL_MODES),
        engage=s.string("engage", t.engage, ENGAGE_POLICIES),
        retake_control=s.boolean("retake_control", t.retake_control),
        command_retries=s.integer("command_retries", t.command_retries, 0, 20),
        command_timeout_s=s.number("command_timeout_s", t.command_timeout_s, 0.05, 30.0),
    )
    s.done()

    s = _Section(data, "telemetry", where)
    m = TelemetryConfig()
    telemetry = TelemetryConfig(
        named_value_float=s.boolean("named_value_float", m.named_value_float),
        named_value_rate_hz=s.number("named_value_rate_hz", m.named_value_rate_hz, 0.1, 50.0),
        summary_period_s=s.number("summary_period_s", m.summary_period_s, 0.5, 3600.0),
        log_dir=s.string("log_dir", m.log_dir),
    )
    s.done()
    return Config(
        vehicle, law_name, law, limits, predictive, estimator, camera, detections, tracker, telemetry
    )


def load_config(path: str | Path | None) -> Config:
    """Read and validate a config file (None: all defaults); raises UsageError in one line."""
    if path is None:
        return Config()
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise UsageError(f"{p}: cannot read config ({exc.strerror})") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise UsageError(f"{p}: not valid TOML ({exc})") from None
    return parse_config(data, str(p))
