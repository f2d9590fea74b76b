"""Throughput of SafetyStateMachine.compute_safe_commands for each control type, and the envelope.

Figures are commands per second, best of several repeats, and the ratio to a baseline measured in
the same run: building the same command with each field clamped by ``min``/``max`` and nothing
else, the least work any Python safety layer can do. The ratio is what to compare across
machines; the absolute rate depends on the machine. The second table adds the dynamics envelope
(one step per command, engaged, at a measured 20 m/s, as the TX cycle runs it) after the state
machine: its cost per command and the ratio of the two stages to the state machine alone.

    python bench/bench_safety.py [--commands N] [--repeats R]
"""

from __future__ import annotations

import argparse
import platform
import random
import time
from collections.abc import Callable, Sequence

from vigateway.messages import (
    AckermannControlCommand,
    AckermannLateralCommand,
    HighLevelControlCommand,
    LongitudinalCommand,
    RawControlCommand,
    VehicleControlCommand,
    VehicleOdometry,
    VehicleStateCommand,
    VehicleStateReport,
)
from vigateway.safety import SafetyStateMachine
from vigateway.safety.envelope import Envelope, EnvelopeConfig, Measured

MS = 1_000_000


def commands(kind: str, n: int, rng: random.Random) -> list[object]:
    """Return n commands at 100 Hz with values spread over and past the default limits."""
    out: list[object] = []
    for i in range(n):
        stamp = i * 10 * MS
        a, s = rng.uniform(-4, 4), rng.uniform(-0.5, 0.5)
        match kind:
            case "VehicleControlCommand":
                out.append(VehicleControlCommand(stamp, a, rng.uniform(0, 40), s, 0.0))
            case "AckermannControlCommand":
                out.append(
                    AckermannControlCommand(
                        stamp,
                        AckermannLateralCommand(stamp, s, rng.uniform(-1, 1)),
                        LongitudinalCommand(stamp, rng.uniform(0, 40), a, rng.uniform(-12, 12)),
                    )
                )
            case "RawControlCommand":
                out.append(
                    RawControlCommand(
                        stamp, rng.randint(0, 120), rng.randint(0, 120), rng.randint(-120, 120), 0
                    )
                )
            case "HighLevelControlCommand":
                out.append(
                    HighLevelControlCommand(stamp, rng.uniform(0, 40), rng.uniform(-0.3, 0.3))
                )
    return out


def clamp(x: float, lo: float, hi: float) -> float:
    """Move x into [lo, hi]."""
    return min(max(lo, x), hi)


def baseline(c: object) -> object:
    """Clamp every field with min/max and rebuild the command: nothing more."""
    match c:
        case VehicleControlCommand():
            return VehicleControlCommand(
                c.stamp_ns,
                clamp(c.long_accel_mps2, -3, 3),
                clamp(c.velocity_mps, -5, 35),
                clamp(c.front_wheel_angle_rad, -0.331, 0.331),
                clamp(c.rear_wheel_angle_rad, -0.331, 0.331),
            )
        case AckermannControlCommand():
            lat, lon = c.lateral, c.longitudinal
            return AckermannControlCommand(
                c.stamp_ns,
                AckermannLateralCommand(
                    lat.stamp_ns,
                    clamp(lat.steering_tire_angle, -0.331, 0.331),
                    clamp(lat.steering_tire_rotation_rate, -0.6, 0.6),
                ),
                LongitudinalCommand(
                    lon.stamp_ns,
                    clamp(lon.speed, -5, 35),
                    clamp(lon.acceleration, -3, 3),
                    clamp(lon.jerk, -10, 10),
                ),
            )
        case RawControlCommand():
            return RawControlCommand(
                c.stamp_ns,
                int(clamp(c.throttle, 0, 100)),
                int(clamp(c.brake, 0, 100)),
                int(clamp(c.front_steer, -100, 100)),
                int(clamp(c.rear_steer, -100, 100)),
            )
        case HighLevelControlCommand():
            return HighLevelControlCommand(
                c.stamp_ns, clamp(c.velocity_mps, -5, 35), clamp(c.curvature, -0.2, 0.2)
            )
    raise TypeError(c)


def rate(fn: Callable[[object], object], items: Sequence[object], repeats: int) -> float:
    """Return calls per second of fn over items, best of repeats."""
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        for c in items:
            fn(c)
        best = min(best, time.perf_counter() - start)
    return len(items) / best


def main() -> None:
    """Print the figures."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--commands", type=int, default=20_000)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    rng = random.Random(42)
    print(f"python {platform.python_version()} on {platform.machine()}, {args.commands} commands")
    print(f"{'control type':<26}{'commands/s':>12}{'baseline/s':>12}{'cost ratio':>12}")
    for kind in (
        "VehicleControlCommand",
        "AckermannControlCommand",
        "RawControlCommand",
        "HighLevelControlCommand",
    ):
        items = commands(kind, args.commands, rng)
        sm = SafetyStateMachine()
        sm.update(VehicleOdometry(velocity_mps=10.0), VehicleStateReport())
        safe = rate(sm.compute_safe_commands, items, args.repeats)  # type: ignore[arg-type]
        base = rate(baseline, items, args.repeats)
        print(f"{kind:<26}{safe:>12,.0f}{base:>12,.0f}{base / safe:>11.1f}x")
    # With a state command on every call (sanitize, headlight rule, gear check, request cache).
    items = commands("AckermannControlCommand", args.commands, rng)
    state = VehicleStateCommand(wiper=2, headlight=1, gear=1, blinker=2)
    sm = SafetyStateMachine()
    with_state = rate(lambda c: sm.compute_safe_commands(c, state), items, args.repeats)  # type: ignore[arg-type]
    base = rate(baseline, items, args.repeats)
    label = "Ackermann + state command"
    print(f"{label:<26}{with_state:>12,.0f}{base:>12,.0f}{base / with_state:>11.1f}x")
    envelope(args.commands, args.repeats, rng)


def envelope(n: int, repeats: int, rng: random.Random) -> None:
    """The state machine alone, then with the envelope after it, on the same commands."""
    print("\nwith the dynamics envelope (one step per command, engaged, at 20 m/s)")
    print(f"{'control type':<26}{'sm/s':>12}{'sm+env/s':>12}{'env us/cmd':>12}{'sm+env/sm':>11}")
    measured = Measured(20.0, 0.0)
    for kind in ("VehicleControlCommand", "AckermannControlCommand", "RawControlCommand"):
        items = commands(kind, n, rng)
        sm = SafetyStateMachine()
        sm.update(VehicleOdometry(velocity_mps=20.0), VehicleStateReport())
        env = Envelope(EnvelopeConfig())

        def both(c: object, sm: SafetyStateMachine = sm, env: Envelope = env) -> None:
            safe = sm.compute_safe_commands(c)  # type: ignore[arg-type]
            env.step(safe.control, c.stamp_ns, measured, engaged=True)  # type: ignore[attr-defined]

        alone = rate(sm.compute_safe_commands, items, repeats)  # type: ignore[arg-type]
        shaped = rate(both, items, repeats)
        cost_us = (1 / shaped - 1 / alone) * 1e6
        print(f"{kind:<26}{alone:>12,.0f}{shaped:>12,.0f}{cost_us:>12.1f}{alone / shaped:>10.2f}x")


if __name__ == "__main__":
    main()
