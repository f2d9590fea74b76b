"""A gateway-side platform and the simulated vehicle on one python-can virtual bus.

Time is simulated: each cycle sends the commands, lets the vehicle take them in, advances
``now_ns`` by one cycle, and delivers the vehicle's reports. The bus is real (python-can's
virtual interface, a unique channel per rig); nothing is mocked.
"""

from __future__ import annotations

import uuid
from pathlib import Path

import can

from vigateway.bus import ManagedBus
from vigateway.messages import ControlCommand, ControlKind, VehicleStateCommand
from vigateway.platforms.dbc import DbcPlatform
from vigateway.platforms.mapping import DecodedFrame
from vigateway.platforms.registry import get_platform
from vigateway.sim.ecu import Faults, SimEcu

ROOT = Path(__file__).resolve().parents[2]
REALDATA = ROOT.parent / "shared" / "realdata"
RAPTOR_DBC = REALDATA / "raptor" / "New_Eagle_DBW_3.4.3.dbc"
MS = 1_000_000

# The mapping and DBC each platform is tested with (None: the platform's own, the mapping's own).
PLATFORM_FILES: dict[str, tuple[Path | None, Path | None]] = {
    "reference": (None, None),
    "raptor": (None, RAPTOR_DBC),
    "dbc": (ROOT / "vigateway" / "platforms" / "mappings" / "reference.toml", None),
}


class Rig:
    """A platform and a simulated vehicle, wired through a virtual bus."""

    def __init__(
        self,
        name: str,
        faults: Faults | None = None,
        *,
        interface: str = "virtual",
        channel: str | None = None,
        control_kind: ControlKind = "ackermann",
    ) -> None:
        channel = channel or f"rig-{uuid.uuid4().hex}"
        self.gateway_bus = can.Bus(interface=interface, channel=channel)
        self.vehicle_bus = can.Bus(interface=interface, channel=channel)
        # A kernel bus delivers asynchronously; the virtual bus at once.
        self.recv_timeout_s = 0.0 if interface == "virtual" else 0.005
        cls = get_platform(name)
        assert issubclass(cls, DbcPlatform)
        mapping, dbc = PLATFORM_FILES[name]
        self.platform = cls.create(
            ManagedBus(lambda: self.gateway_bus),
            mapping=mapping,
            dbc=dbc,
            control_kind=control_kind,
        )
        self.ecu = SimEcu(self.platform.mapping, faults=faults)
        self.now_ns = 1_000 * MS
        self.ecu.step(self.now_ns)
        self.decoded: list[tuple[str, DecodedFrame]] = []

    def close(self) -> None:
        self.gateway_bus.shutdown()
        self.vehicle_bus.shutdown()

    def cycle(
        self,
        control: ControlCommand,
        state: VehicleStateCommand | None = None,
        *,
        n: int = 1,
        dt_ms: int = 20,
    ) -> None:
        for _ in range(n):
            self.platform.send_control_command(control)
            self.platform.send_state_command(state or VehicleStateCommand())
            while (frame := self.vehicle_bus.recv(timeout=self.recv_timeout_s)) is not None:
                if self.ecu.receive(frame, self.now_ns):
                    codec = self.ecu.codec_for(frame)
                    assert codec is not None
                    self.decoded.append((codec.name, self.ecu.last_decoded[codec.name]))
            self.now_ns += dt_ms * MS
            self.ecu.step(self.now_ns)
            for frame in self.ecu.due_reports(self.now_ns):
                self.vehicle_bus.send(frame)
            while (frame := self.gateway_bus.recv(timeout=self.recv_timeout_s)) is not None:
                self.platform.update(frame, self.now_ns)
