"""The platform registry: a platform class by its name.

Built-in platforms are listed by module and class name and imported on first use (as
python-can lists its backends), so ``import vigateway`` loads none of them. A third-party
package adds one without vigateway importing it, by declaring an entry point in the group
``vigateway.platforms``::

    [project.entry-points."vigateway.platforms"]
    mycar = "mycar_vigateway:MyCarPlatform"

In-process, :func:`register_platform` adds one too (tests, notebooks).
"""

from __future__ import annotations

import difflib
import importlib
from collections.abc import Callable
from importlib.metadata import entry_points

from vigateway.errors import ConfigError
from vigateway.platforms.interface import PlatformInterface

ENTRY_POINT_GROUP = "vigateway.platforms"

BUILTIN: dict[str, tuple[str, str]] = {
    "reference": ("vigateway.platforms.builtin", "ReferencePlatform"),
    "raptor": ("vigateway.platforms.builtin", "RaptorPlatform"),
    "dbc": ("vigateway.platforms.dbc", "GenericDbcPlatform"),
}
"""Built-in platform name -> (module, class)."""

_REGISTRY: dict[str, type[PlatformInterface]] = {}


def register_platform(name: str) -> Callable[[type[PlatformInterface]], type[PlatformInterface]]:
    """Class decorator: make a platform class available by ``name``."""

    def decorate(cls: type[PlatformInterface]) -> type[PlatformInterface]:
        if (name in _REGISTRY and _REGISTRY[name] is not cls) or name in BUILTIN:
            taken = _REGISTRY[name].__qualname__ if name in _REGISTRY else "a built-in platform"
            msg = f"platform {name!r} is already registered by {taken}"
            raise ValueError(msg)
        cls.name = name
        _REGISTRY[name] = cls
        return cls

    return decorate


def available_platforms() -> list[str]:
    """Names of the built-in, registered and entry-point platforms."""
    names = set(BUILTIN) | set(_REGISTRY)
    names.update(ep.name for ep in entry_points(group=ENTRY_POINT_GROUP))
    return sorted(names)


def _checked(cls: object, name: str, where: str) -> type[PlatformInterface]:
    if not (isinstance(cls, type) and issubclass(cls, PlatformInterface)):
        msg = f"{where} for platform {name!r} is not a PlatformInterface"
        raise ConfigError(msg)
    cls.name = name
    _REGISTRY[name] = cls
    return cls


def get_platform(name: str) -> type[PlatformInterface]:
    """Return the platform class called ``name``, importing its module if needed."""
    if name in _REGISTRY:
        return _REGISTRY[name]
    if name in BUILTIN:
        module, attr = BUILTIN[name]
        return _checked(getattr(importlib.import_module(module), attr), name, f"{module}.{attr}")
    for ep in entry_points(group=ENTRY_POINT_GROUP, name=name):
        try:
            cls = ep.load()
        except Exception as err:  # a third-party import can fail in any way
            msg = f"platform {name!r} (entry point {ep.value}) failed to load: {err}"
            raise ConfigError(msg) from err
        return _checked(cls, name, f"entry point {ep.value}")
    hint = difflib.get_close_matches(name, available_platforms(), n=1)
    suffix = f" (did you mean {hint[0]!r}?)" if hint else ""
    msg = f"unknown platform {name!r}{suffix}; known: {', '.join(available_platforms())}"
    raise ConfigError(msg)
