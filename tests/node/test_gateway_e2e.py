"""End to end: the stack (a client), the gateway and the simulated vehicle on a virtual bus."""

from __future__ import annotations

import asyncio
import dataclasses
import math
import os
import socket
import stat
from pathlib import Path

import can
import msgspec
import pytest

from vigateway.errors import BusError
from vigateway.link import protocol
from vigateway.link.client import GatewayClient
from vigateway.messages import (
    AckermannControlCommand,
    Blinker,
    Gear,
    Headlight,
    RawControlCommand,
    VehicleStateCommand,
    Wiper,
)
from vigateway.platforms.interface import FrameSender
from vigateway.safety.supervisor import Phase, StopReason
from vigateway.sim.ecu import ENABLE_TIMEOUT_NS

from .harness import captured_logs, drive, loop_ns, running

pytestmark = [pytest.mark.asyncio, pytest.mark.looptime(start=1000)]


async def test_engage_drive_and_reports_come_back() -> None:
    async with running() as rig, rig.streaming():
        rig.engage()
        await asyncio.sleep(2.5)
        model = rig.ecu.model
        assert rig.gateway.platform.engaged
        assert model.velocity_mps > 2.0
        rig.client.drain()
        odometry = await rig.client.wait_for("vehicle_odometry")
        assert odometry["velocity_mps"] == pytest.approx(model.velocity_mps, abs=0.3)
        state = await rig.client.wait_for("vehicle_state_report")
        assert state["gear"] == Gear.DRIVE
        status = await rig.client.wait_for("status")
        assert status["engaged"] is True
        assert status["phase"] == "active"
        extras = await rig.client.wait_for("platform_report")
        assert extras["dbw_engaged"] is True
        assert extras["values"]["wheel_speed_fl_radps"] > 0


async def test_nothing_drives_the_car_before_engage() -> None:
    async with running() as rig:
        await rig.stream(1.0)
        assert not rig.gateway.platform.engaged
        assert rig.ecu.model.velocity_mps == 0.0
        assert all(f.enable is False for f in rig.ecu.last_decoded.values() if f.enable is not None)


async def test_clamps_are_applied_and_reported() -> None:
    async with running() as rig:
        await rig.engage_and_drive(0.5)
        # Long enough for the envelope to move the angle and the acceleration there (1 rad/s,
        # 5 m/s^3): the clamps are the state machine's, the envelope only paces them.
        await rig.stream(1.0, lambda: drive(speed=10.0, accel=6.0, steer=0.8))
        report = await rig.client.wait_for(
            "safety_report",
            lambda m: m["field"] == "acceleration" and m["report"] == "clamp_past_threshold",
            timeout=2,
        )
        assert (report["requested"], report["applied"]) == (6.0, 3.0)
        sent = rig.ecu.last_decoded["VGW_ControlCmd"].values
        assert sent["accel_mps2"] == pytest.approx(3.0)
        assert sent["steer_rad"] == pytest.approx(0.331, abs=1e-4)


async def test_park_at_speed_is_removed_and_wipers_bring_headlights() -> None:
    async with running() as rig:
        rig.engage()
        await rig.stream(2.5)
        assert rig.ecu.model.velocity_mps > 1.0
        rig.client.send(VehicleStateCommand(gear=Gear.PARK, wiper=Wiper.LOW))
        await rig.stream(0.6)
        kinds = {m.get("report") for m in rig.client.drain() if m["type"] == "safety_report"}
        assert {"remove_gear_command", "wipers_on_headlights_on"} <= kinds
        model = rig.ecu.model
        assert model.gear == Gear.DRIVE
        assert (model.wiper, model.headlight) == (Wiper.LOW, Headlight.ON)


async def test_stale_commands_stop_the_car_with_hazards_then_resume_by_the_rule() -> None:
    async with running() as rig:
        rig.engage()
        await rig.stream(3.0)
        assert rig.ecu.model.velocity_mps > 2.5
        silent_at = asyncio.get_running_loop().time()
        await rig.until(lambda: rig.gateway.supervisor.phase is Phase.STOPPING, timeout=2)
        assert asyncio.get_running_loop().time() - silent_at < 1.0
        assert rig.gateway.supervisor.reason is StopReason.STALE_COMMANDS
        await rig.until(lambda: rig.ecu.model.blinker == Blinker.HAZARD, timeout=2)
        await rig.until(lambda: rig.gateway.supervisor.phase is Phase.HOLDING, timeout=10)
        await rig.until(lambda: rig.ecu.model.velocity_mps == 0.0, timeout=3)
        assert rig.ecu.model.gear == Gear.DRIVE
        # Fresh commands alone do not take control back ...
        await rig.stream(0.5)
        assert rig.gateway.supervisor.phase is Phase.HOLDING
        assert rig.ecu.model.velocity_mps == 0.0
        # ... an explicit engage with fresh commands does.
        rig.engage()
        await rig.stream(1.0)
        assert rig.gateway.supervisor.phase is Phase.ACTIVE
        assert rig.ecu.model.velocity_mps > 0.2


async def test_old_and_out_of_order_stamps_are_dropped() -> None:
    async with running() as rig:
        now = loop_ns()
        rig.client.send(drive())
        rig.client.send(dataclasses.replace(drive(), stamp_ns=now - 10**9))
        error = await rig.client.wait_for("error")
        assert error["code"] == "old_data"
        newest = loop_ns()
        rig.client.send(dataclasses.replace(drive(), stamp_ns=newest))
        rig.client.send(dataclasses.replace(drive(), stamp_ns=newest - 1000))
        error = await rig.client.wait_for("error")
        assert error["code"] == "out_of_order"
        assert rig.gateway.counts["old_data"] == 1
        assert rig.gateway.counts["out_of_order"] == 1


BAD = [
    (b"not json at all", "malformed"),
    (b'{"type": "teleport"}', "unknown_type"),
    (b'{"speed": 3}', "missing_type"),
    (b'{"type": "ackermann_control_command", "longitudinal": {"speed": 1e400}}', "invalid"),
    (b'{"type": "ackermann_control_command", "wheels": 4}', "invalid"),
    (msgspec.msgpack.encode({"type": "vehicle_state_command", "gear": math.nan}), "invalid"),
    (
        msgspec.msgpack.encode(
            {"type": "ackermann_control_command", "longitudinal": {"acceleration": math.nan}}
        ),
        "invalid",
    ),
    (b'{"type": "mode_change_request", "mode": 7}', "invalid"),
    (b'{"type": "mode_change_request", "mode": 2, "mode": 1}', "malformed"),  # which one?
    (
        b'{"type": "ackermann_control_command", "lateral": '
        b'{"steering_tire_angle": 0.0, "steering_tire_angle": 0.3}}',
        "malformed",
    ),
    (b'{"type": "vehicle_control_command"}', "wrong_control_kind"),
    (b'{"type": "vehicle_state_command", "horn": true}', "feature_not_enabled"),
    (b"{" + b" " * 5000 + b"}", "oversize"),
]


@pytest.mark.parametrize(("datagram", "code"), BAD)
async def test_each_bad_datagram_gets_its_error_and_changes_nothing(
    datagram: bytes, code: str
) -> None:
    async with running() as rig:
        await rig.engage_and_drive(0.5)
        before = rig.gateway.intake.control
        rig.client.drain()
        rig.client.send_bytes(datagram)
        error = await rig.client.wait_for("error")
        assert error["code"] == code
        assert error["reason"]
        assert rig.gateway.intake.control == before
        assert rig.gateway.link.counts[f"rejected_{code}"] == 1


async def test_a_flood_is_rate_limited_and_every_datagram_is_accounted_for() -> None:
    async with running(link={"max_rate_hz": 50.0}) as rig:
        for _ in range(200):
            rig.client.send(drive())
        await asyncio.sleep(0.3)
        counts = rig.gateway.link.counts
        assert counts["rejected_rate_limited"] > 100
        rejected = sum(v for k, v in counts.items() if k.startswith("rejected_"))
        assert counts["accepted"] + rejected + counts["subscribe"] == counts["datagrams"]


async def test_a_failing_bus_is_critical_and_stops_the_car() -> None:
    failing = {"on": False}

    def wrap(send: FrameSender) -> FrameSender:
        def maybe(frame: can.Message) -> None:
            if failing["on"]:
                raise BusError("the controller went bus-off")
            send(frame)

        return maybe

    async with running(wrap_send=wrap) as rig, rig.streaming():
        rig.engage()
        await asyncio.sleep(1.5)
        failing["on"] = True
        # The stack keeps sending: the stop comes from the bus, whatever the machine's load.
        await rig.until(lambda: StopReason.BUS_ERROR in rig.gateway.supervisor.critical, 10)
        assert rig.gateway.supervisor.phase in (Phase.STOPPING, Phase.HOLDING)
        status = await rig.client.wait_for("status", lambda m: m["critical"], timeout=2)
        assert status["critical"] == ["bus_error"]
        assert rig.gateway.platform.counters["tx_bus_error"] > 0


async def test_stale_vehicle_reports_are_critical() -> None:
    async with running() as rig:
        rig.engage()
        await rig.stream(1.0)
        rig.ecu.faults.silent.add("VEH_Odometry")
        await rig.stream(0.5)
        assert StopReason.STALE_VEHICLE in rig.gateway.supervisor.critical
        assert rig.gateway.supervisor.phase in (Phase.STOPPING, Phase.HOLDING)
        rig.ecu.faults.silent.clear()
        rig.engage()
        await rig.stream(0.5)
        assert rig.gateway.supervisor.phase is Phase.ACTIVE


async def test_a_raw_gateway_takes_raw_commands_only() -> None:
    async with running(node={"control_command": "raw"}) as rig:
        rig.engage()
        rig.client.send(drive())
        error = await rig.client.wait_for("error")
        assert error["code"] == "wrong_control_kind"
        assert "raw_control_command" in error["reason"]
        await rig.stream(1.0, lambda: RawControlCommand(throttle=30, brake=0, front_steer=10))
        assert rig.ecu.model.commands.throttle_pct == 30.0
        assert rig.ecu.model.velocity_mps > 0.0


async def test_unknown_state_values_reach_the_safety_core_as_bad_state() -> None:
    async with running() as rig:
        await rig.engage_and_drive(0.5)
        rig.client.send_dict({"type": "vehicle_state_command", "blinker": 9})
        report = await rig.client.wait_for("safety_report", lambda m: m["report"] == "bad_state")
        assert report["field"] == "blinker"
        assert rig.gateway.intake.state.blinker == Blinker.NO_COMMAND


async def test_the_unix_socket_link(tmp_path: Path) -> None:
    path = tmp_path / "link.sock"
    async with running(link={"unix_path": str(path)}) as rig:
        assert path.exists()
        assert stat.S_IMODE(path.stat().st_mode) == 0o660
        client_path = tmp_path / "client.sock"
        with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM) as sock:
            sock.bind(str(client_path))
            sock.setblocking(False)
            loop = asyncio.get_running_loop()
            rig.engage()
            await rig.stream(0.3)
            sock.sendto(b'{"type": "teleport"}', str(path))
            reply = msgspec.json.decode(await asyncio.wait_for(loop.sock_recv(sock, 4096), 2))
            assert reply["code"] == "unknown_type"
            command = protocol.encode_command(drive())
            before = rig.gateway.link.counts["accepted"]
            sock.sendto(command, str(path))
            await rig.until(lambda: rig.gateway.link.counts["accepted"] > before, timeout=2)
    assert not path.exists()  # removed when the gateway stops


@pytest.mark.parametrize("allowed", [True, False])
async def test_the_unix_socket_takes_only_allowed_users(tmp_path: Path, allowed: bool) -> None:
    path = tmp_path / "link.sock"
    uids = [os.getuid()] if allowed else [os.getuid() + 1]
    async with running(link={"unix_path": str(path), "unix_allowed_uids": uids}) as rig:
        with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM) as sock:
            sock.bind(str(tmp_path / "client.sock"))
            sock.setblocking(False)
            loop = asyncio.get_running_loop()
            sock.sendto(protocol.encode_command(drive()), str(path))
            sock.sendto(b"{" + b" " * 5000, str(path))  # oversize, whoever sends it
            if allowed:
                await rig.until(lambda: rig.gateway.link.counts["accepted"] == 1, timeout=2)
                reply = msgspec.json.decode(await asyncio.wait_for(loop.sock_recv(sock, 4096), 2))
                assert reply["code"] == "oversize"
            else:
                for _ in range(2):
                    reply = msgspec.json.decode(
                        await asyncio.wait_for(loop.sock_recv(sock, 4096), 2)
                    )
                    assert reply["code"] == "peer_not_allowed"
                    assert reply["reason"] == f"uid {os.getuid()}"
                assert rig.gateway.link.counts["accepted"] == 0
                assert rig.gateway.link.counts["rejected_peer_not_allowed"] == 2


async def test_raise_mode_rejects_and_keeps_the_last_safe_command() -> None:
    async with running(safety={"on_violation": "raise"}) as rig:
        rig.engage()
        await rig.stream(0.5)  # accel 1.5: nothing to report
        rig.client.drain()
        rig.client.send(drive(accel=6.0))
        error = await rig.client.wait_for("error", lambda m: m["code"] == "safety_violation")
        assert "clamp_past_threshold" in error["reason"]
        assert rig.gateway.counts["violations"] == 1
        control = rig.gateway.intake.control
        assert isinstance(control, AckermannControlCommand)
        assert control.longitudinal.acceleration == 1.5  # the last safe command is kept


async def test_raise_mode_can_stop_the_car_instead() -> None:
    async with (
        running(safety={"on_violation": "raise"}, node={"on_violation_action": "stop"}) as rig,
        rig.streaming(),
    ):
        rig.engage()
        await asyncio.sleep(0.5)
        rig.client.send(drive(accel=6.0))
        await rig.until(lambda: rig.gateway.supervisor.reason is StopReason.VIOLATION, timeout=2)


async def test_an_unstamped_state_command_is_stamped_on_arrival() -> None:
    async with running() as rig, rig.streaming():
        rig.client.engage()
        rig.client.send_dict({"type": "vehicle_state_command", "gear": int(Gear.DRIVE)})
        await rig.until(lambda: rig.ecu.model.gear == Gear.DRIVE, timeout=3)
        await asyncio.sleep(0.5)
        kinds = {m.get("report") for m in rig.client.drain() if m["type"] == "safety_report"}
        assert "state_transition_timeout" not in kinds  # satisfied in time, on one clock
        assert rig.gateway.counts["unstamped"] >= 1


async def test_an_authenticated_link(tmp_path: Path) -> None:
    key_file = tmp_path / "link.key"
    key_file.write_bytes(b"s" * 32)
    key_file.chmod(0o600)
    async with running(link={"key_file": str(key_file)}) as rig:
        # The harness's own client is unsigned: everything it sends is refused.
        rig.client.drain()
        rig.client.send(drive())
        error = await rig.client.wait_for("error")
        assert error["code"] == "auth_required"
        host, port = rig.gateway.link.udp_address or ("", 0)
        signed = await GatewayClient.connect(host, port, key=b"s" * 32)
        wrong = await GatewayClient.connect(host, port, key=b"t" * 32)
        signed.clock = wrong.clock = loop_ns  # the rig's clock stamps their commands
        try:
            await signed.subscribe()
            signed.engage()
            signed.send(VehicleStateCommand(gear=Gear.DRIVE))
            for _ in range(50):
                signed.send(drive())
                wrong.send(drive())
                await asyncio.sleep(0.02)
            assert rig.gateway.platform.engaged
            assert rig.ecu.model.velocity_mps > 0
            mac = await wrong.wait_for("error")
            assert mac["code"] == "bad_mac"
            assert rig.gateway.link.counts["rejected_bad_mac"] >= 50
        finally:
            signed.close()
            wrong.close()


async def test_a_driver_override_is_a_critical_stop_until_engaged_again() -> None:
    async with running() as rig, rig.streaming():
        rig.engage()
        await rig.until(lambda: rig.gateway.platform.engaged, 10)
        rig.ecu.model.driver_override = True
        await rig.until(lambda: StopReason.VEHICLE_FAULT in rig.gateway.supervisor.critical, 10)
        assert rig.gateway.supervisor.phase in (Phase.STOPPING, Phase.HOLDING)
        assert not rig.gateway.platform.engaged
        rig.ecu.model.driver_override = False
        await rig.until(lambda: not rig.gateway.supervisor.critical, 10)
        rig.engage()
        await rig.until(lambda: rig.gateway.supervisor.phase is Phase.ACTIVE, 10)
        await rig.until(lambda: rig.gateway.platform.engaged, 10)


async def test_a_vehicle_that_drops_out_of_by_wire_is_an_error_until_engaged_again() -> None:
    async with running() as rig, rig.streaming():
        await rig.engage_and_drive(2.0)
        speed = rig.ecu.model.velocity_mps
        assert speed > 1.0
        rig.client.drain()
        with captured_logs() as logs:
            # The kit judges the gateway's commands late (a stall, a loaded bus) and drops out.
            rig.ecu.enable_timeout_ns = 1
            await rig.until(lambda: not rig.gateway.platform.engaged, 5)
            rig.ecu.enable_timeout_ns = ENABLE_TIMEOUT_NS
            status = await rig.client.wait_for("status", lambda s: not s["engaged"])
        [event] = [e for e in logs if e["event"] == "dbw_dropped_out"]
        assert event["log_level"] == "error"
        assert event["velocity_mps"] == pytest.approx(speed, abs=1.0)
        assert event["phase"] == "active"
        assert status["counters"]["dbw_dropped_out"] == 1
        # The gateway does not take the car back by itself: the stack's engage does.
        await asyncio.sleep(1.0)
        assert not rig.ecu.model.dbw_engaged
        rig.engage()
        await rig.until(lambda: rig.gateway.platform.engaged and rig.ecu.model.dbw_engaged, 10)


async def test_a_vehicle_that_never_takes_the_engage_is_a_warning_not_a_drop_out() -> None:
    async with running() as rig, rig.streaming():
        rig.ecu.model.driver_override = True  # the driver holds the wheel from the start
        with captured_logs() as logs:
            rig.engage()
            await rig.until(lambda: rig.gateway.counts["dbw_engage_refused"] >= 1, 5)
        events = {e["event"]: e for e in logs}
        assert events["dbw_engage_refused"]["log_level"] == "warning"
        assert events["dbw_engage_refused"]["faults"] == ["driver_override"]
        assert "dbw_dropped_out" not in events
        assert not rig.ecu.model.dbw_engaged
