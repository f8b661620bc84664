"""Reading the autopilot's limit parameters at start (``tracker.read_limits``). Pure.

At the first vehicle state of a known flavour it asks for each of the flavour's
LIMIT_PARAMS (PARAM_REQUEST_READ), asks again for those still missing every PARAM_ASK_PERIOD_S
of vehicle time, and settles after PARAM_READ_S with what came: the envelope of the answered
ones (companion.control.autopilot_limits), and a notice naming those that did not.
"""

from __future__ import annotations

import math

from companion.actions import Action, Notice, ReadParams
from companion.control.autopilot_limits import LIMIT_PARAMS, AutopilotEnvelope, envelope
from companion.events import ParamValue

PARAM_ASK_PERIOD_S = 1.0
PARAM_READ_S = 3.0


class LimitReading:
    """The flavour's limit parameters, asked for and collected; ``done`` once settled."""

    def __init__(self, enabled: bool) -> None:
        self.enabled = enabled
        self.flavour: str | None = None
        self.values: dict[str, float] = {}
        self.first_ask_t_s: float | None = None
        self.last_ask_t_s = -math.inf
        self.done = not enabled

    def missing(self) -> tuple[str, ...]:
        names = LIMIT_PARAMS.get(self.flavour or "", ())
        return tuple(n for n in names if n not in self.values)

    def on_state(self, t_s: float, flavour: str | None) -> list[Action]:
        """Ask, ask again, or give up on the missing ones (vehicle time)."""
        if self.done or flavour is None:
            return []
        self.flavour = flavour
        if self.first_ask_t_s is None:
            self.first_ask_t_s = t_s
        if t_s - self.first_ask_t_s >= PARAM_READ_S:
            self.done = True
            return [Notice(f"limits: the autopilot did not answer {', '.join(self.missing())}", 4)]
        if t_s - self.last_ask_t_s < PARAM_ASK_PERIOD_S:
            return []
        self.last_ask_t_s = t_s
        return [ReadParams(self.missing())]

    def on_param(self, p: ParamValue) -> bool:
        """One PARAM_VALUE; True when it completes the set (the envelope is ready)."""
        if self.done or p.name not in self.missing():
            return False
        self.values[p.name] = p.value
        self.done = not self.missing()
        return self.done

    def envelope(self) -> AutopilotEnvelope:
        return envelope(self.flavour or "", self.values)
