"""Typed settings files: TOML decoded with msgspec into structs; errors name the file and key.

Shared by the configuration and the mapping loaders: a validation error becomes a
:class:`~vigateway.errors.ConfigError` with the key path (``tx[0].signals.AccelCmd``), a
"did you mean" for an unknown key, and the allowed values for a bad choice.
"""

from __future__ import annotations

import difflib
import re
import tomllib
import types
from enum import Enum
from pathlib import Path
from typing import Any, Literal, TypeVar, Union, get_args, get_origin

import msgspec

from vigateway.errors import ConfigError
from vigateway.small_files import read_small_file

T = TypeVar("T")

_AT = re.compile(
    r"^(?P<message>.*?)(?: - at (?P<dict_key>`key` in )?`\$(?P<path>[^`]*)`)?$", re.DOTALL
)
_UNKNOWN = re.compile(r"^Object contains unknown field `(?P<name>[^`]+)`$")
_PARTS = re.compile(r"[^.\[\]]+|\[\d+\]")


def _unwrap(tp: Any) -> list[Any]:  # noqa: ANN401 (a typing construct of any kind)
    """The alternatives of a union (or the type itself), with Annotated stripped."""
    origin = get_origin(tp)
    if origin is Union or origin is types.UnionType:
        return [t for a in get_args(tp) for t in _unwrap(a)]
    if origin is not None and hasattr(tp, "__metadata__"):  # Annotated[...]
        return _unwrap(get_args(tp)[0])
    return [tp]


def _step(current: Any, part: str) -> Any:  # noqa: ANN401 (a typing construct of any kind)
    """The declared type one key further down, or None."""
    for alt in _unwrap(current):
        origin = get_origin(alt)
        if part.startswith("[") and origin is list:
            return get_args(alt)[0]
        if not part.startswith("[") and origin is dict:
            return get_args(alt)[1]
        if isinstance(alt, type) and issubclass(alt, msgspec.Struct):
            fields = {f.encode_name: f.type for f in msgspec.structs.fields(alt)}
            if part in fields:
                return fields[part]
    return None


def _type_at(root: type, key: str) -> Any:  # noqa: ANN401 (a typing construct of any kind)
    """The declared type at a key path, or None when the path leaves the declared types."""
    current: Any = root
    for part in _PARTS.findall(key):
        current = _step(current, part)
        if current is None:
            return None
    return current


def _name_dict_keys(raw: Any, root: type, at: str) -> str:  # noqa: ANN401 (a TOML document)
    """Replace msgspec's ``[...]`` for a dict key by the key whose value fails to convert."""
    out: list[str] = []
    node, current = raw, root
    for part in re.findall(r"\[\.\.\.\]|\[\d+\]|[^.\[\]]+", at):
        if part == "[...]":
            value_type = _step(current, "key")
            bad = None
            for name, value in node.items() if isinstance(node, dict) else ():
                try:
                    msgspec.convert(value, value_type)
                except msgspec.ValidationError:
                    bad = name
                    break
            if bad is None:
                return ".".join(out) + "".join(["[...]"])
            out.append(str(bad))
            node, current = node[bad], value_type
            continue
        if part.startswith("["):
            node = node[int(part[1:-1])] if isinstance(node, list) else None
            out[-1] += part
        else:
            node = node.get(part) if isinstance(node, dict) else None
            out.append(part)
        current = _step(current, part)
    return ".".join(out)


def _choices(tp: Any) -> list[str]:  # noqa: ANN401 (a typing construct of any kind)
    out: list[str] = []
    for alt in _unwrap(tp):
        if get_origin(alt) is Literal:
            out.extend(str(a) for a in get_args(alt))
        elif isinstance(alt, type) and issubclass(alt, Enum):
            out.extend(str(m.value) for m in alt)
    return out


def translate(
    err: msgspec.ValidationError,
    root: type,
    path: str,
    raw: Any = None,  # noqa: ANN401 (the TOML document, to name dict keys)
) -> ConfigError:
    """Turn a msgspec validation error into a ConfigError with the key and a hint."""
    match = _AT.match(str(err))
    message, at = (match["message"], match["path"]) if match else (str(err), None)
    key = (at or "").lstrip(".")
    if "[...]" in key and raw is not None:
        key = _name_dict_keys(raw, root, key)
    unknown = _UNKNOWN.match(message)
    if unknown:
        name = unknown["name"]
        known = [
            f.encode_name
            for alt in _unwrap(_type_at(root, key))
            if isinstance(alt, type) and issubclass(alt, msgspec.Struct)
            for f in msgspec.structs.fields(alt)
        ]
        hint = difflib.get_close_matches(name, known, n=1)
        suffix = f" (did you mean {hint[0]!r}?)" if hint else f" (known keys: {', '.join(known)})"
        full = f"{key}.{name}" if key else name
        return ConfigError("unknown key" + suffix, path=path, key=full)
    tp = _type_at(root, key)
    if match and match["dict_key"]:  # a table's key, not its value
        tp = next((get_args(alt)[0] for alt in _unwrap(tp) if get_origin(alt) is dict), None)
        message = message.replace("value", "key", 1)
    allowed = _choices(tp)
    if allowed and message.startswith(("Invalid enum value", "Invalid enum key")):
        message += f" (allowed: {', '.join(repr(a) for a in allowed)})"
    return ConfigError(message, path=path, key=key or None)


def decode(data: bytes | str, root: type[T], path: str) -> T:
    """Decode a TOML document into ``root``; any mistake is a ConfigError naming ``path``."""
    try:
        raw = tomllib.loads(data.decode() if isinstance(data, bytes) else data)
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as err:
        raise ConfigError(f"not valid TOML: {err}", path=path) from err
    except RecursionError as err:
        raise ConfigError("not valid TOML: nested too deeply", path=path) from err
    try:
        return msgspec.convert(raw, root)
    except msgspec.ValidationError as err:
        raise translate(err, root, path, raw) from err
    except RecursionError as err:  # pragma: no cover - tomllib refuses such nesting first
        raise ConfigError("nested too deeply", path=path) from err


def read(path: Path, root: type[T]) -> T:
    """Read and decode a TOML file."""
    return decode(read_small_file(path), root, str(path))
