"""The app's configuration: a strict TOML file, validated once at start.

Every key is declared once, on the field it sets (companion.config_keys): type, unit, range,
default and meaning. This module reads the file from those declarations with strict_toml; an
unknown key, a wrong type or a value out of range is a UsageError whose one line names the key,
the value and what is allowed (cli exits 2). configs/default.toml and the key tables of
docs/configuration.md are written from the same declarations (companion.config_reference).
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import MISSING, Field, dataclass, field, fields
from pathlib import Path
from typing import Any

from companion.config_keys import KEY, Key, choice, declared, flag, integer, number, text
from companion.control import NAMES, PredictiveParams
from companion.control.follow_angle import FollowAngleParams
from companion.control.law import LawParams
from companion.control.limits import LimitParams
from companion.errors import UsageError
from companion.estimation.estimator import MODELS
from companion.signing_key import load_key
from companion.values import CameraConfig
from strict_toml import Table, TomlError, did_you_mean, toml_text

AUTOPILOTS = ("auto", "px4", "ardupilot")
LAWS = NAMES  # companion.control: the paper's law and the baselines
ESTIMATOR_MODELS = MODELS  # companion.estimation.estimator: the filter banks it can run
GIMBAL_MODES = ("auto", "fixed", "track")
ENGAGE_POLICIES = ("pilot", "auto")
CLOCKS = ("wall", "vehicle")  # companion.clocks


@dataclass(frozen=True, slots=True)
class VehicleConfig:
    connect: str = text(
        "udpin://0.0.0.0:14540",
        "link to the autopilot: `udpin://HOST:PORT` (listen), `udpout://HOST:PORT` (send to),"
        " `tcp://HOST:PORT` (client), `serial:///dev/DEVICE:BAUD`; pymavlink's spellings"
        " `udpin:HOST:PORT`, `udpout:`, `tcp:` are accepted too, and MAVSDK's old `udp://` means"
        " listen (docs/mavlink-interface.md, links). `--connect` overrides it",
        "URL",
    )
    connect_timeout_s: float = number(
        0.0,
        "s",
        0.0,
        86400.0,
        "`tcp://` only: a refused connection is retried every second, with a log line, for this long"
        " before the app gives up (exit 1); 0 retries until it connects or is stopped, as MAVProxy and"
        " QGroundControl do",
    )
    autopilot: str = choice(
        "auto",
        AUTOPILOTS,
        "flavour: `auto` decides from `HEARTBEAT.autopilot` (12 PX4, 3 ArduPilot), or force `px4` or"
        " `ardupilot`",
    )
    sysid: int = integer(
        1, 1, 255, "system id of the autopilot: vehicle state is read only from this sysid/compid"
    )
    compid: int = integer(1, 1, 255, "component id of the autopilot")
    altitude_m: float = number(
        10.0, "m", 1.0, 500.0, "height above home held while tracking; a GCS sets it in flight: `TRK_ALT`"
    )
    altitude_gain_1_s: float = number(
        1.0, "1/s", 0.0, 10.0, "altitude hold: `vz = -altitude_gain_1_s * (altitude_m - height)`"
    )
    max_climb_m_s: float = number(
        2.0, "m/s", 0.1, 10.0, "bound of that vertical speed command (both directions)"
    )
    own_sysid: int = integer(
        1, 1, 255, "the app's system id (the vehicle's: it is a component of the same system)"
    )
    own_compid: int = integer(191, 1, 255, "the app's component id (191 = `MAV_COMP_ID_ONBOARD_COMPUTER`)")
    signing_key: bytes | None = declared(
        None,
        Key(
            "signing_key",
            'MAVLink 2 signing: `""` (off), 64 hex digits, or the path of a key file (64 hex digits or'
            " 32 raw bytes). When set, everything the app sends is signed and unsigned, wrongly signed"
            " or replayed input is dropped (`RADIO_STATUS` excepted); the autopilot must have the same"
            " key. pymavlink backend only (`--backend mavsdk` with a key is refused, exit 2). The key is"
            " never echoed in an error",
        ),
    )


@dataclass(frozen=True, slots=True)
class EstimatorConfig:
    model: str = choice(
        "imm",
        ESTIMATOR_MODELS,
        "target motion model: `imm` (interacting multiple model: constant velocity + coordinated"
        " turn) or `ctrv` (constant turn rate and velocity, unscented Kalman filter)",
    )


@dataclass(frozen=True, slots=True)
class DetectionsConfig:
    """Who may send detections and which ones are believed (docs/reliability.md)."""

    peer: str = declared(
        "",
        Key(
            "peer",
            'the `--detections` link takes detections from this sender only, `"host:port"` (an IPv4'
            ' address or a host name, resolved at start); `""`: from the first sender of a'
            " detection, kept for the run. Every other sender is dropped, counted"
            " (`detections_rx_wrong_address`), logged once and sent nothing. Only for a `udpin`"
            " `--detections` link (`udpout`, `tcp` and `serial` have one peer already); otherwise"
            " setting it is an error (exit 2)",
        ),
    )
    max_range_m: float = number(
        0.0,
        "m",
        0.0,
        100_000.0,
        "a detection whose ground position is farther than this from the vehicle is invalid"
        " (`detections_out_of_range`). 0: a geo (`CAMERA_TRACKING_GEO_STATUS`) or `FOLLOW_TARGET`"
        " fix has no range limit (its reported accuracy and `max_target_speed_m_s` check it, so a"
        " vehicle far from the car can find it again); an image detection is limited by the camera"
        " model, the ground range of the highest ray the camera can see at the height flown (at"
        " least `vehicle.altitude_m`): a fixed camera's top image edge, `tilt_deg - vfov_deg/2`"
        " below the horizon, raised by the airframe's tilt at `limits.max_accel_m_s2` (`atan(a/g)`,"
        ' 22 deg at 4 m/s^2); for a gimbal that moves (`tracker.gimbal = "track"`, or'
        " `GIMBAL_DEVICE_ATTITUDE_STATUS` received), and for a top edge flatter than that, 5 deg"
        " below the horizon: 11.4 times the height, 114 m at 10 m, beyond which one degree of"
        " pointing error moves the ground point by more than twice the height",
    )
    max_target_speed_m_s: float = number(
        40.0,
        "m/s",
        1.0,
        300.0,
        "a detection farther from the track's prediction than this speed covers since the track's"
        " last accepted detection (beyond 3 sigma of the track's and the detection's noise) is"
        " invalid (`detections_too_fast`); also the fastest a new candidate track may be"
        " (docs/estimator.md, confirmation). A real jump of D m is believed D / max_target_speed_m_s"
        " s later",
    )
    ground_height_m: float = number(
        0.0,
        "m",
        -1000.0,
        1000.0,
        "an image detection (`CAMERA_TRACKING_IMAGE_STATUS`) is placed where its ray meets flat"
        " ground this high above home (negative: below). While the autopilot sends `TERRAIN_REPORT`"
        " (ArduPilot with terrain data; the app asks for it) the ground is the terrain under the"
        " vehicle instead, its `current_height` below the vehicle; this value again once none has come for"
        " 5 s (docs/estimator.md, ground)",
    )


@dataclass(frozen=True, slots=True)
class TrackerConfig:
    # PX4 leaves offboard below 2 Hz; 500 Hz is more than any autopilot loop uses.
    setpoint_rate_hz: float = number(
        50.0,
        "Hz",
        2.0,
        500.0,
        "setpoint stream rate (control steps run on vehicle time; a watchdog on `clock`'s time"
        " re-sends at this rate)",
    )
    clock: str = choice(
        "wall",
        CLOCKS,
        "the time the app's timeouts, stream watchdog and command waits run on: `wall` (the host's"
        " clock: a real flight); `vehicle` (the vehicle's time_boot_ms: a lockstep simulation,"
        " whose plant stands still while it waits for the app, so that a loaded host slows the"
        " flight without changing it; the predictive law's wall-clock `solver_budget_ms` is then"
        " off). The demo and the evaluation's lockstep flights set `vehicle`",
    )
    coast_s: float = number(
        3.0, "s", 0.0, 60.0, "follow the prediction this long without a detection, then SEARCH (or HOLD)"
    )
    search_s: float = number(
        20.0,
        "s",
        0.0,
        600.0,
        "past `coast_s`: SEARCH this long (fly to where the car was last seen and sweep the camera"
        " round the set it can have reached), then HOLD; 0: no SEARCH, COAST goes straight to HOLD."
        " With a fixed camera only if `search_fixed_camera` (docs/modes-and-failsafes.md, \"SEARCH"
        ' measured")',
    )
    search_fixed_camera: bool = flag(
        False,
        "SEARCH with a camera fixed to the airframe too (the nose swept); off: such a camera HOLDs"
        " after COAST, which kept more cars on the suite than sweeping the nose did",
    )
    search_climb_m: float = number(
        0.0,
        "m",
        0.0,
        100.0,
        "while searching, climb this far above `vehicle.altitude_m` (a fixed camera sees farther); 0: off",
    )
    detection_timeout_s: float = number(0.5, "s", 0.01, 10.0, "no detection this long: TRACK -> COAST")
    link_timeout_s: float = number(
        3.0,
        "s",
        0.5,
        60.0,
        "no HEARTBEAT and no vehicle state from the autopilot this long (`clock`'s time): LINK_LOST,"
        " stop for good",
    )
    state_timeout_s: float = number(
        0.5, "s", 0.05, 10.0, "no vehicle state this long (`clock`'s time): the stream sends zero velocity"
    )
    prediction_lead_s: float = number(
        0.02,
        "s",
        0.0,
        1.0,
        "the target and the vehicle are predicted this far past the state a setpoint answers (about"
        " one setpoint period: when the autopilot acts on it)",
    )
    gimbal: str = choice(
        "auto",
        GIMBAL_MODES,
        "`auto`: ask the autopilot for its gimbal manager (GIMBAL_MANAGER_INFORMATION) and, if one"
        " answers within 3 s, take that gimbal and point it at the target, else a camera fixed at"
        " `camera.pan_deg`/`tilt_deg` (the log says which); `fixed`: leave any gimbal alone;"
        " `track`: take the gimbal and point it at the estimated target without asking",
    )
    read_limits: bool = flag(
        True,
        "read the autopilot's limit parameters at start (PX4 MPC_XY_VEL_MAX, MPC_TILTMAX_AIR,"
        " MC_YAWRATE_MAX; ArduPilot WPNAV_ACCEL, ANGLE_MAX, ATC_RATE_Y_MAX, PSC_JERK_XY) and fly"
        " within them: a `[limits]` value above the autopilot's is lowered to it, with a warning"
        " naming both; PSC_JERK_XY replaces `predictive.psc_jerk_xy`",
    )
    engage: str = choice(
        "pilot",
        ENGAGE_POLICIES,
        "`pilot`: the pilot selects OFFBOARD/GUIDED; `auto`: the app asks for it once the target is"
        " tracked (`--engage` sets it)",
    )
    retake_control: bool = flag(
        False,
        "after a pilot takeover (PILOT), keep streaming (the autopilot ignores it) so that the pilot"
        " can hand control back by selecting OFFBOARD/GUIDED again; the app never asks for it",
    )
    command_retries: int = integer(3, 0, 20, "retries of a refused or unanswered command")
    command_timeout_s: float = number(1.0, "s", 0.05, 30.0, "wait for each COMMAND_ACK (`clock`'s time)")


@dataclass(frozen=True, slots=True)
class TelemetryConfig:
    named_value_float: bool = flag(
        True, "send d, e1, e2 as `NAMED_VALUE_FLOAT` (QGroundControl's MAVLink Inspector plots them)"
    )
    named_value_rate_hz: float = number(5.0, "Hz", 0.1, 50.0, "their rate (vehicle time)")
    summary_period_s: float = number(10.0, "s", 0.5, 3600.0, "a summary log line this often (vehicle time)")
    flights_dir: str = text(
        "flights",
        "`companion run` records each flight (`mavlink.tlog`, `controller.csv`, `counters.json`) into"
        " its own folder here, named by its start in UTC (`2026-12-21T17-47-49Z`); a relative path"
        ' is from the working directory (Docker: `/home/companion`, mount a volume there). `""`:'
        " no recording (as `--no-record`)",
        "path",
    )
    keep_mb: float = number(
        1000.0,
        "MB",
        0.0,
        1.0e7,
        "at start the oldest flight folders under `flights_dir` are deleted until the rest total at"
        " most this (the run starting is not counted); only folders the app made (marked"
        " `.companion-flight`) are touched. 0: no cap",
    )
    log_dir: str = text(
        "",
        "one directory for the run's files instead of a dated folder (each run overwrites the last);"
        ' `""`: the dated folder under `flights_dir`. `--log-dir` overrides both',
        "path",
    )


@dataclass(frozen=True, slots=True)
class Config:
    vehicle: VehicleConfig = field(default_factory=VehicleConfig)
    law_name: str = choice(
        "predictive",
        LAWS,
        "which law: `predictive` (a receding-horizon plan through the autopilot's own velocity loop"
        " around the paper's law, tuned in `[predictive]`, docs/predictive.md; the default, as the"
        " best over MAVLink on both flavours with the camera found, README); `paper` (Xin & Fang"
        " 2011 as written);"
        " `paper-plus` (the paper's law, with the distance demand lowered when holding R around the"
        " target's turn would need more acceleration than `limits.max_accel_m_s2` allows); baselines"
        " `ardupilot-follow` (modelled on ArduCopter's FOLLOW mode) and `px4-follow` (PX4's Follow"
        " Target), which take their follow distance from `R` and their speed and acceleration bounds"
        " from `[limits]`",
        name="law",
        section="law",
    )
    law: LawParams = field(default_factory=LawParams)
    follow: FollowAngleParams = field(default_factory=FollowAngleParams)
    limits: LimitParams = field(default_factory=LimitParams)
    predictive: PredictiveParams = field(default_factory=PredictiveParams)
    estimator: EstimatorConfig = field(default_factory=EstimatorConfig)
    camera: CameraConfig = field(default_factory=CameraConfig)
    detections: DetectionsConfig = field(default_factory=DetectionsConfig)
    tracker: TrackerConfig = field(default_factory=TrackerConfig)
    telemetry: TelemetryConfig = field(default_factory=TelemetryConfig)


@dataclass(frozen=True, slots=True)
class Entry:
    """One key of the file: where it goes and how it is read."""

    section: str  # the file's [section]
    owner: str  # the Config field it sets (a section's dataclass, or law_name itself)
    attr: str  # the field of that section's dataclass; "" when owner is the value itself
    key: Key
    default: Any

    @property
    def name(self) -> str:
        """The key in the file (an angle's radian spelling)."""
        return self.key.name or self.attr or self.owner


def _key_of(cls: type, f: Field[Any]) -> Key:
    if KEY not in f.metadata:
        raise TypeError(f"{cls.__name__}.{f.name}: no config key declared (companion.config_keys)")
    return f.metadata[KEY]


def _entries() -> tuple[Entry, ...]:
    """Every key, section by section in the file's order (Config's fields)."""
    out = []
    for f in fields(Config):
        if f.default_factory is MISSING:
            out.append(Entry(f.metadata[KEY].section, f.name, "", f.metadata[KEY], f.default))
            continue
        section_cls = f.default_factory
        defaults = section_cls()
        for g in fields(section_cls):
            out.append(Entry(f.name, f.name, g.name, _key_of(section_cls, g), getattr(defaults, g.name)))
    return tuple(out)


ENTRIES = _entries()


def entry_for(section: str, attr: str) -> Entry:
    """The declaration of [section] attr: its range and unit."""
    return next(e for e in ENTRIES if e.section == section and e.attr == attr)


def within_range(section: str, attr: str, value: float) -> float:
    """value held inside [section] attr's declared range (a value the config would accept)."""
    key = entry_for(section, attr).key
    return min(max(value, key.lo), key.hi)


SECTIONS = tuple(dict.fromkeys(e.section for e in ENTRIES))


def parse_peer(text: str) -> tuple[str, int]:
    """ "host:port" (an IPv4 address or a host name) to (host, port); ValueError if it is not one."""
    host, sep, port = text.rpartition(":")
    if not sep or not host or ":" in host or not port.isdigit() or not 1 <= int(port) <= 65535:
        raise ValueError(text)
    return host, int(port)


def _angle(t: Table, e: Entry, where: str) -> float:
    """An angle given as name_rad or, in degrees, as name_deg (not both)."""
    k, key_rad = e.key, e.name
    key_deg = key_rad.replace("_rad", "_deg", 1)
    if t.has(key_rad) and t.has(key_deg):
        value = t.data[key_deg]
        raise UsageError(
            f"{where}: {t.key_path(key_deg)} = {toml_text(value)}: expected only one of {key_rad}"
            f" and {key_deg}"
        )
    t.allow(key_rad)
    t.allow(key_deg)
    if t.has(key_deg):
        return math.radians(t.number(key_deg, lo=math.degrees(k.lo), hi=math.degrees(k.hi)))
    return t.number(key_rad, e.default, k.lo, k.hi)


def _peer(t: Table, e: Entry, where: str) -> str:
    v = t.string(e.name, e.default)
    if v:
        try:
            parse_peer(v)
        except ValueError:
            raise UsageError(
                f'{where}: {t.key_path(e.name)} = {toml_text(v)}: expected "" or "host:port"'
                ' (e.g. "127.0.0.1:14601")'
            ) from None
    return v


def _signing_key(t: Table, e: Entry, where: str) -> bytes | None:
    """ "" (no signing), 64 hex digits or the path of a key file; the key is never echoed."""
    v = t.data.get(e.name, "")
    t.allow(e.name)
    if not isinstance(v, str):
        raise UsageError(f"{where}: {t.key_path(e.name)}: expected a string (hex digits or a key file)")
    if not v:
        return None
    try:
        return load_key(v)
    except ValueError as exc:
        raise UsageError(
            f"{where}: {t.key_path(e.name)}: {exc}; expected 64 hex digits or a key file"
        ) from None


def _read(t: Table, e: Entry, where: str) -> Any:
    k = e.key
    match k.kind:
        case "number":
            return t.number(e.name, e.default, k.lo, k.hi)
        case "integer":
            return t.integer(e.name, e.default, k.lo, k.hi)
        case "string":
            return t.string(e.name, e.default, k.choices)
        case "boolean":
            return t.boolean(e.name, e.default)
        case "integers":
            return t.integers(e.name, e.default, k.lo, k.hi)
        case "angle":
            return _angle(t, e, where)
        case "peer":
            return _peer(t, e, where)
        case "signing_key":
            return _signing_key(t, e, where)
    raise TypeError(f"{e.section}.{e.name}: no reader for kind {k.kind!r}")


def allowed_text(kind: str, lo: float, hi: float, choices: tuple[str, ...]) -> str:
    """What a key of this kind accepts, as the one-line error says it."""
    if kind == "number":
        return f"a number in [{lo:g}, {hi:g}]"
    if kind == "integer":
        return f"an integer in [{lo:g}, {hi:g}]"
    if kind == "integers":
        return f"a list of integers in [{lo:g}, {hi:g}]"
    if kind == "boolean":
        return "true or false"
    return "one of " + ", ".join(f'"{c}"' for c in choices) if choices else "a string"


def _usage(e: TomlError, where: str) -> UsageError:
    """The one-line error of a refused key: the file, the key, its value, what is allowed."""
    if e.allowed.kind == "table":
        return UsageError(f"{where}: [{e.path}] must be a table")
    if e.problem == "unknown":
        section, key = e.path.split(".")[0], e.path.split(".")[-1]
        return UsageError(
            f"{where}: {e.path} = {toml_text(e.value)}: no such key{did_you_mean(key, e.known)}"
            f" (see configs/default.toml); [{section}] has {', '.join(e.known)}"
        )
    a = e.allowed
    expected = allowed_text(a.kind, a.lo, a.hi, a.choices)
    return UsageError(f"{where}: {e.path} = {toml_text(e.value)}: expected {expected}")


def _section(data: dict[str, Any], section: str, where: str) -> dict[str, Any]:
    """The values of one section's keys, by (owner, attr)."""
    t = Table(data.get(section, {}), section)
    values = {(e.owner, e.attr): _read(t, e, where) for e in ENTRIES if e.section == section}
    t.done()
    return values


def parse_config(data: dict[str, Any], where: str = "config") -> Config:
    """Build a Config from a parsed TOML document; raises UsageError naming the bad key."""
    unknown = sorted(set(data) - set(SECTIONS))
    if unknown:
        raise UsageError(
            f"{where}: [{unknown[0]}]: unknown section{did_you_mean(unknown[0], SECTIONS)}"
            f" (expected one of {', '.join(SECTIONS)})"
        )
    values: dict[tuple[str, str], Any] = {}
    try:
        for section in SECTIONS:
            values.update(_section(data, section, where))
    except TomlError as exc:
        raise _usage(exc, where) from None
    parts: dict[str, Any] = {}
    for f in fields(Config):
        if f.default_factory is MISSING:
            parts[f.name] = values[(f.name, "")]
        else:
            attrs = {attr: v for (owner, attr), v in values.items() if owner == f.name}
            parts[f.name] = f.default_factory(**attrs)
    return Config(**parts)


PACKAGED_CONFIGS = Path(__file__).parent / "data"  # configs that ship with the app, by name


def find_config(name_or_path: str | Path) -> Path:
    """A config file by path, or by the name of one that ships with the app (``paper``)."""
    direct = Path(name_or_path)
    packaged = PACKAGED_CONFIGS / f"{direct.name}.toml"
    if not direct.is_file() and not direct.suffix and direct.name == str(name_or_path) and packaged.is_file():
        return packaged
    return direct


def load_config(path: str | Path | None) -> Config:
    """Read and validate a config file, or one that ships with the app by name (None: all
    defaults); raises UsageError in one line."""
    if path is None:
        return Config()
    p = find_config(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise UsageError(f"{p}: cannot read config ({exc.strerror})") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise UsageError(f"{p}: not valid TOML ({exc})") from None
    return parse_config(data, str(p))
