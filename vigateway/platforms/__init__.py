"""Platforms: how vigateway talks to each kind of vehicle (see :mod:`vigateway.platforms.base`).

Importing this package imports no platform module; :func:`~vigateway.platforms.base.get_platform`
loads them by name.
"""
