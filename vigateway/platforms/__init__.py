"""Platforms: how vigateway talks to each kind of vehicle.

:mod:`~vigateway.platforms.interface` is what the gateway needs of a platform;
:mod:`~vigateway.platforms.registry` finds one by name (importing this package imports no
platform module); :mod:`~vigateway.platforms.dbc` and :mod:`~vigateway.platforms.mapping` make
one of a DBC and a mapping file; :mod:`~vigateway.platforms.factory` builds the one a config
names.
"""
