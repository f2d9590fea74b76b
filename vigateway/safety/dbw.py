"""The drive-by-wire enable handshake (the original's ``DbwStateMachine``), as a table.

The gateway asks the DBW system to engage by sending control and state commands with their
enable bits set, and believes it engaged only once the system reports so. The states change on
events by :data:`TRANSITIONS` (a pair it does not hold is refused)::

    DISABLED         --ENGAGE-------> ENABLE_REQUESTED
    ENABLE_REQUESTED --ON_BUS-------> ENABLE_SENT
    ENABLE_SENT      --REPORTED_ON--> ENABLED
    ENABLE_SENT      --REPORTED_OFF-> DISABLED
    ENABLED          --REPORTED_OFF-> DISABLED
    any              --DISENGAGE----> DISABLED

What fires them is code beside the table: ``ON_BUS`` once the first control and the first state
command went out and one more command followed (it carried the enable bit); ``REPORTED_OFF`` in
ENABLE_SENT only after more than ``disabled_debounce`` disabled reports (those that were on the
bus before the enable arrived). Entering DISABLED forgets the request.
"""

from __future__ import annotations

from enum import IntEnum, StrEnum

from vigateway.safety.transitions import next_state


class DbwState(IntEnum):
    """Where the enable handshake is."""

    DISABLED = 0
    ENABLE_REQUESTED = 1
    ENABLE_SENT = 2
    ENABLED = 3


class DbwEvent(StrEnum):
    """What moves the handshake."""

    ENGAGE = "engage"
    DISENGAGE = "disengage"
    ON_BUS = "on_bus"
    """A command went out with the enable bit: the request is on the bus."""
    REPORTED_ON = "reported_on"
    REPORTED_OFF = "reported_off"


_ANY = {DbwEvent.DISENGAGE: DbwState.DISABLED}
TRANSITIONS: dict[DbwState, dict[DbwEvent, DbwState]] = {
    DbwState.DISABLED: _ANY
    | {
        DbwEvent.ENGAGE: DbwState.ENABLE_REQUESTED,
        DbwEvent.REPORTED_ON: DbwState.DISABLED,
        DbwEvent.REPORTED_OFF: DbwState.DISABLED,
    },
    DbwState.ENABLE_REQUESTED: _ANY
    | {
        DbwEvent.ENGAGE: DbwState.ENABLE_REQUESTED,
        DbwEvent.ON_BUS: DbwState.ENABLE_SENT,
        DbwEvent.REPORTED_ON: DbwState.ENABLE_REQUESTED,
        DbwEvent.REPORTED_OFF: DbwState.ENABLE_REQUESTED,
    },
    DbwState.ENABLE_SENT: _ANY
    | {
        DbwEvent.ENGAGE: DbwState.ENABLE_SENT,
        DbwEvent.REPORTED_ON: DbwState.ENABLED,
        DbwEvent.REPORTED_OFF: DbwState.DISABLED,
    },
    DbwState.ENABLED: _ANY
    | {
        DbwEvent.ENGAGE: DbwState.ENABLED,
        DbwEvent.REPORTED_ON: DbwState.ENABLED,
        DbwEvent.REPORTED_OFF: DbwState.DISABLED,
    },
}
"""The state after each event, by state; feedback before the request is on the bus is ignored."""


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
            self._fire(DbwEvent.REPORTED_ON)  # in ENABLED, the count restarts with a request
            return
        if self._state is DbwState.ENABLE_SENT:
            self._disabled_count += 1
            if self._disabled_count <= self._debounce:
                return  # a report from before the enable arrived
        self._fire(DbwEvent.REPORTED_OFF)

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
        self._fire(DbwEvent.ENGAGE if enable else DbwEvent.DISENGAGE)

    def _sent(self) -> None:
        # A command sent after both firsts carried the enable bit: the request is on the bus.
        if self._state is DbwState.ENABLE_REQUESTED and self._control_sent and self._state_sent:
            self._fire(DbwEvent.ON_BUS)

    def _fire(self, event: DbwEvent) -> None:
        self._state = next_state(TRANSITIONS, self._state, event)
        if self._state is DbwState.DISABLED:
            self._control_sent = False
            self._state_sent = False
            self._disabled_count = 0
