"""The frames a session sends, byte for byte, against those recorded before the TX cycle's rework.

Each session is the node core with the simulated vehicle, stepped one cycle at a time on the
test's clock (deterministic): a drive with a changing command and state commands, the stop when
the stack goes silent, the hold, a disengage; an emergency request at speed and its clear. The
frames were recorded with the code that encoded every frame with cantools
(``Message.encode(strict=True)``, then the decode-back check); the compiled plans and the held
payloads that replaced it must send the same bytes in the same order. The reference platform's
frames are kept whole (the project's own DBC); the Raptor kit's as a digest (its DBC is a third
party's, read in place).

``VIGATEWAY_WRITE_GOLDEN=1`` records them again (only after a change of behaviour that is meant).
"""

from __future__ import annotations

import hashlib
import math
import os
from collections.abc import Callable
from pathlib import Path

import pytest

from tests.node.harness import BASE
from tests.node.test_core import CoreRig
from tests.platforms.rig import RAPTOR_DBC
from vigateway.messages import (
    AckermannControlCommand,
    AckermannLateralCommand,
    Blinker,
    Gear,
    Headlight,
    LongitudinalCommand,
    Mode,
    ModeChangeRequest,
    VehicleStateCommand,
    Wiper,
)

GOLDEN = Path(__file__).resolve().parents[1] / "golden"
WRITE = os.environ.get("VIGATEWAY_WRITE_GOLDEN") == "1"


class RecordingRig(CoreRig):
    """The core rig, keeping every frame the gateway sent with its cycle's number."""

    def __init__(self, base: str) -> None:
        super().__init__(base=base)
        self.lines: list[str] = []
        self.n = 0
        decide = self.core.tx

        def tx(now_ns: int, *, state: bool = True) -> int | None:
            arrived = decide(now_ns, state=state)
            for frame in self.sent:  # what this cycle sent (the rig clears it after each)
                ext = "x" if frame.is_extended_id else ""
                self.lines.append(f"{self.n} {frame.arbitration_id:03X}{ext}#{frame.data.hex()}")
            return arrived

        self.core.tx = tx  # type: ignore[method-assign]

    def cycle(self, command: Callable[[int], object] | None = None) -> None:
        self.n += 1
        super().cycle(command)


def _weaving(now_ns: int) -> AckermannControlCommand:
    """A command that changes every cycle: speed, acceleration and steering on slow waves."""
    t = now_ns / 1e9
    return AckermannControlCommand(
        now_ns,
        AckermannLateralCommand(now_ns, 0.15 * math.sin(t * 1.3), 0.05 * math.cos(t)),
        LongitudinalCommand(now_ns, 6.0 + 2.0 * math.sin(t * 0.7), 1.0 + 0.5 * math.cos(t * 2)),
    )


def _drive_stop_and_disengage(rig: RecordingRig) -> None:
    rig.run(5)
    assert rig.admit(ModeChangeRequest(Mode.AUTONOMOUS)) is None
    assert rig.admit(VehicleStateCommand(rig.now, gear=Gear.DRIVE)) is None
    rig.run(250, _weaving)
    lights = VehicleStateCommand(
        rig.now, gear=Gear.DRIVE, blinker=Blinker.LEFT, headlight=Headlight.ON, wiper=Wiper.LOW
    )
    assert rig.admit(lights) is None
    rig.run(60, _weaving)
    rig.run(250)  # silence: the stop with hazards, then the hold
    assert rig.admit(ModeChangeRequest(Mode.MANUAL)) is None
    rig.run(20)


def _emergency_and_clear(rig: RecordingRig) -> None:
    rig.drive_to(5.0)
    rig.core.emergency(True, rig.now)
    rig.run(80, _weaving)
    rig.core.emergency(False, rig.now)
    rig.run(150, _weaving)


SESSIONS = {
    "reference_drive": ("reference", _drive_stop_and_disengage),
    "reference_emergency": ("reference", _emergency_and_clear),
    "raptor_drive": ("raptor", _drive_stop_and_disengage),
    "raptor_emergency": ("raptor", _emergency_and_clear),
}


def _base(platform: str) -> str:
    if platform == "reference":
        return BASE
    return BASE.replace('name = "reference"', f'name = "raptor"\ndbc = "{RAPTOR_DBC}"')


@pytest.mark.parametrize("session", sorted(SESSIONS))
def test_a_session_sends_the_frames_it_sent_before(session: str) -> None:
    platform, script = SESSIONS[session]
    if platform == "raptor" and not RAPTOR_DBC.exists():
        pytest.skip(f"{RAPTOR_DBC} is absent (the shared real-data folder)")
    rig = RecordingRig(_base(platform))
    try:
        script(rig)
    finally:
        rig.close()
    text = "\n".join(rig.lines) + "\n"
    if platform == "raptor":  # a digest of frames made with a third party's DBC
        text = f"{len(rig.lines)} {hashlib.sha256(text.encode()).hexdigest()}\n"
    path = GOLDEN / f"tx_{session}.txt"
    if WRITE:
        path.parent.mkdir(exist_ok=True)
        path.write_text(text)
    recorded = path.read_text()
    assert len(rig.lines) > 500
    if text != recorded:
        got, want = text.splitlines(), recorded.splitlines()
        pairs = enumerate(zip(got, want, strict=False))
        first = next((i for i, (a, b) in pairs if a != b), min(len(got), len(want)))
        pytest.fail(
            f"{session}: frame {first} differs: sent {got[first : first + 1]}, "
            f"recorded {want[first : first + 1]} ({len(got)} frames against {len(want)})"
        )
