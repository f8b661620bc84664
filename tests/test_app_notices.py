"""One severity per notice: its MAV_SEVERITY is its log level and decides whether the GCS gets it."""

from __future__ import annotations

import logging
from dataclasses import replace

import pytest
from flights import RecordingWire, paper_config, wired_app

from companion import events as ev
from companion.actions import Notice
from companion.app import log_level
from companion.tracker import Tracker, make_estimator


def test_each_mav_severity_has_one_logging_level() -> None:
    levels = [log_level(s) for s in range(8)]
    assert levels == [logging.CRITICAL] * 3 + [
        logging.ERROR,
        logging.WARNING,
        logging.INFO,
        logging.INFO,
        logging.DEBUG,
    ]
    assert (log_level(-1), log_level(200)) == (logging.CRITICAL, logging.DEBUG)


def test_notices_are_logged_at_their_severity_and_only_debug_stays_off_the_gcs(
    caplog: pytest.LogCaptureFixture,
) -> None:
    wire = RecordingWire()
    app = wired_app(paper_config(), wire)
    caplog.set_level(logging.DEBUG, logger="companion")
    notices = [Notice("summary", 7), Notice("TRACK -> COAST", 6), Notice("PILOT", 4), Notice("refused", 3)]
    app.execute(list(notices), 0.0)
    app.on_event(ev.StatusText(2, "Failsafe activated"), 0.0)
    logged = [(r.levelno, r.getMessage()) for r in caplog.records if r.name == "companion"]
    assert logged == [
        (logging.DEBUG, "summary"),
        (logging.INFO, "TRACK -> COAST"),
        (logging.WARNING, "PILOT"),
        (logging.ERROR, "refused"),
        (logging.CRITICAL, "autopilot: Failsafe activated"),
    ]
    assert wire.texts == [("TRACK -> COAST", 6), ("PILOT", 4), ("refused", 3)]


def test_the_periodic_summary_is_a_debug_notice() -> None:
    cfg = paper_config()
    cfg = replace(cfg, telemetry=replace(cfg.telemetry, summary_period_s=0.5))
    tr = Tracker(cfg, make_estimator(cfg))
    tr.on_attitude(ev.Attitude(0.0, 0.0, 0.0, 0.0))
    tr.on_heartbeat(ev.Heartbeat(ev.VehicleMode("px4", "AUTO.LOITER", is_offboard=False, armed=True)), 0.0)
    out = []
    for k in range(60):
        t = 0.02 * k
        out += tr.on_local_position(ev.LocalPosition(t, round(t * 1000), 0.0, 0.0, -10.0, 0.0, 0.0, 0.0), t)
    summaries = [a for a in out if isinstance(a, Notice) and a.text.startswith("WAIT_TARGET t=")]
    assert [a.severity for a in summaries] == [7, 7]
