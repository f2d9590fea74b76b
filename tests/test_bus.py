"""python-can at the edge: sends retried and translated, a gone interface, the bus reader."""

from __future__ import annotations

import asyncio
import errno
import socket
import uuid
from pathlib import Path

import can
import pytest

from tests.node.faultbus import BusFaults, opener
from vigateway.bus import (
    BusReader,
    BusSettings,
    ManagedBus,
    error_number,
    interface_down,
    open_bus,
)
from vigateway.errors import BusError

FRAME = can.Message(arbitration_id=0x100, is_extended_id=False, data=bytes(8))


def _managed(faults: BusFaults, retries: int = 2) -> tuple[ManagedBus, can.BusABC]:
    channel = f"bus-{uuid.uuid4().hex}"
    listener = can.Bus(interface="virtual", channel=channel)
    open_faulty = opener(faults)
    settings = BusSettings(channel=channel)
    return ManagedBus(lambda: open_faulty(settings), retries=retries, retry_delay_s=0), listener


def test_refusals_are_retried_then_fail() -> None:
    faults = BusFaults(refuse_sends=2)
    bus, listener = _managed(faults)
    try:
        bus(FRAME)  # two refusals, the third attempt goes out
        assert listener.recv(1) is not None
        assert bus.counts == {"tx_retry": 2}
        faults.refuse_all = True
        with pytest.raises(BusError, match=r"send of 0x100 failed: .*No buffer space"):
            bus(FRAME)
        assert bus.counts["tx_failed"] == 1
        assert not bus.gone
    finally:
        bus.shutdown()
        listener.shutdown()


def test_a_gone_interface_is_not_retried_and_reopens() -> None:
    faults = BusFaults()
    bus, listener = _managed(faults)
    try:
        faults.down = True
        with pytest.raises(BusError, match="Network is down"):
            bus(FRAME)
        assert bus.gone
        assert "tx_retry" not in bus.counts
        with pytest.raises(BusError, match="the interface is gone"):
            bus(FRAME)
        with pytest.raises(BusError, match="No such device"):
            bus.reopen()
        assert bus.gone
        faults.down = False
        bus.reopen()
        assert not bus.gone
        bus(FRAME)
        assert listener.recv(1) is not None
        assert bus.counts["bus_gone"] == 1
        assert bus.counts["bus_reopened"] == 1
    finally:
        bus.shutdown()
        listener.shutdown()


def test_a_down_socketcan_interface_is_told_from_its_flags(tmp_path: Path) -> None:
    (tmp_path / "can0").mkdir()
    (tmp_path / "can0" / "flags").write_text("0x1002\n")  # IFF_UP clear (a raw socket binds)
    (tmp_path / "can1").mkdir()
    (tmp_path / "can1" / "flags").write_text("0x40081\n")  # up
    (tmp_path / "can2").mkdir()
    (tmp_path / "can2" / "flags").write_text("up\n")  # not the kernel's: cannot tell
    down = BusSettings(interface="socketcan", channel="can0")
    assert interface_down(down, tmp_path) == "interface can0 is down"
    assert interface_down(BusSettings(interface="socketcan", channel="can1"), tmp_path) is None
    assert interface_down(BusSettings(interface="socketcan", channel="can2"), tmp_path) is None
    assert interface_down(BusSettings(interface="socketcan", channel="gone"), tmp_path) is None
    assert interface_down(BusSettings(interface="virtual", channel="can0"), tmp_path) is None
    for name in ("../can0", "can0/..", "a" * 16, ""):  # never a path out of the folder
        assert interface_down(BusSettings(interface="socketcan", channel=name), tmp_path) is None


def test_a_reopen_refuses_an_interface_that_is_still_down() -> None:
    opened: list[can.BusABC] = []
    why: list[str | None] = ["interface can0 is down"]

    def open_virtual() -> can.BusABC:
        opened.append(can.Bus(interface="virtual", channel=f"bus-{uuid.uuid4().hex}"))
        return opened[-1]

    bus = ManagedBus(open_virtual, down=lambda: why[0])
    try:
        bus.mark_gone()
        with pytest.raises(BusError, match="interface can0 is down"):
            bus.reopen()
        assert bus.gone
        assert len(opened) == 1  # not reopened, the old bus kept until it can be replaced
        why[0] = None
        bus.reopen()
        assert not bus.gone
        assert len(opened) == 2
    finally:
        bus.shutdown()


def test_a_closed_bus_is_gone() -> None:
    channel = f"bus-{uuid.uuid4().hex}"
    bus = ManagedBus(lambda: can.Bus(interface="virtual", channel=channel))
    bus.bus.shutdown()
    with pytest.raises(BusError):
        bus(FRAME)
    assert bus.gone


def test_error_numbers() -> None:
    assert error_number(can.CanOperationError("x", errno.ENOBUFS)) == errno.ENOBUFS
    assert error_number(OSError(errno.ENETDOWN, "down")) == errno.ENETDOWN
    wrapped = BusError("send failed")
    wrapped.__cause__ = OSError(errno.ENODEV, "gone")
    assert error_number(wrapped) == errno.ENODEV
    assert error_number(ValueError("x")) is None


def test_open_bus_names_the_bus() -> None:
    with pytest.raises(BusError, match=r"cannot open nosuch bus 'x'"):
        open_bus(BusSettings(interface="nosuch", channel="x"))


class _SocketBus(can.BusABC):
    """A bus with a file descriptor (as SocketCAN has): one byte on the socket is one frame."""

    def __init__(self) -> None:
        self.rx, self.tx = socket.socketpair()
        self.rx.setblocking(False)
        self.fail = False
        super().__init__(channel="socketpair")

    def fileno(self) -> int:
        return self.rx.fileno()

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.tx.send(bytes([msg.arbitration_id & 0xFF]))

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        if self.fail:
            raise can.CanOperationError("Failed to receive: Network is down", errno.ENETDOWN)
        try:
            data = self.rx.recv(1)
        except BlockingIOError:
            return None, False
        return can.Message(arbitration_id=data[0]), False

    def shutdown(self) -> None:
        self.rx.close()
        self.tx.close()
        super().shutdown()


@pytest.mark.asyncio
async def test_the_reader_uses_the_loop_where_the_bus_has_a_descriptor() -> None:
    bus = _SocketBus()
    frames: list[int] = []
    errors: list[Exception] = []
    loop = asyncio.get_running_loop()
    reader = BusReader(bus, loop, lambda m: frames.append(m.arbitration_id), errors.append)
    reader.start()
    try:
        for i in range(100):  # more than one wake takes
            bus.send(can.Message(arbitration_id=i))
        while len(frames) < 100:
            await asyncio.sleep(0.01)
        assert frames == list(range(100))
        bus.fail = True
        bus.send(FRAME)
        while not errors:
            await asyncio.sleep(0.01)
        bus.send(FRAME)
        await asyncio.sleep(0.05)
        assert len(errors) == 1  # reported once: the reader stopped
    finally:
        reader.stop(join=True)
        bus.shutdown()


@pytest.mark.asyncio
async def test_the_reader_thread_reports_a_receive_failure_once() -> None:
    faults = BusFaults()
    channel = f"bus-{uuid.uuid4().hex}"
    bus = opener(faults)(BusSettings(channel=channel))
    node = can.Bus(interface="virtual", channel=channel)
    frames: list[can.Message] = []
    errors: list[Exception] = []
    reader = BusReader(bus, asyncio.get_running_loop(), frames.append, errors.append)
    reader.start()
    try:
        node.send(FRAME)
        while not frames:
            await asyncio.sleep(0.01)
        faults.down = True
        while not errors:
            await asyncio.sleep(0.01)
        assert error_number(errors[0]) == errno.ENETDOWN
        await asyncio.sleep(0.2)
        assert len(errors) == 1
    finally:
        reader.stop(join=True)
        bus.shutdown()
        node.shutdown()
