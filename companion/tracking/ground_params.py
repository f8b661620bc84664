"""The settings a ground station may change in flight, served with the MAVLink parameter
protocol on the app's own component. Pure: requests in, PARAM_VALUE and notices out.

PX4 Follow Target has FLW_TGT_DST / FLW_TGT_HT, ArduPilot Follow FOLL_OFS_*: changed in flight
from QGroundControl. The app's counterparts:

| name | config key | unit | flown |
|---|---|---|---|
| TRK_R | law.R | m | slewed at R_SLEW_M_S toward the new value |
| TRK_R_MAX | law.R_max | m | slewed at R_SLEW_M_S |
| TRK_ALT | vehicle.altitude_m | m | at once: the altitude hold already bounds the climb (max_climb_m_s) |
| TRK_FA | follow.angle_deg | deg | at once: the bearing moves at most ALONG_SPEED_MAX_M_S (follow_angle) |
| TRK_FA_K | follow.gain | 1/s | at once |

Each range is the config key's own (companion.config.ENTRIES, declared on the field): one home
for each fact, so a value the config file would refuse is refused here with the same bounds.
An angle key (radians in the config) is served in degrees, as PX4 serves FLW_TGT_FA.
All are MAV_PARAM_TYPE_REAL32. A refused PARAM_SET (out of range, not a number, not REAL32) is
answered as autopilots do, with PARAM_VALUE of the value kept, and a STATUSTEXT saying why; an
accepted one with PARAM_VALUE of the new value (what the GCS asked for; the law reaches it
at the slew rate). A name the app does not serve gets no PARAM_VALUE (it may be another
component's): a PARAM_SET of one is said in a STATUSTEXT.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from companion import events as ev
from companion.actions import Action, Notice, SendParam
from companion.config import Config, Entry, entry_for

R_SLEW_M_S = 1.0  # a new R or R_max is approached this fast (m/s of the setting, vehicle time)
PARAM_TYPE_REAL32 = 9
# The flown value is handed to the law when it has moved this far since the law last had it
# (or reached the setting): the law is built again for it, so not at every step.
APPLY_STEP_M = 0.1


@dataclass(frozen=True, slots=True)
class GroundParam:
    """One parameter: its MAVLink name, the config key it sets, how fast it is flown to."""

    name: str  # at most 16 characters (PARAM_VALUE.param_id)
    section: str  # the config's section ("law", "vehicle")
    attr: str  # the field in it
    slew_per_s: float  # the flown value follows a new setting at most this fast; inf: at once

    @property
    def entry(self) -> Entry:
        """The config key's declaration: its range and unit."""
        return entry_for(self.section, self.attr)

    @property
    def scale(self) -> float:
        """The parameter's value per config value: degrees for an angle key, else 1."""
        return math.degrees(1.0) if self.entry.key.kind == "angle" else 1.0

    def of(self, cfg: Config) -> float:
        """The config's value, in the config's unit."""
        return float(getattr(getattr(cfg, self.section), self.attr))


PARAMS = (
    GroundParam("TRK_R", "law", "R", R_SLEW_M_S),
    GroundParam("TRK_R_MAX", "law", "R_max", R_SLEW_M_S),
    GroundParam("TRK_ALT", "vehicle", "altitude_m", math.inf),
    GroundParam("TRK_FA", "follow", "angle", math.inf),
    GroundParam("TRK_FA_K", "follow", "gain", math.inf),
)


def with_values(cfg: Config, values: dict[str, float]) -> Config:
    """cfg with these parameters' values (by name) in their config keys."""
    for p in PARAMS:
        if p.name in values:
            section = replace(getattr(cfg, p.section), **{p.attr: values[p.name]})
            cfg = replace(cfg, **{p.section: section})
    return cfg


class GroundParams:
    """The table: what the GCS set (``wanted``) and what the law flies now (``flown``), in
    the config's units."""

    def __init__(self, cfg: Config) -> None:
        self.wanted = {p.name: p.of(cfg) for p in PARAMS}
        self.flown = dict(self.wanted)
        self.applied = dict(self.wanted)  # what the law was last handed
        self.last_t_s: float | None = None

    def _value(self, index: int) -> SendParam:
        p = PARAMS[index]
        return SendParam(p.name, self.wanted[p.name] * p.scale, index, len(PARAMS))

    def on_list(self) -> list[Action]:
        """PARAM_REQUEST_LIST: every parameter, in index order."""
        return [self._value(i) for i in range(len(PARAMS))]

    def _index(self, name: str) -> int | None:
        return next((i for i, p in enumerate(PARAMS) if p.name == name), None)

    def on_read(self, r: ev.ParamRequestRead) -> list[Action]:
        """PARAM_REQUEST_READ by name (index -1) or by index."""
        i = self._index(r.name) if r.index < 0 else r.index
        return [self._value(i)] if i is not None and 0 <= i < len(PARAMS) else []

    def on_set(self, s: ev.ParamSet) -> list[Action]:
        """PARAM_SET: range-checked as the config key is; PARAM_VALUE of the value now set."""
        i = self._index(s.name)
        if i is None:
            return [Notice(f"param {s.name}: no such parameter", 4)]
        p = PARAMS[i]
        k, scale = p.entry.key, p.scale
        why = ""
        if not s.real32:
            why = "not REAL32"
        elif s.value is None:
            why = "not a number"
        elif not k.lo * scale <= s.value <= k.hi * scale:
            why = f"range {k.lo * scale:g}..{k.hi * scale:g} {k.unit}".rstrip()
        if why:
            shown = "nan" if s.value is None else f"{s.value:g}"
            return [self._value(i), Notice(f"{p.name}={shown} refused: {why}", 4)]
        assert s.value is not None
        before = self.wanted[p.name] * scale
        self.wanted[p.name] = min(max(s.value / scale, k.lo), k.hi)  # (the division's rounding)
        how = "" if math.isinf(p.slew_per_s) else f" at {p.slew_per_s:g} {k.unit}/s"
        return [self._value(i), Notice(f"{p.name} {before:g} -> {s.value:g} {k.unit}{how}".rstrip())]

    def advance(self, t_s: float) -> dict[str, float] | None:
        """Vehicle time t_s: the flown values moved toward the settings at their slew rates;
        the values to hand the law when they moved by APPLY_STEP_M or reached the setting,
        else None."""
        dt_s = 0.0 if self.last_t_s is None else max(t_s - self.last_t_s, 0.0)
        self.last_t_s = t_s
        for p in PARAMS:
            want, now = self.wanted[p.name], self.flown[p.name]
            step = p.slew_per_s * dt_s if dt_s > 0.0 else 0.0  # (inf * 0 is not 0)
            self.flown[p.name] = want if abs(want - now) <= step else now + math.copysign(step, want - now)
        due = any(
            abs(self.flown[n] - self.applied[n]) >= APPLY_STEP_M
            or (self.flown[n] == self.wanted[n] != self.applied[n])
            for n in self.flown
        )
        if not due:
            return None
        self.applied = dict(self.flown)
        return dict(self.flown)
