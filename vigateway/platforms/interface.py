"""The platform interface: how the gateway talks to one kind of vehicle.

A platform turns safe commands into CAN frames and received frames into odometry, state reports
and platform extras. It never raises for an expected failure: every operation returns a
:class:`PlatformStatus`. It does no scheduling and reads no clock: the caller passes the
monotonic receive time of each frame and sends at its own cycle; frames go out through the
``send`` callable it was built with (see :mod:`vigateway.bus`), which raises
:class:`~vigateway.errors.BusError` on failure.

Platforms are found by name in :mod:`vigateway.platforms.registry`.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import StrEnum
from pathlib import Path
from typing import Any, ClassVar, Generic, TypeVar

import can

from vigateway.messages import (
    ControlCommand,
    ControlKind,
    Mode,
    VehicleOdometry,
    VehicleStateCommand,
    VehicleStateReport,
    ViFeature,
)
from vigateway.safety import DbwState

T = TypeVar("T")

FrameSender = Callable[[can.Message], None]
"""Sends one frame; raises :class:`~vigateway.errors.BusError` when the bus refuses it."""

DEFAULT_WHEELBASE_M = 2.7


class PlatformStatus(StrEnum):
    """The outcome of a platform operation."""

    OK = "ok"
    NOT_ENGAGED = "not_engaged"
    """Sent, but as disengaged frames (or nothing): the DBW system is not engaged."""
    BUS_ERROR = "bus_error"
    UNSUPPORTED = "unsupported"
    """This platform has no way to carry that command (or that frame is not ours)."""
    INVALID = "invalid"
    """The command or frame was refused: out of range, failed its integrity checks, ..."""
    FOREIGN = "foreign"
    """A received frame with one of our own command ids: another node sends them."""


@dataclass(frozen=True, slots=True)
class Stamped(Generic[T]):
    """A value with the monotonic time [ns] at which the frame carrying it was received."""

    value: T
    received_ns: int


@dataclass(frozen=True, slots=True)
class PlatformExtras:
    """What a platform reports beyond odometry and state: DBW status, faults, other values."""

    dbw_engaged: bool = False
    driver_override: bool = False
    faults: dict[str, bool] = field(default_factory=dict)
    values: dict[str, float] = field(default_factory=dict)
    """Further readings by name with units in the name, e.g. ``wheel_speed_fl_radps``."""

    @property
    def fault(self) -> bool:
        """Whether any fault bit is set."""
        return any(self.faults.values())


class PlatformInterface(ABC):
    """One kind of vehicle. Subclasses implement the operations and declare their features."""

    name: ClassVar[str] = ""
    supported_features: ClassVar[frozenset[ViFeature]] = frozenset()

    @property
    def wheelbase_m(self) -> float:
        """The vehicle's wheelbase, for curvature commands (override with the real one)."""
        return DEFAULT_WHEELBASE_M

    @property
    def wheel_radius_m(self) -> float | None:
        """The tyres' rolling radius, if known: the wheel speeds are then a second speed."""
        return None

    def measures(self, target: str) -> bool:
        """Whether the vehicle reports ``target`` (``odometry.front_wheel_angle_rad``, ...).

        The dynamics envelope keeps its output near a measured angle only where there is one.
        """
        del target
        return False

    def send_disengaged(self) -> PlatformStatus:
        """Leave the vehicle to its driver now (the gateway's last act when it fails).

        The default asks to disengage; platforms that can should also send their disengaged
        frames at once.
        """
        return self.handle_mode_change_request(Mode.MANUAL)

    @classmethod
    def create(
        cls,
        send: FrameSender,
        *,
        mapping: Path | None = None,
        dbc: Path | None = None,
        geometry: Any = None,  # noqa: ANN401 (a mapping's Geometry, for platforms with files)
        control_kind: ControlKind = "ackermann",
    ) -> PlatformInterface:
        """Build the platform around ``send``.

        ``mapping``, ``dbc`` and ``geometry`` (the config's wheelbase and steering ratio) are for
        platforms described by files, ``control_kind`` is the gateway's control command kind
        (a platform may send each kind its own way); the default ignores them and calls
        ``cls(send)``.
        """
        del mapping, dbc, geometry, control_kind
        return cls(send)  # type: ignore[call-arg]

    @property
    def state_cycle_ms(self) -> float | None:
        """How often state commands go out (None: every TX cycle)."""
        return None

    def features(self) -> frozenset[ViFeature]:
        """The features this platform supports (the class's, unless it knows better)."""
        return type(self).supported_features

    @abstractmethod
    def send_control_command(self, command: ControlCommand) -> PlatformStatus:
        """Send a (safe) control command of any kind; UNSUPPORTED if this platform has none."""

    @abstractmethod
    def send_state_command(self, command: VehicleStateCommand) -> PlatformStatus:
        """Send a (safe) state command."""

    @abstractmethod
    def handle_mode_change_request(self, mode: Mode) -> PlatformStatus:
        """Ask the DBW system to engage (AUTONOMOUS) or disengage (MANUAL)."""

    @abstractmethod
    def update(self, frame: can.Message, now_ns: int) -> PlatformStatus:
        """Consume one received frame; ``now_ns`` is its monotonic receive time."""

    @property
    @abstractmethod
    def engaged(self) -> bool:
        """Whether control frames (not disengaged frames) are being sent."""

    @property
    @abstractmethod
    def dbw_state(self) -> DbwState:
        """Where the enable handshake with the vehicle is (ENABLED: it reported itself engaged)."""

    @property
    @abstractmethod
    def odometry(self) -> Stamped[VehicleOdometry] | None:
        """The latest odometry, if any has been received."""

    @property
    @abstractmethod
    def state_report(self) -> Stamped[VehicleStateReport] | None:
        """The latest state report, if any has been received."""

    @property
    @abstractmethod
    def extras(self) -> Stamped[PlatformExtras] | None:
        """The latest platform extras, if any have been received."""

    @abstractmethod
    def stale_reports(self, now_ns: int) -> tuple[str, ...]:
        """Names of the reports that are overdue or keep failing their checks at ``now_ns``."""

    @property
    @abstractmethod
    def counters(self) -> dict[str, int]:
        """Counts of what was rejected or ignored, by reason."""

    def vehicle_faults(self) -> tuple[str, ...]:
        """The faults and driver overrides the vehicle reports now that end automation.

        A platform that reports any has disengaged the vehicle; the gateway treats them as
        critical (the safe stop, and control back only after an engage). None by default.
        """
        return ()
