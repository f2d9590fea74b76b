"""The kernel tier runs only where the kernel has CAN and the tests may create interfaces."""

from __future__ import annotations

import os

import pytest

from .rig import unavailable


@pytest.fixture(scope="session", autouse=True)
def kernel_can() -> None:
    """Skip the tier, saying why, where it cannot run (``make test-kernel`` boots a VM).

    In the VM made for it, a tier that cannot run fails: a skipped tier would pass CI unseen.
    """
    why = unavailable()
    if why is None:
        return
    if os.environ.get("VIGATEWAY_KERNEL_VM") == "1":
        pytest.fail(f"kernel tier: {why}, in the VM made for it")
    pytest.skip(f"kernel tier: {why}; `make test-kernel` runs it in a VM")
