"""The pure safety core: limits, the safety state machine, filters, the smooth stop, DBW enable.

Nothing in this package does I/O, reads a clock, logs or imports asyncio, python-can or
cantools: time comes in as arguments (message stamps, ``now_ns``) and results are returned.
"""

from vigateway.safety.dbw import DbwState, DbwStateMachine
from vigateway.safety.filters import HighFrequencyDetector, LowPassFilter
from vigateway.safety.limits import Limits, StateMachineConfig
from vigateway.safety.state_machine import (
    PROBLEMATIC_REPORTS,
    Finding,
    SafeCommands,
    SafetyStateMachine,
    SafetyViolation,
    StateMachineReport,
)
from vigateway.safety.stop import SmoothStop, StopCommand, StopConfig, StopPhase, plan_smooth_stop

__all__ = [
    "PROBLEMATIC_REPORTS",
    "DbwState",
    "DbwStateMachine",
    "Finding",
    "HighFrequencyDetector",
    "Limits",
    "LowPassFilter",
    "SafeCommands",
    "SafetyStateMachine",
    "SafetyViolation",
    "SmoothStop",
    "StateMachineConfig",
    "StateMachineReport",
    "StopCommand",
    "StopConfig",
    "StopPhase",
    "plan_smooth_stop",
]
