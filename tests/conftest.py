"""Test settings shared by every test module."""

import asyncio
import contextlib
import inspect
import os
import warnings
from collections.abc import Iterator

import pytest
from hypothesis import settings

# No deadline: these machines are shared, and a slow example is not a failing one.
# Derandomized by default, so that a run here and a run in CI try the same examples;
# HYPOTHESIS_PROFILE=explore draws new ones each run (how the fuzzing keeps finding things).
settings.register_profile("default", deadline=None, derandomize=True)
settings.register_profile("explore", deadline=None)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "default"))


@pytest.fixture(autouse=True)
def _no_stray_event_loop(request: pytest.FixtureRequest) -> Iterator[None]:
    """Close the event loop the looptime plugin makes for a plain (not async) test.

    Its hook asks the policy for the current loop around every test; for a test with no loop
    that creates one, which nobody closes: a file run alone then ends with an "unclosed event
    loop" error. Async tests' loops are pytest-asyncio's own.
    """
    yield
    if inspect.iscoroutinefunction(request.function):
        return
    policy = asyncio.get_event_loop_policy()
    with warnings.catch_warnings(), contextlib.suppress(RuntimeError):
        warnings.simplefilter("ignore", DeprecationWarning)
        loop = policy.get_event_loop()
        if not loop.is_running():
            loop.close()
            policy.set_event_loop(None)
