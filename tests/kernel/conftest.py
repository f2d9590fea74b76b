"""The kernel tier runs only where the kernel has CAN and the tests may create interfaces."""

from __future__ import annotations

import pytest

from .rig import unavailable


@pytest.fixture(scope="session", autouse=True)
def kernel_can() -> None:
    """Skip the tier, saying why, where it cannot run (``make test-kernel`` boots a VM)."""
    why = unavailable()
    if why is not None:
        pytest.skip(f"kernel tier: {why}; `make test-kernel` runs it in a VM")
