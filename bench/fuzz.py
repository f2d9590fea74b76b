"""Coverage-guided fuzzing with atheris (libFuzzer): the link decoder and the receive path.

    pip install atheris        # or: pip install -e '.[fuzz]'
    python bench/fuzz.py link -atheris_runs=200000
    python bench/fuzz.py rx -atheris_runs=200000

``link``: each input is one datagram for the link server (decode, validation, accounting),
then, when accepted, through the command intake and the safety state machine as the gateway's
safety task takes it (its arithmetic: stamps, filters, clamps), every admitted command checked
against the limits;
``rx``: each input is a frame for the reference platform (its first byte picks the id, then
the length, the rest is the data), then its reports into the safety state machine. A crash is
an uncaught exception (libFuzzer keeps the input); at the end it prints how many inputs ran and
how they were classified. The same properties run under hypothesis in ``tests/test_fuzz.py``.
"""

from __future__ import annotations

import asyncio
import atexit
import sys
import tempfile
from collections import Counter
from pathlib import Path

try:
    import atheris
except ImportError:
    sys.exit("atheris is not installed: pip install atheris (or pip install -e '.[fuzz]')")

with atheris.instrument_imports():
    import can

    from vigateway import messages
    from vigateway.config import LinkSection, parse_config
    from vigateway.link import protocol
    from vigateway.link.server import LinkServer, Received
    from vigateway.messages import ViFeature
    from vigateway.platforms.dbc import DbcPlatform
    from vigateway.platforms.factory import build_platform
    from vigateway.safety import SafetyStateMachine
    from vigateway.safety.intake import Accepted, Intake, IntakeConfig

TALLY: Counter[str] = Counter()
IDS = [0x200, 0x201, 0x202, 0x203, 0x100, 0x101, 0x102, 0x7FF]


class _Replies:
    def __init__(self) -> None:
        self.sent = 0

    def sendto(self, data: bytes, addr: object = None, /) -> None:
        self.sent += 1

    def close(self) -> None:
        pass


QUEUE: asyncio.Queue[Received | None] = asyncio.Queue()
SERVER = LinkServer(LinkSection(max_rate_hz=100_000), QUEUE)
REPLIES = _Replies()
CONFIG = parse_config('[platform]\nname = "reference"\n')
PLATFORM = build_platform(CONFIG, lambda frame: None)
assert isinstance(PLATFORM, DbcPlatform)
SM = SafetyStateMachine(CONFIG.safety.state_machine)
LIMITS = CONFIG.safety.state_machine
INTAKE = Intake(
    IntakeConfig(features=frozenset(ViFeature), accel_filter_hz=2.0, steer_filter_hz=2.0),
    SafetyStateMachine(LIMITS),
)


def link(data: bytes) -> None:
    """One datagram through the link server: accepted, a subscription, or answered."""
    TALLY["inputs"] += 1
    SERVER.received(data, ("127.0.0.1", 1), REPLIES)
    if QUEUE.qsize():
        item = QUEUE.get_nowait()
        assert item is not None
        arrived_ns = 10**15 + TALLY["inputs"] * 20_000_000
        result = INTAKE.accept(item.message, arrived_ns)
        TALLY[f"intake_{getattr(result, 'code', 'accepted')}"] += 1
        if isinstance(result, Accepted) and result.control is not None:
            _check(result.control)
    c = SERVER.counts
    rejected = sum(n for k, n in c.items() if k.startswith("rejected_"))
    if c["datagrams"] != c["accepted"] + c["subscribe"] + rejected:
        raise AssertionError(dict(c))


def _check(control: object) -> None:
    """An admitted command is within the limits and finite in every field."""
    if isinstance(control, messages.AckermannControlCommand):
        for value, limits in (
            (control.longitudinal.speed, LIMITS.speed_limits),
            (control.longitudinal.acceleration, LIMITS.accel_limits),
            (control.lateral.steering_tire_angle, LIMITS.front_wheel_limits),
        ):
            if not limits.min <= value <= limits.max:
                raise AssertionError(control)


def rx(data: bytes) -> None:
    """One frame through the platform and its reports through the safety state machine."""
    TALLY["inputs"] += 1
    if len(data) < 2:
        return
    frame = can.Message(
        arbitration_id=IDS[data[0] % len(IDS)],
        is_extended_id=False,
        is_error_frame=data[0] >= 0xF0,
        data=data[2 : 2 + data[1] % 9],
    )
    status = PLATFORM.update(frame, TALLY["inputs"] * 1_000_000)
    TALLY[str(status)] += 1
    odometry, state = PLATFORM.odometry, PLATFORM.state_report
    SM.update(odometry.value if odometry else None, state.value if state else None)


def seeds(kind: str) -> list[bytes]:
    """Valid inputs to start from: the fuzzer mutates them (a random start rarely parses)."""
    if kind == "link":
        commands = [
            messages.AckermannControlCommand(
                lateral=messages.AckermannLateralCommand(steering_tire_angle=0.1),
                longitudinal=messages.LongitudinalCommand(speed=5.0, acceleration=1.0),
            ),
            messages.VehicleStateCommand(gear=messages.Gear.DRIVE, wiper=messages.Wiper.LOW),
            messages.RawControlCommand(throttle=10, brake=0, front_steer=5),
        ]
        out = [protocol.encode_command(c, json=j) for c in commands for j in (True, False)]
        return [*out, b'{"type": "subscribe"}', b'{"type": "mode_change_request", "mode": 1}']
    out = []
    for i, codec in enumerate(PLATFORM.mapping.rx):
        data = codec.encode({}, enable=False, counter=i)
        out.append(bytes([IDS.index(codec.frame_id), len(data)]) + data)
    return out


def main() -> None:
    """Fuzz the target the command line names."""
    kind = sys.argv[1] if len(sys.argv) > 1 else ""
    target = {"link": link, "rx": rx}.get(kind)
    if target is None:
        sys.exit("usage: python bench/fuzz.py link|rx [libFuzzer options, e.g. -atheris_runs=N]")

    def report() -> None:
        counts = TALLY + SERVER.counts if kind == "link" else TALLY
        print(f"\n{kind}: {dict(counts.most_common())}", file=sys.stderr)

    atexit.register(report)
    corpus = Path(tempfile.mkdtemp(prefix=f"vigateway-fuzz-{kind}-"))
    for i, seed in enumerate(seeds(kind)):
        (corpus / f"seed{i}").write_bytes(seed)
    atheris.Setup([sys.argv[0], *sys.argv[2:], str(corpus)], target)
    atheris.Fuzz()


if __name__ == "__main__":
    main()
