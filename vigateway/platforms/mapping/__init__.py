"""Vehicle mappings: a DBC file plus a TOML file that ties vehicle-interface fields to signals.

Split by job: :mod:`.schema` (what the file may say), :mod:`.codec` (a loaded mapping at run
time: fields to signals and back), :mod:`.loader` (the file checked against the DBC). The format,
every expression and its bounds: ``docs/platforms.md``.
"""

from vigateway.platforms.mapping.codec import (
    DecodedFrame,
    EncodeMismatchError,
    MessageCodec,
    VehicleMapping,
    physical_range,
)
from vigateway.platforms.mapping.loader import load_mapping
from vigateway.platforms.mapping.schema import ENUMS, Geometry

__all__ = [
    "ENUMS",
    "DecodedFrame",
    "EncodeMismatchError",
    "Geometry",
    "MessageCodec",
    "VehicleMapping",
    "load_mapping",
    "physical_range",
]
