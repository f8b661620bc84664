"""sim_bridge: the MAVLink loopback plant that stands in for vehicle, camera, gimbal and target.

Never imports companion. The plant speaks MAVLink 2 over UDP/TCP on 127.0.0.1 like PX4 SITL
or ArduCopter SITL: sysid 1; autopilot compid 1, camera compid 100, gimbal compid 154.

Vehicle: each flavour flies its autopilot's own inner loops on its SITL's airframe, calibrated
on recordings of the real SITLs (sim_bridge.models.px4_multirotor: PX4 v1.14 OFFBOARD on SIH;
sim_bridge.models.ardupilot_multirotor: ArduCopter 4.7 GUIDED on SITL's quad; a shared
rigid-body core in sim_bridge.models.vehicle). ``python -m sim_bridge.conformance`` replays the
recordings into the plant and compares; docs/plant.md has the models, parameters and table.
The scenario's [vehicle] limits are the airframe knob (None: the recorded SITL airframe). The
paper's idealised first-order loop is sim_bridge.models.ideal_multirotor, for `companion paper`.

Async API (all names exported here)::

    from sim_bridge import Plant, PlantConfig, run_plant, load_scenario
    from sim_bridge.scenario import find_scenario

    scenario = load_scenario(find_scenario("sudden-turn"))
    cfg = PlantConfig(
        autopilot="px4",                 # "px4" | "ardupilot"
        listen="udp:127.0.0.1:0",        # bind (port 0: any free port) ; or "tcp:127.0.0.1:0"
        out=("127.0.0.1:14540",),        # UDP destinations that always get the output
        speedup=10.0,                    # plant time runs 10x the wall; or lockstep=True
        lockstep=False, answer_timeout_s=0.05, start_timeout_s=30.0,
        start_airborne=True,             # armed at [vehicle].alt in AUTO.LOITER / LOITER
        duration_s=None,                 # None: the scenario's
        signing_key=None,                # 32 bytes: MAVLink 2 signing (sim_bridge.signing)
    )
    plant = Plant(scenario, cfg)
    await plant.start(trace_path=None)   # binds; plant.bound_port (and plant.out_port for TCP)
    report = await plant.run_until_done()   # flies 0..duration_s, returns the report dict
    await plant.stop()
    # or: report = await run_plant(scenario, cfg, report_path="r.json", trace_path="t.csv",
    #                              on_started=lambda p: print(p.bound_port))

    plant.truth          # report.Sample of the last step: t_s, mode, armed, offboard,
                         #   vehicle (VehicleState), target (TargetTruth), in_view, pan_rad, tilt_rad
    plant.counters       # Counter: bad_packets, bad_bytes, parse_exceptions, handler_errors,
                         #   signature_rejected (signing on: unsigned, wrong key, replayed),
                         #   in_<MSGTYPE>, dropped_link_down, event_<kind>, ...
    plant.refused        # Counter of refused setpoints by reason: frame, mode, nonfinite, absurd, type_mask
    plant.autopilot      # the flavour: .mode, .armed, .mode_history, .in_offboard
    plant.done           # asyncio.Event, set when the timeline has reached duration_s
    await plant.wait_until(lambda p: p.autopilot.mode == "OFFBOARD", timeout_s=5.0)

Defaults when listen/out are None: PX4 binds udp:0.0.0.0:14580 and sends to 127.0.0.1:14540
(so ``udpin://0.0.0.0:14540`` works for the app and MAVSDK); ArduPilot serves tcp:0.0.0.0:5760
and sends UDP to 127.0.0.1:14550 from an extra socket (replies to it are read too). A UDP
listen socket also answers every peer that wrote to it, so several clients (a GCS) can join.

Time: scenario time t = 0 at plant start; the target drives from then on; time_boot_ms is
plant time. The state streams as the flavour's autopilot sends it (sim_bridge.autopilot.timing:
PX4 every 20 ms stamped on EKF2's 8 ms grid, so 16 and 24 ms apart, its clock at 0.981 of the
wall in real time; ArduPilot every 20 ms with host jitter), and the physics steps once per state,
from its stamp to the next. Lockstep contract: after the LOCAL_POSITION_NED stamped T_k the
plant waits for a SET_POSITION_TARGET_LOCAL_NED stamped time_boot_ms >= T_k (or
answer_timeout_s wall), applies the latest setpoint and steps to T_k+1. Detections due at a step
are sent before that step's state. PX4's link also carries what the real one does that a client
may trip on: ATTITUDE_QUATERNION, TIMESYNC requests, PING, and messages pymavlink's dialects do
not define (decoded as UNKNOWN_<id>).

Camera: a pinhole on a pan-tilt mount fixed to the airframe (not stabilised), starting at the
scenario's pan/tilt (default pan 0, tilt 45 deg down). It obeys GIMBAL_MANAGER_SET_PITCHYAW and
MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW (pitch negative down = mount tilt relative to the airframe;
yaw relative to the nose unless YAW_LOCK / YAW_IN_EARTH_FRAME). Each image or geo detection is
preceded by a GIMBAL_DEVICE_ATTITUDE_STATUS from compid 154 whose time_boot_ms is the capture
time and whose q is the camera attitude at capture in MAVLink's vehicle frame (earth frame
turned by the heading: it includes the airframe's roll and pitch; camera x = optical axis, y =
image right, z = image down; delta_yaw = mount pan). CAMERA_TRACKING_IMAGE_STATUS point_x/y are
normalised (0..1, x right, y down) and CAMERA_TRACKING_GEO_STATUS carries lat/lon/alt, velocity
and accuracies; both from compid 100. FOLLOW_TARGET (compid 100) has its own timestamp (capture
time, ms). The same gimbal status also streams at 10 Hz with the current pose.

Report (after settle_s): see sim_bridge.report; ``link`` and ``wall`` (latency_ms p50/p99,
speedup_achieved) are the only parts that depend on wall-clock timing.
"""

from __future__ import annotations

from sim_bridge.scenario import Scenario, ScenarioError, load_scenario
from sim_bridge.server import Plant, PlantConfig, run_plant

__all__ = ["Plant", "PlantConfig", "Scenario", "ScenarioError", "load_scenario", "run_plant"]
