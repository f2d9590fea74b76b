"""A stand-in Autoware node: plain Cyclone DDS, its types built from the upstream ``.msg`` texts.

It does what Autoware does to a vehicle interface: asks ``/control/control_mode_request`` for
AUTONOMOUS (as an ``rmw_cyclonedds`` client: the request header, the reply matched by it), sends
``GearCommand`` DRIVE (transient local, and again at 10 Hz) and ``Control`` at 30 Hz, reads
``VelocityReport`` and the gateway's safety reports; then falls silent (or asks for an emergency
stop) and waits for ``HazardLightsReport`` ENABLE. It prints one JSON line per event. The DDS
configuration comes from ``CYCLONEDDS_URI``.

    python -m tests.ros2.standin --domain 7 --generation universe --drive 4
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from typing import Any

from cyclonedds.domain import DomainParticipant
from cyclonedds.pub import DataWriter
from cyclonedds.qos import Policy, Qos
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic
from cyclonedds.util import duration

from tests.ros2.msgdefs import PACKAGES, dds_types

RELIABLE = Policy.Reliability.Reliable(duration(seconds=1))
VOLATILE = Qos(RELIABLE, Policy.Durability.Volatile, Policy.History.KeepLast(1))
LATCHED = Qos(RELIABLE, Policy.Durability.TransientLocal, Policy.History.KeepLast(1))
DRIVE, HAZARD_ENABLE, AUTONOMOUS = 2, 2, 1


def say(event: str, **values: object) -> None:
    print(json.dumps({"event": event, **values}), flush=True)


def stamp(ty: Any) -> Any:
    sec, ns = divmod(time.time_ns(), 1_000_000_000)
    return ty(sec=sec, nanosec=ns)


def control(types: dict[str, Any], generation: str, speed: float, accel: float) -> Any:
    pkg = PACKAGES[generation][0]
    t = stamp(types["builtin_interfaces/msg/Time"])
    if generation == "universe":
        lat = types[f"{pkg}/msg/Lateral"](stamp=t, control_time=t, steering_tire_angle=0.02)
        lon = types[f"{pkg}/msg/Longitudinal"](
            stamp=t,
            control_time=t,
            velocity=speed,
            acceleration=accel,
            is_defined_acceleration=True,
        )
        return types[f"{pkg}/msg/Control"](stamp=t, control_time=t, lateral=lat, longitudinal=lon)
    lat = types[f"{pkg}/msg/AckermannLateralCommand"](stamp=t, steering_tire_angle=0.02)
    lon = types[f"{pkg}/msg/LongitudinalCommand"](stamp=t, speed=speed, acceleration=accel)
    return types[f"{pkg}/msg/AckermannControlCommand"](stamp=t, lateral=lat, longitudinal=lon)


def main() -> int:  # noqa: PLR0912, PLR0915 (one scenario, in order)
    parser = argparse.ArgumentParser()
    parser.add_argument("--domain", type=int, required=True)
    parser.add_argument("--generation", choices=sorted(PACKAGES), default="universe")
    parser.add_argument("--drive", type=float, default=4.0, help="seconds of Control at 30 Hz")
    parser.add_argument("--timeout", type=float, default=30.0)
    parser.add_argument("--accel", type=float, default=1.5, help="the commanded acceleration")
    parser.add_argument(
        "--end",
        choices=["silence", "emergency"],
        default="silence",
        help="fall silent, or keep commanding and ask for an emergency stop",
    )
    parser.add_argument(
        "--clear",
        action="store_true",
        help="after the hazards: end the request, then clear the held stop through the service",
    )
    args = parser.parse_args()
    types = dds_types(args.generation)
    control_pkg, vehicle, _ = PACKAGES[args.generation]
    dp = DomainParticipant(args.domain)

    def topic(name: str, ros_type: str) -> Topic[Any]:
        return Topic(dp, name, types[ros_type])

    control_name = "AckermannControlCommand" if args.generation == "auto" else "Control"
    control_w = DataWriter(
        dp, topic("rt/control/command/control_cmd", f"{control_pkg}/msg/{control_name}"), VOLATILE
    )
    gear_w = DataWriter(
        dp, topic("rt/control/command/gear_cmd", f"{vehicle}/msg/GearCommand"), LATCHED
    )
    velocity_r = DataReader(
        dp, topic("rt/vehicle/status/velocity_status", f"{vehicle}/msg/VelocityReport"), VOLATILE
    )
    hazard_r = DataReader(
        dp,
        topic("rt/vehicle/status/hazard_lights_status", f"{vehicle}/msg/HazardLightsReport"),
        VOLATILE,
    )
    reports_r = DataReader(
        dp, topic("rt/vehicle/vigateway/safety_report", "std_msgs/msg/String"), VOLATILE
    )
    emergency_w = DataWriter(
        dp,
        topic("rt/control/command/emergency_cmd", "tier4_vehicle_msgs/msg/VehicleEmergencyStamped"),
        VOLATILE,
    )
    client = Qos(
        RELIABLE,
        Policy.Durability.Volatile,
        Policy.History.KeepAll,
        Policy.Userdata(b"clientid=standin;"),
    )
    request_w = DataWriter(
        dp,
        topic(
            "rq/control/control_mode_requestRequest", f"{vehicle}/srv/ControlModeCommand_Request"
        ),
        client,
    )
    reply_r = DataReader(
        dp,
        topic("rr/control/control_mode_requestReply", f"{vehicle}/srv/ControlModeCommand_Response"),
        client,
    )
    guid = request_w.instance_handle & (2**64 - 1)  # the binding gives it signed
    request = types[f"{vehicle}/srv/ControlModeCommand_Request"]
    deadline = time.monotonic() + args.timeout
    # Engage through the service: ask until the reply for our request comes.
    seq, success = 0, None
    while success is None:
        if time.monotonic() > deadline:
            say("error", what="no reply from the control-mode service")
            return 1
        seq += 1
        request_w.write(
            request(
                guid=guid,
                seq=seq,
                stamp=stamp(types["builtin_interfaces/msg/Time"]),
                mode=AUTONOMOUS,
            )
        )
        end = time.monotonic() + 0.5
        while success is None and time.monotonic() < end:
            for reply in reply_r.take(10):
                if reply.guid == guid and reply.seq == seq:
                    success = bool(reply.success)
            time.sleep(0.01)
    say("engaged", success=success, seq=seq)
    gear = types[f"{vehicle}/msg/GearCommand"]
    time_type = types["builtin_interfaces/msg/Time"]
    gear_w.write(gear(stamp=stamp(time_type), command=DRIVE))
    top, start, last_gear = 0.0, time.monotonic(), 0.0
    reports: set[str] = set()
    while time.monotonic() - start < args.drive:
        now = time.monotonic()
        if now - last_gear >= 0.1:
            gear_w.write(gear(stamp=stamp(time_type), command=DRIVE))
            last_gear = now
        control_w.write(control(types, args.generation, speed=6.0, accel=args.accel))
        for report in velocity_r.take(10):
            top = max(top, float(report.longitudinal_velocity))
        for text in reports_r.take(10):
            reports.add(json.loads(text.data)["report"])
        time.sleep(1 / 30)
    say("drove", top_mps=round(top, 3), reports=sorted(reports))
    # Silent now (or commanding on, with the emergency asked for): the vehicle interface must
    # stop the car with the hazards on.
    emergency = types["tier4_vehicle_msgs/msg/VehicleEmergencyStamped"]
    while time.monotonic() < deadline:
        if args.end == "emergency":
            control_w.write(control(types, args.generation, speed=6.0, accel=args.accel))
            emergency_w.write(emergency(stamp=stamp(time_type), emergency=True))
        for report in hazard_r.take(10):
            if report.report == HAZARD_ENABLE:
                say("hazards")
                return clear(dp, types, time_type, emergency_w, deadline) if args.clear else 0
        time.sleep(1 / 30)
    say("error", what="no HazardLightsReport ENABLE")
    return 1


def _levels(diagnostics_r: DataReader[Any]) -> dict[str, int]:
    """The levels of the newest DiagnosticArray, by status name."""
    arrays = diagnostics_r.take(10)
    return {s.name: int(s.level) for s in arrays[-1].status} if arrays else {}


def clear(dp: Any, types: dict[str, Any], time_type: Any, emergency_w: Any, deadline: float) -> int:
    """End the request, read /diagnostics, and clear the held stop through the service."""
    diagnostics_r = DataReader(
        dp, Topic(dp, "rt/diagnostics", types["diagnostic_msgs/msg/DiagnosticArray"]), VOLATILE
    )
    emergency = types["tier4_vehicle_msgs/msg/VehicleEmergencyStamped"]
    client = Qos(
        RELIABLE, Policy.Durability.Volatile, Policy.History.KeepAll,
        Policy.Userdata(b"clientid=standin-clear;"),
    )  # fmt: skip
    name = "vehicle/vigateway/clear_emergency"
    request_w = DataWriter(
        dp, Topic(dp, f"rq/{name}Request", types["std_srvs/srv/Trigger_Request"]), client
    )
    reply_r = DataReader(
        dp, Topic(dp, f"rr/{name}Reply", types["std_srvs/srv/Trigger_Response"]), client
    )
    guid = request_w.instance_handle & (2**64 - 1)
    request = types["std_srvs/srv/Trigger_Request"]
    replies: list[tuple[bool, str]] = []
    seq, levels, asked, when_asked = 0, {}, 0.0, {}
    while time.monotonic() < deadline:
        emergency_w.write(emergency(stamp=stamp(time_type), emergency=False))
        levels = _levels(diagnostics_r) or levels
        held = levels.get("vigateway: emergency stop") == ERROR
        if held and time.monotonic() - asked > 0.5:  # held: ask for the clear, again if refused
            seq, asked, when_asked = seq + 1, time.monotonic(), levels
            request_w.write(request(guid=guid, seq=seq))
        for reply in reply_r.take(10):
            if reply.guid == guid:
                replies.append((bool(reply.success), str(reply.message)))
                if reply.success:
                    say("cleared", held=when_asked, after=levels, replies=replies)
                    return 0
        time.sleep(0.1)
    say("error", what="no clear", levels=levels, replies=replies)
    return 1


ERROR = 2
"""``diagnostic_msgs/DiagnosticStatus.ERROR``."""


if __name__ == "__main__":
    sys.exit(main())
