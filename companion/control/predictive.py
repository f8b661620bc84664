"""predictive: a receding-horizon tracking law over the autopilot's own velocity loop. Pure.

Each step plans the next ``horizon_s`` of NED velocity and yaw-rate setpoints through the
flavour's inner-loop model (companion.control.inner_loop) against the estimator's prediction
of the car (companion.control.car_prediction), as one sparse QP solved by OSQP
(companion.control.tracking_qp: the cost, the constraints, the linearisation), and sends the
plan's first setpoints, rotated into the body frame by the yaw now. docs/predictive.md
explains the law.

What this module adds around the QP:

- the inner-loop state the autopilot does not report (PX4: its acceleration; ArduPilot: its
  shaped target velocity), carried forward through the model from the setpoints sent, with
  the measured velocity in place of the modelled one; the yaw rate likewise;
- the reference the QP is linearised about: the last plan shifted by the time since;
- the fall-back: a failed, late or non-finite solve gives the paper's law for that step
  (ControlOutput.fallback says why; the tracker counts it, says so once in a STATUSTEXT and
  sends the count as NAMED_VALUE_FLOAT "fallbacks"). Late is a guard only: the iteration
  budget (max_iter) decides the plan; ``solver_budget_ms`` is OSQP's own wall-clock time_limit
  (this module reads no clock), off at 0, and a solve it stopped is marked
  (diagnostics["solver_late"]) for the tracker to count apart. The limits layer still follows, as for
  every law;
- far from the band: beyond FAR_ENTER_S of full speed outside [R, R + R_max] the paper's law
  flies (it closes at full speed), until the vehicle is back within FAR_EXIT_S. The QP is
  warm-started from the last plan and stopped at max_iter; that budget converges near its
  reference, but far from the band OSQP needs 200-800 iterations, and the unconverged iterate
  at 100 drifted away from the car (a real ArduCopter flew backwards from 25 m to 160 m).
  This is the law's own regime, not a failure: not reported as a fall-back;
- an opening plan: outside the band by more than OPENING_MARGIN_M, a first setpoint that lets
  the distance grow (its closing speed below the car's own along the line of sight) is not
  flown: the paper's law for that step.

Deterministic: the same inputs in the same order give the same setpoints (OSQP's iteration
budget and fixed rho adaptation interval decide its result, not the clock), unless the
wall-clock guard stops a solve; a lockstep simulation turns the guard off
(``tracker.clock = "vehicle"``).
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
from scipy.linalg import solve_discrete_are

from companion.control import law, limits
from companion.control.car_prediction import predict_car
from companion.control.controller import (
    ControlOutput,
    PaperController,
    WithoutCourse,
    check_finite,
    line_of_sight,
)
from companion.control.inner_loop import InnerLoop, inner_loop_for
from companion.control.tracking_qp import (
    INPUTS,
    SOLVER_LATE,
    CameraView,
    Plan,
    PredictiveParams,
    Reference,
    TrackingQp,
)
from companion.values import OwnMotion, TargetState

__all__ = ["CameraView", "PredictiveController", "PredictiveParams"]

_DT_CACHE_MAX = 64  # distinct control periods whose discretisation is kept
# The inner-loop observer: measured velocity noise (m/s)^2, and per control step the model's
# errors on v (m/s) and on w (PX4: m/s^2; ArduPilot: m/s), as standard deviations.
_OBS_R = np.array([[0.05**2]])
_OBS_Q_STD = {"px4": (0.05, 0.5), "ardupilot": (0.05, 0.05)}
# A steady turn (the car's estimated turn rate of one sign, at least TURN_MIN_RAD_S, within
# TURN_STEADY_FRACTION of its mean over TURN_MEAN_S) is predicted to last longer, by
# TURN_HOLD_GAIN s per s it has lasted.
TURN_MIN_RAD_S = math.radians(10.0)
TURN_STEADY_FRACTION = 0.35
TURN_MEAN_S = 1.0
TURN_HOLD_GAIN = 2.0
# Far from the band: the paper's law beyond FAR_ENTER_S x max_speed_m_s outside [R, R + R_max],
# the QP again within FAR_EXIT_S x max_speed_m_s (hysteresis: no switching back and forth).
FAR_ENTER_S = 1.0
FAR_EXIT_S = 0.5
OPENING_MARGIN_M = 2.0  # outside the band by more than this, a plan that opens the distance is not flown
OPENING_TOLERANCE_M_S = 0.5  # closing speed below the car's by more than this: opening


class PredictiveController:
    """The receding-horizon law (see the module docstring); one instance per vehicle."""

    name = "predictive"
    # the car is predicted along its course and turn rate; with its velocity known, straight on
    without_course: WithoutCourse = "straight"

    def __init__(
        self,
        params: law.LawParams,
        limit_params: limits.LimitParams | None = None,
        predictive: PredictiveParams | None = None,
        autopilot: str | None = None,
        view: CameraView | None = None,
    ) -> None:
        self.params = params
        self.limit_params = limit_params or limits.LimitParams()
        self.predictive = predictive or PredictiveParams()
        self.loop: InnerLoop = inner_loop_for(
            autopilot, self.limit_params.max_accel_m_s2, self.predictive.psc_jerk_xy_m_s3
        )
        self.qp = TrackingQp(self.loop, params, self.limit_params, self.predictive, view)
        self.fallback_law = PaperController(params, self.limit_params)
        self._obs_Q = np.diag(np.square(_OBS_Q_STD[self.loop.flavour]))
        self._short: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = {}
        self.reset()

    def retune(self, params: law.LawParams) -> None:
        """A new R or R_max: the plan's band and the fall-back law take it at the next step
        (both read it per step); the plan and the modelled loop state are kept. (theta_max is
        built into the plan's pattern: not retuned in flight.)"""
        self.params = params
        self.fallback_law.retune(params)
        self.qp.retune(params)

    def reset(self) -> None:
        """Forget the plan, the modelled inner-loop state and the last command."""
        self.plan: Plan | None = None  # the last plan (None: none yet, or the last step fell back)
        self._plan_origin = (0.0, 0.0, 0.0)  # vehicle north, east, yaw when the plan was made
        self._w: np.ndarray | None = None  # modelled inner-loop state w (north, east)
        self._v_last = np.zeros(2)  # velocity measured at the last step, m/s
        self._omega = 0.0  # modelled yaw rate, rad/s
        self._u_last: np.ndarray | None = None  # last NED setpoint, m/s
        self._r_last = 0.0  # last yaw-rate setpoint, rad/s
        self._turn_held_s = 0.0  # how long the car's estimated turn rate has been steady, s
        self._turn_mean = 0.0  # its running mean over that time, rad/s
        self._far = False  # beyond the band by FAR_ENTER_S of full speed: the paper's law flies
        self.qp.reset()

    # ---- the state the autopilot does not report ---------------------------------------

    def _short_step(self, dt_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """For one control period: (v, w) model (Ad, Bd), its steady-state Kalman gain on the
        measured velocity, and the yaw model (Ad, Bd)."""
        key = round(dt_s * 1e4)  # one discretisation per 0.1 ms of control period
        cached = self._short.get(key)
        if cached is None:
            Ad3, Bd3 = self.loop.discrete(dt_s)
            Ad, Bd = Ad3[1:, 1:], Bd3[1:]
            H = np.array([[1.0, 0.0]])
            P = solve_discrete_are(Ad.T, H.T, self._obs_Q, _OBS_R)
            gain = (P @ H.T / (H @ P @ H.T + _OBS_R)).ravel()
            cached = (Ad, Bd, gain, *self.loop.yaw_discrete(dt_s))
            if len(self._short) < _DT_CACHE_MAX:
                self._short[key] = cached
        return cached

    def _initial_state(self, own: OwnMotion, dt_s: float) -> np.ndarray:
        """x_0 (relative position 0, yaw 0): the measured velocity, the inner-loop state w from a
        steady-state Kalman filter on the model (it notices an autopilot that ignores the
        setpoints, e.g. before OFFBOARD/GUIDED), the yaw rate from the model."""
        v = np.array([own.vn, own.ve])
        if self._w is None or self._u_last is None:
            self._w = np.zeros(2) if self.loop.flavour == "px4" else v.copy()
            self._omega = 0.0
        else:
            Ad, Bd, gain, Ady, Bdy = self._short_step(dt_s)
            x = Ad @ np.vstack((self._v_last, self._w)) + np.outer(Bd, self._u_last)  # (v, w) x (n, e)
            x += np.outer(gain, v - x[0])
            self._w = x[1]
            self._omega = float(Ady[1, 1] * self._omega + Bdy[1] * self._r_last)
        self._v_last = v
        return np.array([0.0, v[0], self._w[0], 0.0, v[1], self._w[1], 0.0, self._omega])

    def _reference(self, own: OwnMotion, x0: np.ndarray, dt_s: float) -> Reference:
        """The last plan shifted by dt_s, relative to the vehicle now; none yet (or after a
        fall-back): holding the present velocity and yaw."""
        qp = self.qp
        plan = self.plan
        if plan is None:
            states = np.tile(x0, (qp.N, 1))
            states[:, 0] = x0[1] * qp.t_nodes_s
            states[:, 3] = x0[4] * qp.t_nodes_s
            inputs = np.tile(np.array([x0[1], x0[4], 0.0]), (qp.N, 1))
            return Reference(inputs, states)
        # node k now lies between the old nodes k and k + 1: interpolate (extrapolate the last)
        a = min(dt_s / qp.dt_s, 1.0)
        s = plan.states
        states = (1.0 - a) * s + a * np.vstack((s[1:], 2.0 * s[-1] - s[-2]))
        u = plan.inputs
        inputs = (1.0 - a) * u + a * np.vstack((u[1:], u[-1:]))
        n0, e0, yaw0 = self._plan_origin
        states[:, 0] += n0 - own.north
        states[:, 3] += e0 - own.east
        states[:, 6] -= law.wrap_pi(own.yaw - yaw0)
        return Reference(inputs, states)

    def _turn_decay(self, yaw_rate: float, dt_s: float) -> float:
        """How long the car's turn is predicted to last, s: turn_decay_s, plus TURN_HOLD_GAIN
        times how long the estimated turn rate has kept its sign and size (within
        TURN_STEADY_FRACTION of its running mean). A swerve's turns end within a second or two
        and reverse; a car that has kept turning for seconds keeps circling."""
        mean = self._turn_mean
        steady = (
            abs(yaw_rate) >= TURN_MIN_RAD_S
            and mean * yaw_rate > 0.0
            and abs(yaw_rate - mean) <= TURN_STEADY_FRACTION * abs(mean)
        )
        if steady:
            self._turn_held_s += dt_s
            self._turn_mean = mean + (yaw_rate - mean) * min(dt_s / TURN_MEAN_S, 1.0)
        else:
            self._turn_held_s = 0.0
            self._turn_mean = yaw_rate
        return self.predictive.turn_decay_s + TURN_HOLD_GAIN * self._turn_held_s

    # ---- when the plan is not flown --------------------------------------------------

    def _far_from_band(self, d_m: float) -> bool:
        """Whether d_m is far outside [R, R + R_max] (with hysteresis; see FAR_ENTER_S)."""
        p = self.params
        outside_m = max(p.R - d_m, 0.0, d_m - p.R - p.R_max)
        full_speed = self.limit_params.max_speed_m_s
        self._far = outside_m > (FAR_EXIT_S if self._far else FAR_ENTER_S) * full_speed
        return self._far

    def _opens_distance(self, own: OwnMotion, tgt: TargetState, plan: Plan, u_last: np.ndarray) -> bool:
        """Outside the band by more than OPENING_MARGIN_M, the plan's first setpoint lets the
        distance to the band grow (it closes slower than the car moves off; inside R: moves in
        faster than the car comes on) and turns the last setpoint further that way. A plan that
        brakes a vehicle still moving the wrong way is not that: its first setpoint is bound to
        the last one by the acceleration limit."""
        p = self.params
        dn, de = tgt.north - own.north, tgt.east - own.east
        d = math.hypot(dn, de)
        if d <= 0.0:
            return False
        ln, le = dn / d, de / d
        closing = float(plan.inputs[0, 0] * ln + plan.inputs[0, 1] * le)
        closing_last = float(u_last[0] * ln + u_last[1] * le)
        car_away = tgt.speed * (math.cos(tgt.heading) * ln + math.sin(tgt.heading) * le)
        if d > p.R + p.R_max + OPENING_MARGIN_M:
            return closing < min(car_away - OPENING_TOLERANCE_M_S, closing_last)
        if d < p.R - OPENING_MARGIN_M:
            return closing > max(car_away + OPENING_TOLERANCE_M_S, closing_last)
        return False

    def _fall_back(self, own: OwnMotion, tgt: TargetState, dt_s: float, why: str) -> ControlOutput:
        """The paper's law for this step (why: the reason reported; "" for the far regime, which
        is not a failure); the plan and the solver's warm start forgotten. Its
        command is not the last setpoint the next plan starts from: unlimited, it can be far
        above what the limits layer sent (15 m/s toward a car 25 m off); the next plan starts
        from the measured velocity instead."""
        out = self.fallback_law.step(own, tgt, dt_s)
        self._u_last = None
        yaw_max = self.limit_params.max_yaw_rate_rad_s
        self._r_last = min(max(out.yaw_rate, -yaw_max), yaw_max)
        self.plan = None
        self.qp.reset()
        return replace(out, fallback=why)

    # ---- one step ----------------------------------------------------------------------

    def step(
        self, own: OwnMotion, target: TargetState, dt_s: float, target_cov: np.ndarray | None = None
    ) -> ControlOutput:
        """One control step; target_cov the estimator's 5x5 (north, east, heading, speed,
        yaw_rate) covariance or None. Raises ValueError on non-finite input."""
        check_finite(own, target, dt_s)
        if target_cov is not None and not np.all(np.isfinite(target_cov)):
            raise ValueError("non-finite target covariance")
        tgt = limits.stationary_target(target, self.limit_params)
        x0 = self._initial_state(own, dt_s)
        if self._u_last is None:
            self._u_last = x0[[1, 4]]
        d_now, e2_now = line_of_sight(own, tgt)
        if self._far_from_band(d_now):
            return self._fall_back(own, tgt, dt_s, "")  # far: the paper's law is this regime
        relative = replace(tgt, north=tgt.north - own.north, east=tgt.east - own.east)
        car = predict_car(relative, target_cov, self.qp.t_nodes_s, self._turn_decay(tgt.yaw_rate, dt_s))
        ref = self._reference(own, x0, dt_s)
        u_last = self._u_last
        result = self.qp.solve(x0, car, ref, u_last, self._r_last, dt_s, own.yaw)
        if isinstance(result, str):
            out = self._fall_back(own, tgt, dt_s, result)
            if result.startswith(SOLVER_LATE):
                return replace(out, diagnostics={**out.diagnostics, "solver_late": 1.0})
            return out
        if self._opens_distance(own, tgt, result, u_last):
            return self._fall_back(own, tgt, dt_s, f"plan opens the distance (d {d_now:.0f} m)")
        self.plan, self._plan_origin = result, (own.north, own.east, own.yaw)
        un, ue, r = (float(v) for v in result.inputs[0, :INPUTS])
        self._u_last, self._r_last = np.array([un, ue]), r
        c, s = math.cos(own.yaw), math.sin(own.yaw)
        return ControlOutput(
            vx=c * un + s * ue,
            vy=-s * un + c * ue,
            yaw_rate=r,
            distance_m=d_now,
            bearing_body_rad=e2_now,
            diagnostics={
                "e1": self.params.R - d_now,
                "d_horizon_m": float(result.distance_m[-1]),
                "iterations": float(result.iterations),
            },
            fallback="",
        )
