"""The status as diagnostics: one status per concern, each at the level its state calls for."""

from __future__ import annotations

from vigateway.diagnostics import Level, diagnostics

CALM = {
    "phase": "active",
    "reason": None,
    "critical": [],
    "engaged": True,
    "stale_reports": [],
    "bus": "ok",
}
NAMES = [
    "command link", "bus", "vehicle reports", "plausibility", "watchdog", "dbw", "emergency stop",
]  # fmt: skip


def levels(**status: object) -> dict[str, Level]:
    return {d.name.removeprefix("vigateway: "): d.level for d in diagnostics(CALM | status)}


def test_one_status_per_concern_all_ok_while_driving() -> None:
    out = diagnostics(CALM)
    assert [d.name for d in out] == [f"vigateway: {n}" for n in NAMES]
    assert {d.level for d in out} == {Level.OK}


def test_waiting_for_the_stack_is_a_warning() -> None:
    assert levels(phase="waiting")["command link"] is Level.WARN
    assert levels(phase="waiting")["watchdog"] is Level.OK


def test_stale_commands_are_an_error_of_the_link_and_the_watchdog() -> None:
    got = levels(phase="stopping", reason="stale_commands")
    assert got["command link"] is Level.ERROR
    assert got["watchdog"] is Level.ERROR
    assert got["bus"] is Level.OK


def test_stale_vehicle_reports_are_stale() -> None:
    got = levels(critical=["stale_vehicle_reports"], stale_reports=["odometry"])
    assert got["vehicle reports"] is Level.STALE
    assert levels(stale_reports=["odometry"])["vehicle reports"] is Level.WARN


def test_the_bus_failing_or_a_second_sender_is_an_error() -> None:
    assert levels(critical=["bus_error"], bus="bus_off")["bus"] is Level.ERROR
    assert levels(critical=["foreign_sender"])["bus"] is Level.ERROR
    assert levels(bus="error_passive")["bus"] is Level.WARN


def test_each_plausibility_finding_is_an_error() -> None:
    for finding in (
        "actuator_unresponsive", "brake_unresponsive", "steering_unresponsive",
        "implausible_report",
    ):  # fmt: skip
        assert levels(critical=[finding])["plausibility"] is Level.ERROR


def test_a_vehicle_fault_and_a_held_emergency_are_errors() -> None:
    assert levels(critical=["vehicle_fault"])["dbw"] is Level.ERROR
    for cause in ("emergency_request", "emergency_heartbeat_lost"):
        got = diagnostics(CALM | {"critical": [cause]})
        [stop] = [d for d in got if d.name == "vigateway: emergency stop"]
        assert stop.level is Level.ERROR
        assert "until cleared" in stop.message


def test_a_status_missing_its_fields_still_gives_every_concern() -> None:
    assert len(diagnostics({})) == len(NAMES)
    assert len(diagnostics({"critical": "not a list", "stale_reports": 7})) == len(NAMES)
