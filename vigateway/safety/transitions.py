"""State machines as tables: ``{state: {event: next_state}}``, and the one way to move by one.

A pair the table does not hold is refused with :class:`IllegalTransitionError` (h11's
``_state.py`` does the same): it is a bug in the caller, never something the vehicle or the
stack can cause, since what fires each event is checked in code beside the table.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import TypeVar

S = TypeVar("S")
E = TypeVar("E")


class IllegalTransitionError(RuntimeError):
    """An event fired in a state that does not take it."""


def next_state(table: Mapping[S, Mapping[E, S]], state: S, event: E) -> S:
    """The state after ``event`` in ``state``, by the table."""
    after = table[state].get(event)
    if after is None:
        msg = f"{event!s} cannot happen in state {state!s}"
        raise IllegalTransitionError(msg)
    return after
