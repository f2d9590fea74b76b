"""A token bucket: at most ``rate_hz`` takes a second on average, ``burst`` at once.

The link's limit per sender and the gateway's intake budget for every sender and link together
are each one. Time comes in as an argument (monotonic ns); a clock that steps back refills
nothing.
"""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass(slots=True)
class TokenBucket:
    """``take(now_ns)`` is True while the rate allows; a new bucket is full at ``last_ns``."""

    rate_hz: float
    burst: float
    last_ns: int
    tokens: float = field(init=False)

    def __post_init__(self) -> None:
        self.tokens = self.burst

    def take(self, now_ns: int) -> bool:
        """One token, if there is one (refilled for the time since the last take)."""
        if now_ns > self.last_ns:
            refill = (now_ns - self.last_ns) / 1e9 * self.rate_hz
            self.tokens = min(self.burst, self.tokens + refill)
            self.last_ns = now_ns
        if self.tokens < 1:
            return False
        self.tokens -= 1
        return True
