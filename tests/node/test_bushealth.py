"""Error frames: counted by class; bus-off, lasting error-passive and storms are critical."""

from __future__ import annotations

from vigateway.node.bushealth import (
    CRTL_ACTIVE,
    CRTL_RX_PASSIVE,
    CRTL_TX_WARNING,
    ERR_BUSOFF,
    ERR_CRTL,
    ERR_RESTARTED,
    BusHealth,
    BusHealthConfig,
    error_classes,
)

MS = 1_000_000


def _frame(state: int = 0) -> bytes:
    return bytes([0, state, 0, 0, 0, 0, 0, 0])


def test_classes_of_an_error_frame() -> None:
    assert error_classes(ERR_BUSOFF | ERR_CRTL) == ["controller", "bus_off"]
    assert error_classes(0x020) == ["no_ack"]
    assert error_classes(0) == ["unspecified"]


def test_bus_off_until_restarted() -> None:
    h = BusHealth(BusHealthConfig())
    h.on_error_frame(ERR_BUSOFF, _frame(), 0)
    assert h.critical(0) == "bus_off"
    assert h.state(0) == "bus_off"
    h.on_error_frame(ERR_RESTARTED, _frame(), 10 * MS)
    assert h.critical(10 * MS) is None
    assert h.recoveries == 1
    assert h.counts == {"error_frames": 2, "error_bus_off": 1, "error_restarted": 1}


def test_error_active_again_also_ends_bus_off() -> None:
    h = BusHealth(BusHealthConfig())
    h.on_error_frame(ERR_BUSOFF, _frame(), 0)
    h.on_error_frame(ERR_CRTL, _frame(CRTL_ACTIVE), 1)
    assert h.critical(1) is None
    assert h.recoveries == 1


def test_error_passive_is_critical_only_beyond_its_limit() -> None:
    h = BusHealth(BusHealthConfig(error_passive_limit_ms=100))
    h.on_error_frame(ERR_CRTL, _frame(CRTL_RX_PASSIVE), 0)
    h.on_error_frame(ERR_CRTL, _frame(CRTL_RX_PASSIVE), 50 * MS)  # still the first episode
    assert h.state(100 * MS) == "error_passive"
    assert h.critical(100 * MS) is None
    assert h.critical(101 * MS) == "error_passive"
    h.on_error_frame(ERR_CRTL, _frame(CRTL_ACTIVE), 120 * MS)
    assert h.state(120 * MS) == "ok"
    assert h.recoveries == 0  # not a bus-off


def test_warnings_and_a_controller_frame_without_data_are_not_passive() -> None:
    h = BusHealth(BusHealthConfig(error_passive_limit_ms=0))
    h.on_error_frame(ERR_CRTL, _frame(CRTL_TX_WARNING), 0)
    h.on_error_frame(ERR_CRTL, b"", 0)
    h.on_error_frame(0x008, _frame(CRTL_RX_PASSIVE), 0)  # not a controller frame: byte 1 unused
    assert h.state(5 * MS) == "ok"


def test_a_storm_of_error_frames_within_a_second() -> None:
    h = BusHealth(BusHealthConfig(error_frames_per_s=10))
    for i in range(10):
        h.on_error_frame(0x008, _frame(), i * MS)
    assert h.critical(10 * MS) is None  # ten is the limit, not beyond it
    h.on_error_frame(0x008, _frame(), 10 * MS)
    assert h.critical(10 * MS) == "error_rate"
    assert h.critical(1001 * MS) is None  # the oldest is more than a second ago
    # Spread out, the same number never is.
    h = BusHealth(BusHealthConfig(error_frames_per_s=10))
    for i in range(50):
        h.on_error_frame(0x008, _frame(), i * 200 * MS)
        assert h.critical(i * 200 * MS) is None
