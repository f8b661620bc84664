"""The parameter table a GCS sets in flight (companion.tracking.ground_params), pure: the list,
the reads, a PARAM_SET range-checked as the config key is, the slew toward a new R, every law
retuned to it, and the requests as decoded at the edge."""

from __future__ import annotations

import math
import os
from dataclasses import replace

os.environ["MAVLINK20"] = "1"
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from companion import events as ev
from companion.actions import Notice, SendParam
from companion.config import Config, parse_config
from companion.control import NAMES, make_controller
from companion.control.law import LawParams
from companion.control.limits import LimitParams
from companion.control.tracking_qp import PredictiveParams
from companion.errors import UsageError
from companion.mavlink.decode import Decoder, addressed_to
from companion.tracker import Tracker, make_estimator
from companion.tracking.ground_params import APPLY_STEP_M, PARAMS, R_SLEW_M_S, GroundParams, with_values
from companion.values import OwnMotion, TargetState


def cfg_with(R: float = 12.0, altitude_m: float = 15.0) -> Config:
    c = Config()
    return replace(c, law=replace(c.law, R=R), vehicle=replace(c.vehicle, altitude_m=altitude_m))


def sent(actions: list) -> list[SendParam]:
    return [a for a in actions if isinstance(a, SendParam)]


def notices(actions: list) -> list[str]:
    return [a.text for a in actions if isinstance(a, Notice)]


def test_list_is_every_parameter_with_the_configured_value_index_and_count() -> None:
    out = GroundParams(cfg_with()).on_list()
    assert [(p.name, p.value, p.index, p.count) for p in out] == [
        ("TRK_R", 12.0, 0, 5),
        ("TRK_R_MAX", 5.0, 1, 5),
        ("TRK_ALT", 15.0, 2, 5),
        ("TRK_FA", 180.0, 3, 5),  # degrees, as PX4's FLW_TGT_FA
        ("TRK_FA_K", 0.0, 4, 5),
    ]
    assert all(len(p.name) <= 16 for p in PARAMS)


def test_read_by_name_and_by_index_and_an_unknown_one_is_not_answered() -> None:
    g = GroundParams(cfg_with())
    assert sent(g.on_read(ev.ParamRequestRead("TRK_ALT", -1))) == [SendParam("TRK_ALT", 15.0, 2, 5)]
    assert sent(g.on_read(ev.ParamRequestRead("", 1))) == [SendParam("TRK_R_MAX", 5.0, 1, 5)]
    assert g.on_read(ev.ParamRequestRead("MPC_XY_VEL_MAX", -1)) == []
    assert g.on_read(ev.ParamRequestRead("", 5)) == []


def test_set_in_range_is_echoed_with_the_new_value() -> None:
    g = GroundParams(cfg_with())
    out = g.on_set(ev.ParamSet("TRK_R", 20.0, True))
    assert sent(out) == [SendParam("TRK_R", 20.0, 0, 5)]
    assert notices(out) == ["TRK_R 12 -> 20 m at 1 m/s"]
    assert sent(g.on_list())[0].value == 20.0


def test_the_follow_angle_is_served_in_degrees_and_flown_in_radians_at_once() -> None:
    g = GroundParams(cfg_with())
    g.advance(0.0)
    out = g.on_set(ev.ParamSet("TRK_FA", 90.0, True))
    assert sent(out) == [SendParam("TRK_FA", pytest.approx(90.0), 3, 5)]
    assert notices(out) == ["TRK_FA 180 -> 90 deg"]
    refused = notices(g.on_set(ev.ParamSet("TRK_FA", 200.0, True)))
    assert refused == ["TRK_FA=200 refused: range -180..180 deg"]
    assert notices(g.on_set(ev.ParamSet("TRK_FA_K", 0.5, True))) == ["TRK_FA_K 0 -> 0.5 1/s"]
    flown = g.advance(0.02)
    assert flown is not None and flown["TRK_FA"] == pytest.approx(math.pi / 2) and flown["TRK_FA_K"] == 0.5
    cfg = with_values(cfg_with(), flown)
    assert cfg.follow.angle == pytest.approx(math.pi / 2) and cfg.follow.gain == 0.5


@pytest.mark.parametrize(
    ("name", "value", "real32", "why"),
    [
        ("TRK_R", 2000.0, True, "TRK_R=2000 refused: range 0.5..1000 m"),
        ("TRK_R", 0.1, True, "TRK_R=0.1 refused: range 0.5..1000 m"),
        ("TRK_ALT", 0.5, True, "TRK_ALT=0.5 refused: range 1..500 m"),
        ("TRK_R", None, True, "TRK_R=nan refused: not a number"),
        ("TRK_R", 20.0, False, "TRK_R=20 refused: not REAL32"),
    ],
)
def test_a_refused_set_echoes_the_value_kept_and_says_why(
    name: str, value: float | None, real32: bool, why: str
) -> None:
    g = GroundParams(cfg_with())
    before = {p.name: p.value for p in g.on_list()}
    out = g.on_set(ev.ParamSet(name, value, real32))
    assert [(p.name, p.value) for p in sent(out)] == [(name, before[name])]
    assert notices(out) == [why] and len(why) <= 50  # one STATUSTEXT
    assert {p.name: p.value for p in g.on_list()} == before


@pytest.mark.parametrize(("name", "value"), [("TRK_R", 1000.5), ("TRK_R", 0.4), ("TRK_ALT", 501.0)])
def test_the_range_is_the_config_keys_own(name: str, value: float) -> None:
    """What the table refuses, the config file refuses: one declaration of each range."""
    key = {"TRK_R": ("law", "R"), "TRK_ALT": ("vehicle", "altitude_m")}[name]
    with pytest.raises(UsageError):
        parse_config({key[0]: {key[1]: value}})
    assert sent(GroundParams(Config()).on_set(ev.ParamSet(name, value, True)))[0].value != value


def test_unknown_set_is_said_and_not_answered() -> None:
    out = GroundParams(Config()).on_set(ev.ParamSet("FOO", 1.0, True))
    assert sent(out) == [] and notices(out) == ["param FOO: no such parameter"]


def test_R_is_slewed_at_its_rate_and_handed_over_in_small_steps() -> None:
    g = GroundParams(cfg_with(R=10.0))
    assert g.advance(0.0) is None
    g.on_set(ev.ParamSet("TRK_R", 15.0, True))
    handed = []
    t = 0.0
    while t < 8.0:
        t += 0.02
        v = g.advance(t)
        if v is not None:
            handed.append((t, v["TRK_R"]))
    steps = [b - a for (_, a), (_, b) in zip([(0.0, 10.0), *handed], handed, strict=False)]
    assert handed[-1][1] == 15.0
    assert max(steps) <= APPLY_STEP_M + R_SLEW_M_S * 0.02 + 1e-9  # never stepped
    rates = [(v - 10.0) / t for t, v in handed]
    assert max(rates) <= R_SLEW_M_S + 1e-6
    assert handed[-1][0] == pytest.approx(5.0, abs=0.05)  # 5 m at 1 m/s


def test_altitude_is_taken_at_once() -> None:
    g = GroundParams(cfg_with(altitude_m=10.0))
    g.advance(0.0)
    g.on_set(ev.ParamSet("TRK_ALT", 25.0, True))
    flown = g.advance(0.02)
    assert flown == {"TRK_R": 12.0, "TRK_R_MAX": 5.0, "TRK_ALT": 25.0, "TRK_FA": math.pi, "TRK_FA_K": 0.0}


def test_with_values_sets_the_config_keys() -> None:
    c = with_values(Config(), {"TRK_R": 7.0, "TRK_ALT": 30.0})
    assert (c.law.R, c.vehicle.altitude_m, c.law.R_max) == (7.0, 30.0, Config().law.R_max)


def test_the_tracker_answers_and_its_law_flies_the_slewed_R() -> None:
    cfg = replace(cfg_with(R=10.0), law_name="paper")
    t = Tracker(cfg, make_estimator(cfg))
    assert len(sent(t.handle(ev.ParamRequestList(), 0.0))) == len(PARAMS)
    t.handle(ev.ParamSet("TRK_R", 14.0, True), 0.0)
    t.handle(ev.Attitude(0.0, 0.0, 0.0, 0.0), 0.0)
    for i in range(200):  # 4 s of vehicle state
        ts = i * 0.02
        t.handle(ev.LocalPosition(ts, int(ts * 1000), 0.0, 0.0, -10.0, 0.0, 0.0, 0.0), ts)
    law_R = t.control.controller.params.R  # type: ignore[attr-defined]
    assert 13.5 <= law_R < 14.0 and law_R == t.cfg.law.R and law_R == t.report.R
    assert math.isclose(t.control.approach.stop_m, law_R)


@pytest.mark.parametrize("name", NAMES)
def test_every_law_flies_the_R_it_is_retuned_to(name: str) -> None:
    """A stopped car 12 m ahead: at R = 10 each law closes, retuned to R = 14 each opens."""
    own, car = OwnMotion(0.0, 0.0, 0.0, 0.0, 0.0), TargetState(12.0, 0.0, 0.0, 0.0, 0.0)
    # No wall-clock guard on the predictive law's solver: on a loaded machine (make test) it
    # stopped solves and the paper's law flew those steps (vx 0.08 at R = 10)
    unhurried = PredictiveParams(solver_budget_ms=0.0)
    vx = {}
    for R in (10.0, 14.0):
        ctl = make_controller(name, LawParams(R=10.0), LimitParams(), "px4", unhurried)
        ctl.retune(LawParams(R=R))
        for _ in range(100):
            out = ctl.step(own, car, 0.02)
        vx[R] = out.vx
    assert vx[10.0] > 0.1 and vx[14.0] < -0.1, vx


def test_the_predictive_plan_retuned_is_the_plan_built_for_that_R() -> None:
    """Its constant bounds and cost hold R (the band rows, the aim): retuned, they are a fresh
    build's, the plan's solver state kept."""
    old = make_controller("predictive", LawParams(R=10.0), LimitParams(), "px4")
    new = make_controller("predictive", LawParams(R=15.0, R_max=4.0), LimitParams(), "px4")
    solver = old.qp._solver  # type: ignore[attr-defined]
    old.retune(LawParams(R=15.0, R_max=4.0))
    a, b = old.qp, new.qp  # type: ignore[attr-defined]
    for attr in ("_lo0", "_hi0", "_q0"):
        assert (getattr(a, attr) == getattr(b, attr)).all(), attr
    assert a._view_uncapped_from_m == b._view_uncapped_from_m and a._solver is solver


def test_the_requests_decoded_and_who_they_are_for() -> None:
    d = Decoder()
    nan_set = mavlink.MAVLink_param_set_message(1, 191, b"TRK_R", math.nan, 9)
    int_set = mavlink.MAVLink_param_set_message(1, 191, b"TRK_R", 3.0, 6)
    assert d.decode(nan_set) == ev.ParamSet("TRK_R", None, True)
    assert d.decode(int_set) == ev.ParamSet("TRK_R", 3.0, False)
    read = mavlink.MAVLink_param_request_read_message(1, 191, b"TRK_R_MAX", -1)
    assert d.decode(read) == ev.ParamRequestRead("TRK_R_MAX", -1)
    lst = mavlink.MAVLink_param_request_list_message
    assert addressed_to(lst(1, 191), 1, 191) and addressed_to(lst(1, 0), 1, 191)
    assert not addressed_to(lst(1, 1), 1, 191) and not addressed_to(lst(2, 191), 1, 191)
    assert not addressed_to(mavlink.MAVLink_param_set_message(1, 0, b"TRK_R", 1.0, 9), 1, 191)
