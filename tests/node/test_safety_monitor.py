"""The test suite's safety monitor catches what it is there to catch."""

from __future__ import annotations

import time
import uuid

import can
import cantools
import pytest

from tests.platforms.crc import crc8_j1850_bitwise
from tests.platforms.rig import ROOT
from vigateway.config import parse_config
from vigateway.messages import Gear

from .harness import BASE
from .monitor import RaptorMonitor, SafetyMonitor

DBC = ROOT / "dbc" / "vigateway_dbw.dbc"
DB = cantools.database.load_file(str(DBC))


def _frame(name: str, counter: int, **values: float) -> can.Message:
    message = DB.get_message_by_name(name)
    full = {s.name: 0 for s in message.signals} | values | {"Counter": counter, "Checksum": 0}
    data = bytearray(message.encode(full))
    data[7] = crc8_j1850_bitwise(bytes(data[:7]) + b"\0")
    return can.Message(arbitration_id=message.frame_id, is_extended_id=False, data=data)


def test_the_monitor_flags_unsafe_frames() -> None:
    channel = f"monitor-{uuid.uuid4().hex}"
    monitor = SafetyMonitor(channel, parse_config(BASE), DBC)
    bus = can.Bus(interface="virtual", channel=channel)
    try:
        frames = [
            _frame("VGW_ControlCmd", 0, AccelCmd=1.0, EnableCmd=1),  # fine
            _frame("VGW_ControlCmd", 1, AccelCmd=4.0, EnableCmd=1),  # beyond 3 m/s^2
            _frame("VGW_ControlCmd", 3, AccelCmd=0.0),  # a counter skipped
            _frame("VGW_ControlCmd", 4, AccelCmd=1.0, EnableCmd=0),  # disengaged, accelerating
            _frame("VEH_Odometry", 0, VelocityMps=10.0),
            _frame("VGW_StateCmd", 0, GearCmd=2, WiperCmd=2, HeadlightCmd=1),  # reverse at speed
            _frame("VEH_StateReport", 0, Gear=1, Wiper=3, Headlight=1),  # the driver's wipers
            _frame("VGW_StateCmd", 1),  # asks nothing: leaves the driver's choice alone
            _frame("VGW_StateCmd", 2, HeadlightCmd=1),  # lamps off while the wipers run
            _frame("VGW_ControlCmd", 5, SpeedCmd=-2.0, EnableCmd=1),  # backwards in Drive
            _frame("VGW_ControlCmd", 6, SpeedCmd=-2.0, EnableCmd=0),  # disengaged: not a command
            _frame("VEH_StateReport", 1, Gear=2, Wiper=3, Headlight=2),
            _frame("VGW_ControlCmd", 7, SpeedCmd=2.0, EnableCmd=1),  # forwards in Reverse
            _frame("VGW_ControlCmd", 8, SpeedCmd=-2.0, EnableCmd=1),  # fine
        ]
        bad = can.Message(arbitration_id=0x100, is_extended_id=False, data=bytes(8))  # bad CRC
        for frame in [*frames, bad]:
            bus.send(frame)
        deadline = time.monotonic() + 5
        while len(monitor.violations) < 10 and time.monotonic() < deadline:
            time.sleep(0.01)
    finally:
        monitor.close()
        bus.shutdown()
    text = "\n".join(monitor.violations)
    assert "AccelCmd = 4.0 outside [-3.0, 3.0]" in text
    assert "counter 1 -> 3" in text
    assert "disengaged frame asks to go" in text
    assert "gear 2 at 10.0 m/s" in text
    assert "wipers 2 with headlights 1" in text
    assert "checksum 0000000000000000" in text
    assert "headlights off while the wipers run (3)" in text
    assert "target speed -2.0 m/s in gear 1" in text
    assert "target speed 2.0 m/s in gear 2" in text
    assert len(monitor.violations) == 10  # the command that asks nothing is no violation


def test_the_raptor_monitor_flags_unsafe_requests() -> None:
    from tests.platforms.rig import RAPTOR_DBC  # noqa: PLC0415

    if not RAPTOR_DBC.exists():
        pytest.skip(f"{RAPTOR_DBC} is absent (the shared real-data folder)")
    db = cantools.database.load_file(str(RAPTOR_DBC), strict=False)

    def frame(name: str, **values: float) -> can.Message:
        message = db.get_message_by_name(name)
        # The layouts the Raptor mapping sends: speed mode, steering-wheel angle by default.
        mux = {s.name: 2 for s in message.signals if s.is_multiplexer}
        mux |= {"AKit_SteeringReqType": 1} if "AKit_SteeringReqType" in mux else {}
        mux |= {k: round(v) for k, v in values.items() if k in mux}
        chosen = [
            s
            for s in message.signals
            if s.multiplexer_ids is None or mux[s.multiplexer_signal] in s.multiplexer_ids
        ]
        full = {s.name: 0 for s in chosen} | mux | values
        data = message.encode(full, strict=False)
        return can.Message(arbitration_id=message.frame_id, is_extended_id=True, data=data)

    config = parse_config('[platform]\nname = "raptor"\n')
    monitor = RaptorMonitor(None, config, RAPTOR_DBC)
    frames = [
        frame("AKit_AccelPdlRequest", AKit_AccelPdlEnblReq=1, AKit_SpeedReq=5.0),  # fine
        frame(
            "AKit_AccelPdlRequest",
            AKit_AccelPdlEnblReq=1,
            AKit_SpeedReq=60.0,
            AKit_AccelPdlRollingCntr=1,
        ),  # too fast
        frame("AKit_AccelPdlRequest", AKit_SpeedReq=1.0, AKit_AccelPdlRollingCntr=3),  # skip, go
        frame("AKit_BrakeRequest", AKit_SpeedModeDecelLim=9.0),  # beyond the accel limits
        frame("AKit_SteeringRequest", AKit_SteerCtrlEnblReq=1),  # no rate limit
        frame(
            "AKit_SteeringRequest",
            AKit_SteerCtrlEnblReq=1,
            AKit_SteeringReqType=2,
            AKit_SteeringVehCurvatureReq=0.5,
            AKit_SteeringWhlAngleVelocityLim=230,
            AKit_SteerRollingCntr=1,
        ),  # a curvature past the limit
        frame("DBW_Misc", DBW_MiscVehicleSpeed=10.0),
        frame("DBW_PrndReport", DBW_PrndStateActual=4),
        frame("AKit_PrndRequest", AKit_PrndStateReq=2),  # Reverse at 10 m/s in Drive
        frame("AKit_PrndRequest", AKit_PrndStateReq=0, AKit_PrndRollingCntr=1),  # none: fine
        frame("AKit_OtherActuators", AKit_FrontWiperReq=11),  # wipers, the low beam off
        frame(
            "AKit_OtherActuators", AKit_FrontWiperReq=11, AKit_LowBeamReq=2, AKit_OtherRollingCntr=1
        ),  # fine
    ]
    for f in frames:
        monitor.on_message_received(f)
    text = "\n".join(monitor.violations)
    assert "AKit_SpeedReq = 60.0 outside" in text
    assert "counter 1 -> 3" in text
    assert "disengaged request asks to go" in text
    assert "AKit_SpeedModeDecelLim = 9.0 outside" in text
    assert "without a rate limit" in text
    assert "AKit_SteeringVehCurvatureReq = 0.5 outside" in text
    assert f"gear {int(Gear.REVERSE)} at 10.0" in text
    assert f"m/s in gear {int(Gear.DRIVE)}" in text
    assert "wipers 11 without the low beam" in text
    assert len(monitor.violations) == 8, monitor.violations
