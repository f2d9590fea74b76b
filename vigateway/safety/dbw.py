"""The drive-by-wire enable handshake (the original's ``DbwStateMachine``).

The gateway asks the DBW system to engage by sending control and state commands with their
enable bits set, and believes it engaged only once the system reports so::

    DISABLED --user_request(True)--> ENABLE_REQUESTED
    ENABLE_REQUESTED --first control and first state command sent, then one more--> ENABLE_SENT
    ENABLE_SENT --feedback enabled--> ENABLED
    ENABLE_SENT --feedback disabled more than `disabled_debounce` times--> DISABLED
    ENABLED --feedback disabled--> DISABLED
    any --user_request(False)--> DISABLED

The debounce allows for the reports that were already on the bus before the enable arrived.
"""

from __future__ import annotations

from enum import IntEnum


class DbwState(IntEnum):
    """Where the enable handshake is."""

    DISABLED = 0
    ENABLE_REQUESTED = 1
    ENABLE_SENT = 2
    ENABLED = 3


class DbwStateMachine:
    """Tracks the DBW enable handshake from commands sent and feedback received."""

    __slots__ = ("_control_sent", "_debounce", "_disabled_count", "_state", "_state_sent")

    def __init__(self, disabled_debounce: int) -> None:
        if isinstance(disabled_debounce, bool) or not isinstance(disabled_debounce, int):
            msg = f"disabled_debounce must be an int, got {disabled_debounce!r}"
            raise ValueError(msg)
        if disabled_debounce < 0:
            msg = f"disabled_debounce must be >= 0, got {disabled_debounce}"
            raise ValueError(msg)
        self._debounce = disabled_debounce
        self._state = DbwState.DISABLED
        self._control_sent = False
        self._state_sent = False
        self._disabled_count = 0

    @property
    def state(self) -> DbwState:
        """The current handshake state."""
        return self._state

    def enabled(self) -> bool:
        """Whether commands should carry the enable bit.

        True when ENABLED or ENABLE_SENT, or ENABLE_REQUESTED once both a control and a state
        command have gone out.
        """
        return self._state in (DbwState.ENABLED, DbwState.ENABLE_SENT) or (
            self._state is DbwState.ENABLE_REQUESTED and self._control_sent and self._state_sent
        )

    def dbw_feedback(self, enabled: bool) -> None:
        """The DBW system reported itself enabled (True) or disabled (False)."""
        if enabled:
            if self._state is DbwState.ENABLE_SENT:
                self._state = DbwState.ENABLED  # the count restarts with the next request
        elif self._state is DbwState.ENABLE_SENT:
            self._disabled_count += 1
            if self._disabled_count > self._debounce:
                self._disable_and_reset()
        elif self._state is DbwState.ENABLED:
            self._disable_and_reset()

    def control_cmd_sent(self) -> None:
        """A control command was sent."""
        self._sent()
        if self._state is DbwState.ENABLE_REQUESTED:
            self._control_sent = True

    def state_cmd_sent(self) -> None:
        """A state command was sent."""
        self._sent()
        if self._state is DbwState.ENABLE_REQUESTED:
            self._state_sent = True

    def user_request(self, enable: bool) -> None:
        """The operator asked to engage (True) or disengage (False, honoured in any state)."""
        if not enable:
            self._disable_and_reset()
        elif self._state is DbwState.DISABLED:
            self._state = DbwState.ENABLE_REQUESTED

    def _sent(self) -> None:
        # A command sent after both firsts carried the enable bit: the request is on the bus.
        if self._state is DbwState.ENABLE_REQUESTED and self._control_sent and self._state_sent:
            self._state = DbwState.ENABLE_SENT

    def _disable_and_reset(self) -> None:
        self._state = DbwState.DISABLED
        self._control_sent = False
        self._state_sent = False
        self._disabled_count = 0
