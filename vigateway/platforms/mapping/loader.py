"""Loading a mapping: the TOML file checked against its schema and against the DBC.

Every mistake is a :class:`~vigateway.errors.ConfigError` naming the file, the key and the DBC,
with a "did you mean" where a name is close.
"""

from __future__ import annotations

import difflib
import importlib.resources
import math
import os
from pathlib import Path

import cantools
import msgspec
from cantools.database.can import Message, Signal

from vigateway import settings_files
from vigateway.errors import ConfigError, DbcError
from vigateway.messages import ControlKind
from vigateway.platforms.mapping.codec import (
    Binding,
    Conversion,
    MessageCodec,
    VehicleMapping,
    physical_range,
    raw_range,
)
from vigateway.platforms.mapping.schema import (
    ENUMS,
    MAX_SCALE,
    MIN_SCALE,
    REQUIRED,
    RX_OPEN,
    RX_TARGETS,
    TX_FIELDS,
    DbcResource,
    Flag,
    Geometry,
    MappingSpec,
    MessageSpec,
    PlatformSpec,
    SignalSpec,
)
from vigateway.small_files import load_dbc

# --- loading ---------------------------------------------------------------------------------


class _Loader:
    def __init__(self, path: Path, dbc_name: str) -> None:
        self.path = path
        self.dbc_name = dbc_name

    def error(self, key: str, message: str) -> ConfigError:
        return ConfigError(message, path=str(self.path), key=key)

    def close(self, name: str, known: list[str]) -> str:
        hint = difflib.get_close_matches(name, known, n=1)
        return f" (did you mean {hint[0]!r}?)" if hint else ""

    def unique(self, spec: MappingSpec) -> None:
        """Each message is mapped once; a control message once per control command kind."""
        seen: dict[str, tuple[str, frozenset[str] | None]] = {}  # first key, kinds (None: all)
        keyed = [(f"tx[{i}]", m) for i, m in enumerate(spec.tx)]
        keyed += [(f"rx[{i}]", m) for i, m in enumerate(spec.rx)]
        for key, message in keyed:
            if message.control_kinds is not None:
                if message.command != "control":
                    raise self.error(f"{key}.control_kinds", "only control messages have this key")
                if not message.control_kinds:
                    raise self.error(f"{key}.control_kinds", "name at least one control kind")
            kinds = None if message.control_kinds is None else frozenset(message.control_kinds)
            earlier = seen.get(message.message)
            if earlier is None:
                seen[message.message] = (key, kinds)
                continue
            where, taken = earlier
            if kinds is None or taken is None or kinds & taken:
                both = "" if kinds is None or taken is None else ", ".join(sorted(kinds & taken))
                raise self.error(
                    f"{key}.message",
                    f"message {message.message!r} is already mapped at {where}"
                    + (f" for {both}" if both else ""),
                )
            seen[message.message] = (where, taken | kinds)

    def message(self, db: cantools.database.can.Database, key: str, name: str) -> Message:
        try:
            return db.get_message_by_name(name)
        except KeyError:
            known = [m.name for m in db.messages]
            raise self.error(
                key, f"no message {name!r} in {self.dbc_name}{self.close(name, known)}"
            ) from None

    def signal(self, message: Message, key: str, name: str) -> Signal:
        try:
            return message.get_signal_by_name(name)
        except KeyError:
            known = [s.name for s in message.signals]
            raise self.error(
                key,
                f"no signal {name!r} in message {message.name!r} of {self.dbc_name}"
                f"{self.close(name, known)}",
            ) from None

    def fits(self, signal: Signal, key: str, value: float, what: str, *, dbc_range: bool) -> None:
        # What is sent must fit the DBC's range (strict encoding); what is received only the
        # bits, since a DBC's declared range can be narrower than its own value table.
        lo, hi = physical_range(signal) if dbc_range else raw_range(signal)
        if not lo - 1e-9 <= value <= hi + 1e-9:
            raise self.error(
                key,
                f"{what} {value:g} does not fit signal {signal.name!r} of {self.dbc_name} "
                f"(range {lo:g} .. {hi:g})",
            )

    def codec(
        self,
        db: cantools.database.can.Database,
        spec: MessageSpec,
        key: str,
        *,
        tx: bool,
        platform: PlatformSpec,
    ) -> MessageCodec:
        message = self.message(db, f"{key}.message", spec.message)
        if tx and spec.command is None:
            raise self.error(
                f"{key}.command",
                "a sent message needs command = 'control' | 'raw' | 'state' | 'heartbeat'",
            )
        if not tx:
            for attr in ("command", "enable"):
                if getattr(spec, attr) is not None:
                    raise self.error(f"{key}.{attr}", "only sent messages have this key")
        for attr in ("enable", "counter"):
            name = getattr(spec, attr)
            if name is not None:
                self.signal(message, f"{key}.{attr}", name)
        if spec.checksum is not None:
            self.signal(message, f"{key}.checksum.signal", spec.checksum.signal)
        bindings: list[Binding] = []
        constants: dict[str, float] = {}
        engaged_constants: dict[str, float] = {}
        allowed = TX_FIELDS[spec.command] if tx and spec.command else RX_TARGETS
        for sig_name, raw_spec in spec.signals.items():
            skey = f"{key}.signals.{sig_name}"
            signal = self.signal(message, skey, sig_name)
            sspec = SignalSpec(field=raw_spec) if isinstance(raw_spec, str) else raw_spec
            if (sspec.field is None) == (sspec.value is None):
                raise self.error(skey, "give exactly one of field or value")
            self.expressions(signal, sspec, skey, tx=tx)
            if sspec.value is not None:
                self.fits(signal, f"{skey}.value", sspec.value, "value", dbc_range=True)
                (engaged_constants if sspec.engaged_only else constants)[sig_name] = sspec.value
                continue
            target = sspec.field
            assert target is not None  # noqa: S101 (checked just above)
            if target not in allowed and (tx or not RX_OPEN.match(target)):
                kind = f"{spec.command} messages" if tx else "received messages"
                known = sorted(allowed)
                raise self.error(
                    f"{skey}.field",
                    f"unknown field {target!r} for {kind}{self.close(target, known)}",
                )
            bindings.append(
                Binding(
                    signal,
                    target,
                    self.conversion(signal, sspec, target, skey, platform),
                    sign_from_gear=sspec.sign_from_gear,
                    absolute=sspec.absolute,
                    floor=sspec.floor,
                    default=sspec.default,
                    sign=sspec.sign,
                    limit=sspec.limit or 0.0,
                    disengage=sspec.disengage,
                    sign_from=tuple(sspec.sign_from or ()),
                )
            )
        return MessageCodec(spec, message, bindings, constants, engaged_constants)

    def expressions(self, signal: Signal, spec: SignalSpec, key: str, *, tx: bool) -> None:
        """Check a signal's expressions: each needs its companions and fits the signal."""
        used = [
            name
            for name, on in (
                ("floor", spec.floor is not None),
                ("default", spec.default is not None),
                ("sign", spec.sign is not None),
                ("limit", spec.limit is not None),
                ("engaged_only", spec.engaged_only),
            )
            if on
        ]
        if used and not tx:
            raise self.error(f"{key}.{used[0]}", "only sent signals have this key")
        if spec.disengage and (tx or not (spec.field or "").startswith("fault.")):
            raise self.error(f"{key}.disengage", "only received fault.<name> signals disengage")
        if spec.sign_from is not None and (tx or spec.field != "odometry.velocity_mps"):
            raise self.error(f"{key}.sign_from", "only a received odometry.velocity_mps takes it")
        for name, bound in (("floor", spec.floor), ("default", spec.default)):
            if bound is None:
                continue
            if not spec.absolute or spec.field is None:
                raise self.error(f"{key}.{name}", f"a {name} needs a field and absolute = true")
            if not bound > 0:
                raise self.error(f"{key}.{name}", f"must be > 0, got {bound:g}")
            self.fits(signal, f"{key}.{name}", bound, name, dbc_range=True)
        if (spec.sign is None) != (spec.limit is None):
            missing = "limit" if spec.limit is None else "sign"
            raise self.error(f"{key}.{used[0]}", f"sign and limit go together: give {missing}")
        if spec.limit is not None:
            if spec.field is None or spec.absolute or spec.map is not None:
                raise self.error(f"{key}.limit", "sign/limit need a number field, not absolute")
            if not spec.limit > 0:
                raise self.error(f"{key}.limit", f"must be > 0, got {spec.limit:g}")
        if spec.engaged_only and spec.value is None:
            raise self.error(f"{key}.engaged_only", "engaged_only needs a value")

    def _check_scale(self, scale: float, factor: float, key: str) -> None:
        """A scale that reads a signal's whole range as zero, or as infinities, is an error.

        A speed that reads 0 at 4.7 m/s lets a shift to Park through.
        """
        if factor == 0:
            raise self.error(f"{key}.scale", "must not be 0")
        if not MIN_SCALE <= abs(scale) <= MAX_SCALE:
            msg = f"must be from {MIN_SCALE:g} to {MAX_SCALE:g} in magnitude, got {scale!r}"
            raise self.error(f"{key}.scale", msg)

    def conversion(
        self, signal: Signal, spec: SignalSpec, target: str, key: str, platform: PlatformSpec
    ) -> Conversion:
        enum = ENUMS.get(target)
        if spec.map is not None and enum is None:
            raise self.error(f"{key}.map", f"{target!r} is not an enum field: no map")
        if enum is not None:
            codes: dict[int, int] = {}
            if spec.map is None:
                codes = {int(m): int(m) for m in enum}
            else:
                for name, code in spec.map.items():
                    try:
                        member = enum[name]
                    except KeyError:
                        known = [m.name for m in enum]
                        raise self.error(
                            f"{key}.map.{name}",
                            f"not a {enum.__name__} value{self.close(name, known)}; "
                            f"known: {', '.join(known)}",
                        ) from None
                    codes[int(member)] = code
            for value, code in codes.items():
                self.fits(
                    signal,
                    f"{key}.map",
                    code,
                    f"code of {enum(value).name}",
                    dbc_range=not target.startswith("state."),
                )
            required = REQUIRED.get(target, frozenset())
            missing = sorted(required - set(codes))
            if missing and spec.map is not None:
                names = ", ".join(enum(v).name for v in missing)
                raise self.error(f"{key}.map", f"no code for {names}")
            names_of: dict[int, int] = {}
            for value, code in codes.items():
                names_of.setdefault(code, value)
            return Conversion(
                codes=codes,
                names=names_of,
                values=frozenset(int(m) for m in enum),
                flag=enum is Flag,
            )
        factor = spec.scale * (-1.0 if spec.invert else 1.0)
        if spec.steering_ratio:
            factor *= platform.steering_ratio
        if spec.degrees:
            factor *= 180.0 / math.pi
        self._check_scale(spec.scale, factor, key)
        return Conversion(factor=factor, offset=spec.offset)


def _dbc_path(mapping: Path, dbc: str | DbcResource) -> Path:
    """Where the DBC a mapping names is: beside the mapping, or in its package."""
    if isinstance(dbc, str):
        return Path(os.path.normpath(mapping.parent / dbc))
    try:
        ref = importlib.resources.files(dbc.package) / dbc.resource
    except ModuleNotFoundError as err:
        msg = f"no package {dbc.package!r} for the DBC resource {dbc.resource!r}"
        raise ConfigError(msg, path=str(mapping), key="platform.dbc.package") from err
    if not isinstance(ref, Path):  # pragma: no cover - an installed package is on a file system
        msg = f"{dbc.package}/{dbc.resource}: the package is not on a file system"
        raise ConfigError(msg, path=str(mapping), key="platform.dbc")
    return ref


def load_mapping(
    path: str | Path,
    dbc: str | Path | None = None,
    *,
    geometry: Geometry | None = None,
    control_kind: ControlKind = "ackermann",
) -> VehicleMapping:
    """Load and validate a mapping file.

    ``dbc`` overrides the DBC path it names, ``geometry`` the wheelbase and steering ratio of
    its ``[platform]`` table (a vehicle's own, from its config); ``control_kind`` is the
    gateway's control command kind, which picks the sent messages mapped for it.
    """
    path = Path(path)
    spec = settings_files.read(path, MappingSpec)
    if geometry is not None:
        changes = {k: v for k, v in msgspec.structs.asdict(geometry).items() if v is not None}
        spec = msgspec.structs.replace(
            spec, platform=msgspec.structs.replace(spec.platform, **changes)
        )
    dbc_path = Path(dbc) if dbc is not None else _dbc_path(path, spec.platform.dbc)
    try:
        db = load_dbc(dbc_path, strict=True)
    except DbcError as err:
        hint = "" if dbc_path.exists() else " (set [platform] dbc in the config, or give --dbc)"
        raise ConfigError(f"{err}{hint}", path=str(path), key="platform.dbc") from err
    loader = _Loader(path, dbc_path.name)
    loader.unique(spec)
    tx = tuple(
        loader.codec(db, m, f"tx[{i}]", tx=True, platform=spec.platform)
        for i, m in enumerate(spec.tx)
        if m.control_kinds is None or control_kind in m.control_kinds
    )
    rx = tuple(
        loader.codec(db, m, f"rx[{i}]", tx=False, platform=spec.platform)
        for i, m in enumerate(spec.rx)
    )
    received = {b.target for c in rx for b in c.bindings}
    for i, codec in enumerate(rx):
        for b in codec.bindings:
            missing = [t for t in b.sign_from if t not in received]
            if missing:
                key = f"rx[{i}].signals.{b.signal.name}.sign_from"
                raise loader.error(key, f"no received signal carries {missing[0]!r}")
    return VehicleMapping(path, dbc_path, spec.platform, tx, rx)
