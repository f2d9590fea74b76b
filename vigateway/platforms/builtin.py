"""The platforms that ship with vigateway: the reference protocol and New Eagle Raptor DBW."""

from __future__ import annotations

from typing import ClassVar

from vigateway.messages import ViFeature
from vigateway.platforms.dbc import DbcPlatform, GenericDbcPlatform

__all__ = ["GenericDbcPlatform", "RaptorPlatform", "ReferencePlatform"]


class ReferencePlatform(DbcPlatform):
    """The project's own DBW protocol, ``dbc/vigateway_dbw.dbc`` (see its README.md)."""

    name: ClassVar[str] = "reference"

    default_mapping: ClassVar[str | None] = "platforms/mappings/reference.toml"
    supported_features: ClassVar[frozenset[ViFeature]] = frozenset(ViFeature)


class RaptorPlatform(DbcPlatform):
    """New Eagle Raptor DBW kits (DBC 3.4.3), as Autoware.Auto's ne_raptor_interface drove.

    The DBC is the user's file: give its path in the config or with ``--dbc``.
    """

    name: ClassVar[str] = "raptor"

    default_mapping: ClassVar[str | None] = "platforms/mappings/raptor.toml"
    # The parking brake request is part of the brake (control) message: not a state feature.
    supported_features: ClassVar[frozenset[ViFeature]] = frozenset(ViFeature) - {
        ViFeature.HAND_BRAKE
    }
