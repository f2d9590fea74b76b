"""Test settings shared by every test module."""

from hypothesis import settings

# No deadline: these machines are shared, and a slow example is not a failing one.
settings.register_profile("default", deadline=None)
settings.load_profile("default")
