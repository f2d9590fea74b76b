"""A hostile ROS 2 node: what a broken or malicious participant puts on Autoware's topics.

    python -m tests.ros2.hostile --domain 7 SCENARIO

``nan``: Control with NaN and infinite fields; ``garbage``: samples of the right type whose
bytes are not its CDR (cut short, random); ``wrong_layout``: a type with Control's name and
another layout, with a 64 KiB string; ``flood``: valid Control as fast as it goes (about 23,000
writes a second, unmatched, on the machine this was written on) for two seconds;
``engage_flood``: ``Engage(false)`` the same way (a disengage of a car that is not engaged);
``unknown_codes``: a gear, turn-indicator and hazard-light code that Autoware does not define;
``emergency_pulse``: an emergency request and its end, back to back. It prints ``{"sent": N}``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import sys
import time
from typing import Any

from cyclonedds.core import DDSException
from cyclonedds.domain import DomainParticipant
from cyclonedds.idl import types as t
from cyclonedds.pub import DataWriter
from cyclonedds.qos import Policy, Qos
from cyclonedds.topic import Topic
from cyclonedds.util import duration

from tests.ros2.msgdefs import _struct, dds_types
from tests.ros2.standin import control

QOS = Qos(
    Policy.Reliability.Reliable(duration(seconds=1)),
    Policy.Durability.Volatile,
    Policy.History.KeepLast(1),
)
CONTROL = "autoware_control_msgs/msg/Control"
V = "autoware_vehicle_msgs"


# Control's DDS name, another layout (built from real types: this module's annotations are text).
WrongControl = _struct(
    "autoware_control_msgs/msg/Control",
    "autoware_control_msgs::msg::dds_::Control_",
    [
        ("text", str, dataclasses.field(default="")),
        ("number", t.float64, dataclasses.field(default=0.0)),
    ],
)


def main() -> int:  # noqa: PLR0912, PLR0915 (one branch per scenario)
    parser = argparse.ArgumentParser()
    parser.add_argument("--domain", type=int, required=True)
    parser.add_argument("scenario")
    args = parser.parse_args()
    types = dds_types("universe")
    dp = DomainParticipant(args.domain)

    def writer(name: str, ros_type: str | type) -> DataWriter[Any]:
        kind = types[ros_type] if isinstance(ros_type, str) else ros_type
        return DataWriter(dp, Topic(dp, name, kind), QOS)

    time.sleep(1.5)  # discovery
    sent = refused = 0
    if args.scenario == "nan":
        w = writer("rt/control/command/control_cmd", CONTROL)
        for bad in (math.nan, math.inf, -math.inf):
            for field in ("speed", "accel"):
                values = {"speed": 5.0, "accel": 1.0} | {field: bad}
                w.write(control(types, "universe", **values))
                sent += 1
                time.sleep(0.05)
    elif args.scenario == "garbage":
        w = writer("rt/control/command/control_cmd", CONTROL)
        good = types[CONTROL]().serialize()
        for payload in (good[:4], good[:9], good[:-1], os.urandom(3), b"\x00\x01\x00\x00"):
            sample = types[CONTROL]()
            # The writer sends what serialize returns: here, bytes that are not the CDR.
            sample.serialize = lambda *_a, _p=payload, **_k: _p
            try:
                w.write(sample)
            except DDSException:
                refused += 1  # Cyclone DDS checks the bytes before they go out
            else:
                sent += 1
            time.sleep(0.05)
    elif args.scenario == "wrong_layout":
        w = writer("rt/control/command/control_cmd", WrongControl)
        for _ in range(10):
            w.write(WrongControl("x" * 65536, 1e308))
            sent += 1
            time.sleep(0.05)
    elif args.scenario == "flood":
        w = writer("rt/control/command/control_cmd", CONTROL)
        sample = control(types, "universe", speed=5.0, accel=1.0)
        end = time.monotonic() + 2.0
        while time.monotonic() < end:
            w.write(sample)
            sent += 1
    elif args.scenario == "engage_flood":
        w = writer("rt/vehicle/engage", f"{V}/msg/Engage")
        stamp = types["builtin_interfaces/msg/Time"]
        sample = types[f"{V}/msg/Engage"](stamp=stamp(sec=1, nanosec=0), engage=False)
        end = time.monotonic() + 2.0
        while time.monotonic() < end:
            w.write(sample)
            sent += 1
    elif args.scenario == "emergency_pulse":
        kind = types["tier4_vehicle_msgs/msg/VehicleEmergencyStamped"]
        # A writer that keeps its samples (with keep-last-1 DDS itself may deliver the last only).
        keeps = Qos(
            Policy.Reliability.Reliable(duration(seconds=1)),
            Policy.Durability.Volatile,
            Policy.History.KeepLast(16),
        )
        w = DataWriter(dp, Topic(dp, "rt/control/command/emergency_cmd", kind), keeps)
        time.sleep(1.0)  # matched
        stamp = types["builtin_interfaces/msg/Time"]
        # The first wakes the link; the pulse comes while it waits its turn: one take.
        for on in (False, True, False):
            w.write(kind(stamp=stamp(sec=1, nanosec=0), emergency=on))
            sent += 1
    elif args.scenario == "unknown_codes":
        stamp = types["builtin_interfaces/msg/Time"]
        for topic, ros_type, code in (
            ("rt/control/command/gear_cmd", f"{V}/msg/GearCommand", 99),
            ("rt/control/command/turn_indicators_cmd", f"{V}/msg/TurnIndicatorsCommand", 7),
            ("rt/control/command/hazard_lights_cmd", f"{V}/msg/HazardLightsCommand", 200),
        ):
            w = writer(topic, ros_type)
            time.sleep(0.5)
            w.write(types[ros_type](stamp=stamp(sec=0, nanosec=0), command=code))
            sent += 1
    else:
        parser.error(f"unknown scenario {args.scenario}")
    time.sleep(1.0)  # delivered before the participant goes
    print(json.dumps({"sent": sent, "refused": refused}), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
