"""Test settings shared by every test module."""

import os

from hypothesis import settings

# No deadline: these machines are shared, and a slow example is not a failing one.
# Derandomized by default, so that a run here and a run in CI try the same examples;
# HYPOTHESIS_PROFILE=explore draws new ones each run (how the fuzzing keeps finding things).
settings.register_profile("default", deadline=None, derandomize=True)
settings.register_profile("explore", deadline=None)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "default"))
