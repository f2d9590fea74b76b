"""Bad mappings, bad DBCs and bad frames: each a clear error or a counted rejection."""

from __future__ import annotations

import math
import uuid
from pathlib import Path
from struct import pack

import can
import pytest

from vigateway.bus import ManagedBus
from vigateway.errors import ConfigError
from vigateway.messages import Gear
from vigateway.platforms.dbc import GenericDbcPlatform
from vigateway.platforms.interface import PlatformStatus
from vigateway.platforms.mapping import load_mapping

from .rig import ROOT

MS = 1_000_000

DBC = (ROOT / "dbc" / "vigateway_dbw.dbc").as_posix()

GOOD = f'''
[platform]
name = "test"
dbc = "{DBC}"

[[tx]]
message = "VGW_ControlCmd"
command = "control"
cycle_ms = 20
enable = "EnableCmd"
counter = "Counter"
checksum = {{ signal = "Checksum", kind = "crc8_j1850" }}
signals.AccelCmd = "accel_mps2"

[[tx]]
message = "VGW_StateCmd"
command = "state"
cycle_ms = 100

[tx.signals.GearCmd]
field = "gear"
map = {{ NO_COMMAND = 0, DRIVE = 1, REVERSE = 2, PARK = 3, LOW = 4, NEUTRAL = 5 }}

[[rx]]
message = "VEH_Odometry"
cycle_ms = 20
counter = "Counter"
checksum = {{ signal = "Checksum", kind = "crc8_j1850" }}
signals.VelocityMps = "odometry.velocity_mps"
'''


def write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "car.toml"
    path.write_text(text)
    return path


def test_good_mapping_loads(tmp_path: Path) -> None:
    mapping = load_mapping(write(tmp_path, GOOD))
    assert [c.name for c in mapping.tx] == ["VGW_ControlCmd", "VGW_StateCmd"]
    assert mapping.dbc_path == Path(DBC)


@pytest.mark.parametrize(
    ("old", "new", "key", "message"),
    [
        (
            'signals.AccelCmd = "accel_mps2"',
            'signals.AccelCmnd = "accel_mps2"',
            "tx[0].signals.AccelCmnd",
            "no signal 'AccelCmnd' in message 'VGW_ControlCmd' of vigateway_dbw.dbc "
            "(did you mean 'AccelCmd'?)",
        ),
        (
            'message = "VEH_Odometry"',
            'message = "VEH_Odometri"',
            "rx[0].message",
            "no message 'VEH_Odometri' in vigateway_dbw.dbc (did you mean 'VEH_Odometry'?)",
        ),
        (
            'signals.AccelCmd = "accel_mps2"',
            'signals.AccelCmd = "acel_mps2"',
            "tx[0].signals.AccelCmd.field",
            "unknown field 'acel_mps2' for control messages (did you mean 'accel_mps2'?)",
        ),
        (
            'signals.VelocityMps = "odometry.velocity_mps"',
            'signals.VelocityMps = "odometry.speed"',
            "rx[0].signals.VelocityMps.field",
            "unknown field 'odometry.speed' for received messages",
        ),
        (
            "DRIVE = 1, REVERSE",
            "DRIVE = 1, REVERS",
            "tx[1].signals.GearCmd.map.REVERS",
            "not a Gear value (did you mean 'REVERSE'?)",
        ),
        (
            "LOW = 4, NEUTRAL = 5",
            "LOW = 4",
            "tx[1].signals.GearCmd.map",
            "no code for NEUTRAL",
        ),
        (
            "NEUTRAL = 5",
            "NEUTRAL = 9",
            "tx[1].signals.GearCmd.map",
            "code of NEUTRAL 9 does not fit signal 'GearCmd' of vigateway_dbw.dbc (range 0 .. 5)",
        ),
        (
            'counter = "Counter"\nchecksum = { signal = "Checksum", kind = "crc8_j1850" }\n'
            "signals.AccelCmd",
            'counter = "Countr"\nsignals.AccelCmd',
            "tx[0].counter",
            "no signal 'Countr'",
        ),
        (
            'kind = "crc8_j1850" }\nsignals.AccelCmd',
            'kind = "crc16" }\nsignals.AccelCmd',
            "tx[0].checksum.kind",
            "Invalid enum value 'crc16' (allowed: 'none', 'xor8', 'sum8', 'sum8_inv', "
            "'crc8_j1850')",
        ),
        (
            'command = "control"',
            'command = "steering"',
            "tx[0].command",
            "Invalid enum value 'steering' (allowed: 'control', 'raw', 'state', 'heartbeat')",
        ),
        (
            'command = "control"\n',
            "",
            "tx[0].command",
            "a sent message needs command",
        ),
        (
            "cycle_ms = 20\nenable",
            "cycle_ms = 0\nenable",
            "tx[0].cycle_ms",
            "Expected `float` >= 1.0",
        ),
        (
            'signals.AccelCmd = "accel_mps2"',
            'signals.AccelCmd = { field = "accel_mps2", scael = 2 }',
            "tx[0].signals.AccelCmd.scael",
            "unknown key (did you mean 'scale'?)",
        ),
        (
            'signals.AccelCmd = "accel_mps2"',
            "signals.AccelCmd = { value = 50 }",
            "tx[0].signals.AccelCmd.value",
            "value 50 does not fit signal 'AccelCmd' of vigateway_dbw.dbc (range -10 .. 10)",
        ),
        (
            'signals.AccelCmd = "accel_mps2"',
            'signals.AccelCmd = { field = "accel_mps2", value = 1 }',
            "tx[0].signals.AccelCmd",
            "give exactly one of field or value",
        ),
        (
            'signals.AccelCmd = "accel_mps2"',
            'signals.AccelCmd = { field = "accel_mps2", map = { ON = 1 } }',
            "tx[0].signals.AccelCmd.map",
            "'accel_mps2' is not an enum field",
        ),
        (
            'signals.AccelCmd = "accel_mps2"',
            'signals.AccelCmd = { field = "accel_mps2", scale = 0 }',
            "tx[0].signals.AccelCmd.scale",
            "must not be 0",
        ),
        # Values that switched a safety rule off and passed `check` (hostile round 2, item 5).
        (
            'signals.AccelCmd = "accel_mps2"',
            'signals.AccelCmd = { field = "accel_mps2", scale = 1e-12 }',
            "tx[0].signals.AccelCmd.scale",
            "must be from 1e-09 to 1e+09 in magnitude",
        ),
        (
            'signals.VelocityMps = "odometry.velocity_mps"',
            'signals.VelocityMps = { field = "odometry.velocity_mps", scale = 1e308, '
            "degrees = true }",
            "rx[0].signals.VelocityMps.scale",
            "Expected `float` <= 1000000000.0",
        ),
        (
            'signals.AccelCmd = "accel_mps2"',
            'signals.AccelCmd = { field = "accel_mps2", offset = nan }',
            "tx[0].signals.AccelCmd.offset",
            "Expected `float`",
        ),
        ("cycle_ms = 20\nenable", "cycle_ms = inf\nenable", "tx[0].cycle_ms", "<= 10000.0"),
        (
            'message = "VEH_Odometry"\ncycle_ms = 20\n',
            'message = "VEH_Odometry"\ncycle_ms = 20\nstale_after_ms = 1e300\n',
            "rx[0].stale_after_ms",
            "<= 60000.0",
        ),
        ('name = "test"', 'name = "test"\nwheelbase_m = inf', "platform.wheelbase_m", "<= 20"),
        (
            'name = "test"',
            'name = "test"\ndbw_debounce = 1000000',
            "platform.dbw_debounce",
            "<= 1000",
        ),
        (
            'message = "VEH_Odometry"\ncycle_ms = 20\n',
            'message = "VEH_Odometry"\ncycle_ms = 20\nenable = "Counter"\n',
            "rx[0].enable",
            "only sent messages have this key",
        ),
        (
            'message = "VEH_Odometry"',
            'message = "VGW_ControlCmd"',
            "rx[0].message",
            "message 'VGW_ControlCmd' is already mapped at tx[0]",
        ),
    ],
)
def test_mistakes_name_file_key_and_dbc(
    tmp_path: Path, old: str, new: str, key: str, message: str
) -> None:
    assert old in GOOD
    path = write(tmp_path, GOOD.replace(old, new, 1))
    with pytest.raises(ConfigError) as info:
        load_mapping(path)
    err = info.value
    assert (err.path, err.key) == (str(path), key)
    assert message in str(err)


def test_dbc_that_fails_to_parse(tmp_path: Path) -> None:
    bad = tmp_path / "broken.dbc"
    bad.write_text('VERSION ""\nBO_ 1 X: 8 Y\n SG_ A : 0|8@1+ (1,0) [0|1 "" Y\n')
    path = write(tmp_path, GOOD.replace(DBC, bad.as_posix()))
    with pytest.raises(ConfigError, match=r"platform.dbc: .*broken.dbc: not a valid DBC"):
        load_mapping(path)


def test_missing_dbc_says_how_to_give_one(tmp_path: Path) -> None:
    path = write(tmp_path, GOOD.replace(DBC, "nowhere.dbc"))
    with pytest.raises(ConfigError, match=r"DBC not found \(set \[platform\] dbc"):
        load_mapping(path)
    # --dbc wins over the mapping's path.
    assert load_mapping(path, dbc=DBC).dbc_path == Path(DBC)


def test_bad_frames_are_rejected_and_counted(tmp_path: Path) -> None:
    channel = f"bad-{uuid.uuid4().hex}"
    bus = can.Bus(interface="virtual", channel=channel)
    try:
        platform = GenericDbcPlatform.create(ManagedBus(lambda: bus), mapping=write(tmp_path, GOOD))
        codec = platform.mapping.rx[0]
        good = codec.encode({"odometry.velocity_mps": 3.0}, enable=False, counter=0)
        assert (
            platform.update(can.Message(arbitration_id=0x200, is_extended_id=False, data=good), 1)
            is PlatformStatus.OK
        )
        short = can.Message(arbitration_id=0x200, is_extended_id=False, data=good[:6])
        assert platform.update(short, 2) is PlatformStatus.INVALID
        corrupt = codec.corrupt_checksum(
            codec.encode({"odometry.velocity_mps": 9.0}, enable=False, counter=1)
        )
        assert platform.update(
            can.Message(arbitration_id=0x200, is_extended_id=False, data=corrupt), 3
        ) is (PlatformStatus.INVALID)
        skipped = codec.encode({"odometry.velocity_mps": 9.0}, enable=False, counter=5)
        assert platform.update(
            can.Message(arbitration_id=0x200, is_extended_id=False, data=skipped), 4
        ) is (PlatformStatus.INVALID)
        assert platform.counters == {
            "rx_ok": 1,
            "wrong_length": 1,
            "bad_checksum": 1,
            "bad_counter": 1,
        }
        # Three rejections in a row: stale, although the last good frame is recent.
        assert platform.stale_reports(5) == ("VEH_Odometry",)
        odometry = platform.odometry
        assert odometry is not None
        assert odometry.value.velocity_mps == 3.0  # nothing of the bad frames was taken
        error = can.Message(arbitration_id=0x200, is_extended_id=False, is_error_frame=True)
        assert platform.update(error, 6) is PlatformStatus.UNSUPPORTED
        assert platform.counters["error_frame"] == 1
    finally:
        bus.shutdown()


def test_our_command_ids_from_another_node_and_reports_too_fast_are_counted(
    tmp_path: Path,
) -> None:
    channel = f"rate-{uuid.uuid4().hex}"
    bus = can.Bus(interface="virtual", channel=channel)
    try:
        platform = GenericDbcPlatform.create(ManagedBus(lambda: bus), mapping=write(tmp_path, GOOD))
        ours = can.Message(arbitration_id=0x100, is_extended_id=False, data=bytes(8))
        assert platform.update(ours, 0) is PlatformStatus.FOREIGN
        assert platform.counters == {"foreign_tx_id": 1}
        codec = platform.mapping.rx[0]
        cycle_ns = 20 * MS

        def feed(times_ns: list[int], counter: int) -> int:
            for t in times_ns:
                data = codec.encode({"odometry.velocity_mps": 1.0}, enable=False, counter=counter)
                counter = (counter + 1) % 16
                frame = can.Message(arbitration_id=0x200, is_extended_id=False, data=data)
                assert platform.update(frame, t) is PlatformStatus.OK
            return counter

        # At the cycle rate, but seen in pairs (a receiver that stalls every other cycle):
        # never too fast.
        counter = feed([(i // 2) * 2 * cycle_ns for i in range(40)], 0)
        assert "rate_high_VEH_Odometry" not in platform.counters
        # Twice the cycle rate (a second sender): counted once per window of ten cycles.
        feed([40 * cycle_ns + i * cycle_ns // 2 for i in range(80)], counter)
        assert platform.counters["rate_high_VEH_Odometry"] >= 3
    finally:
        bus.shutdown()


@pytest.mark.parametrize(
    ("signal", "key", "message"),
    [
        ('{ field = "steer_rate_radps", floor = 1 }', "floor", "needs a field and absolute"),
        ('{ field = "accel_mps2", sign = "positive" }', "sign", "give limit"),
        ('{ field = "accel_mps2", limit = 3 }', "limit", "give sign"),
        ('{ field = "accel_mps2", sign = "positive", limit = -1 }', "limit", "must be > 0"),
        ('{ field = "accel_mps2", sign = "up", limit = 1 }', "sign", "Invalid enum value 'up'"),
        (
            '{ field = "accel_mps2", absolute = true, sign = "positive", limit = 1 }',
            "limit",
            "not absolute",
        ),
        ('{ field = "accel_mps2", engaged_only = true }', "engaged_only", "needs a value"),
        ('{ field = "steer_rate_radps", absolute = true, floor = 99 }', "floor", "does not fit"),
        ('{ field = "steer_rate_radps", absolute = true, floor = 0 }', "floor", "must be > 0"),
        ('{ field = "steer_rate_radps", default = 1 }', "default", "needs a field and absolute"),
        ('{ field = "steer_rate_radps", absolute = true, default = -1 }', "default", "must be > 0"),
        ('{ field = "steer_rate_radps", absolute = true, default = 99 }', "default", "not fit"),
        ('{ field = "accel_mps2", floo = 1 }', "floo", "unknown key"),
    ],
)
def test_expressions_are_checked_at_load(
    tmp_path: Path, signal: str, key: str, message: str
) -> None:
    text = GOOD.replace('signals.AccelCmd = "accel_mps2"', f"signals.AccelCmd = {signal}")
    with pytest.raises(ConfigError) as info:
        load_mapping(write(tmp_path, text))
    assert f"tx[0].signals.AccelCmd.{key}" in str(info.value)
    assert message in str(info.value)


def test_expressions_on_received_signals_are_refused(tmp_path: Path) -> None:
    text = GOOD.replace(
        'signals.VelocityMps = "odometry.velocity_mps"',
        'signals.VelocityMps = { field = "odometry.velocity_mps", sign = "positive", limit = 1 }',
    )
    with pytest.raises(ConfigError, match=r"rx\[0\].signals.VelocityMps.sign: only sent signals"):
        load_mapping(write(tmp_path, text))


@pytest.mark.parametrize(
    ("old", "new", "key"),
    [
        (
            'signals.AccelCmd = "accel_mps2"',
            'signals.AccelCmd = { field = "accel_mps2", disengage = true }',
            "tx[0].signals.AccelCmd.disengage",
        ),
        (
            'signals.VelocityMps = "odometry.velocity_mps"',
            'signals.VelocityMps = { field = "odometry.velocity_mps", disengage = true }',
            "rx[0].signals.VelocityMps.disengage",
        ),
    ],
)
def test_only_received_fault_bits_disengage(tmp_path: Path, old: str, new: str, key: str) -> None:
    with pytest.raises(ConfigError) as info:
        load_mapping(write(tmp_path, GOOD.replace(old, new)))
    assert f"{key}: only received fault.<name> signals disengage" in str(info.value)


def test_sign_from_names_received_targets(tmp_path: Path) -> None:
    text = GOOD.replace(
        'signals.VelocityMps = "odometry.velocity_mps"',
        'signals.VelocityMps = { field = "odometry.velocity_mps", sign_from = ["extra.wheels"] }',
    )
    with pytest.raises(ConfigError) as info:
        load_mapping(write(tmp_path, text))
    assert "rx[0].signals.VelocityMps.sign_from: no received signal carries 'extra.wheels'" in str(
        info.value
    )
    tx = GOOD.replace(
        'signals.AccelCmd = "accel_mps2"',
        'signals.AccelCmd = { field = "accel_mps2", sign_from = ["x"] }',
    )
    with pytest.raises(ConfigError, match=r"AccelCmd.sign_from: only a received odometry"):
        load_mapping(write(tmp_path, tx))


CONTROL_AGAIN = """
[[tx]]
message = "VGW_ControlCmd"
command = "control"
cycle_ms = 20
enable = "EnableCmd"
counter = "Counter"
checksum = { signal = "Checksum", kind = "crc8_j1850" }
signals.SteerAngleCmd = "steer_rad"
"""


def with_kinds(first: str | None, second: str | None) -> str:
    head, tail = GOOD.split('command = "control"', 1)
    again = CONTROL_AGAIN
    if first is not None:
        head += f"control_kinds = {first}\n"
    if second is not None:
        again = again.replace(
            'command = "control"', f'command = "control"\ncontrol_kinds = {second}'
        )
    return head + 'command = "control"' + tail + again


def test_a_control_message_mapped_per_control_kind_picks_its_layout(tmp_path: Path) -> None:
    path = write(tmp_path, with_kinds('["ackermann", "basic"]', '["high_level"]'))
    for kind, field in (
        ("ackermann", "accel_mps2"),
        ("basic", "accel_mps2"),
        ("high_level", "steer_rad"),
    ):
        mapping = load_mapping(path, control_kind=kind)  # type: ignore[arg-type]
        control = [c for c in mapping.tx if c.spec.command == "control"]
        assert [b.target for c in control for b in c.bindings] == [field]
    # A kind no layout names: the message is not sent (the platform says the kind is unsupported).
    assert [c.name for c in load_mapping(path, control_kind="raw").tx] == ["VGW_StateCmd"]


@pytest.mark.parametrize(
    ("first", "second", "message"),
    [
        (None, None, "already mapped at tx[0]"),
        (None, '["high_level"]', "already mapped at tx[0]"),
        ('["ackermann"]', None, "already mapped at tx[0]"),
        ('["ackermann", "basic"]', '["basic"]', "already mapped at tx[0] for basic"),
        ("[]", '["basic"]', "name at least one control kind"),
        ('["fast"]', '["basic"]', "Invalid enum value 'fast'"),
    ],
)
def test_control_kinds_must_not_overlap(
    tmp_path: Path, first: str | None, second: str | None, message: str
) -> None:
    with pytest.raises(ConfigError) as info:
        load_mapping(write(tmp_path, with_kinds(first, second)))
    assert message in str(info.value)


def test_control_kinds_only_on_control_messages(tmp_path: Path) -> None:
    text = GOOD.replace('command = "state"', 'command = "state"\ncontrol_kinds = ["basic"]')
    with pytest.raises(ConfigError, match=r"tx\[1\].control_kinds: only control messages"):
        load_mapping(write(tmp_path, text))


FLOAT_DBC = """VERSION ""

NS_ :

BS_:

BU_: VGW VEH

BO_ 256 VGW_ControlCmd: 8 VGW
 SG_ AccelCmd : 0|16@1- (0.01,0) [-10|10] "" VEH

BO_ 512 VEH_Odometry: 8 VEH
 SG_ VelocityMps : 0|32@1- (1,0) [-100|100] "m/s" VGW
 SG_ Counter : 32|32@1- (1,0) [0|15] "" VGW

BO_ 513 VEH_State: 8 VEH
 SG_ Fuel : 0|32@1- (1,0) [0|100] "%" VGW
 SG_ Gear : 32|32@1- (1,0) [0|5] "" VGW

SIG_VALTYPE_ 512 VelocityMps : 1;
SIG_VALTYPE_ 512 Counter : 1;
SIG_VALTYPE_ 513 Fuel : 1;
SIG_VALTYPE_ 513 Gear : 1;
"""


def test_a_float_signals_nan_or_infinity_is_unknown_not_a_crash(tmp_path: Path) -> None:
    """IEEE float signals: NaN or infinity in a code, the fuel level or a counter is no value.

    A state field keeps its last value (counted ``unknown_<field>``), a counter that is no
    number refuses its frame (and the next counter is still the one expected), a measurement
    passes as it is.
    """
    (tmp_path / "f.dbc").write_text(FLOAT_DBC)
    mapping = write(
        tmp_path,
        f'''
[platform]
name = "floats"
dbc = "{(tmp_path / "f.dbc").as_posix()}"

[[tx]]
message = "VGW_ControlCmd"
command = "control"
cycle_ms = 20
signals.AccelCmd = "accel_mps2"

[[rx]]
message = "VEH_Odometry"
cycle_ms = 20
counter = "Counter"
signals.VelocityMps = "odometry.velocity_mps"

[[rx]]
message = "VEH_State"
cycle_ms = 100
signals.Fuel = "state.fuel"
signals.Gear = "state.gear"
''',
    )
    channel = f"floats-{uuid.uuid4().hex}"
    bus = can.Bus(interface="virtual", channel=channel)
    try:
        platform = GenericDbcPlatform.create(ManagedBus(lambda: bus), mapping=mapping)

        def frame(ident: int, a: float, b: float) -> can.Message:
            return can.Message(arbitration_id=ident, is_extended_id=False, data=pack("<ff", a, b))

        assert platform.update(frame(0x201, 40.0, 1.0), 1) is PlatformStatus.OK
        for fuel, gear in ((math.nan, 1.0), (40.0, math.inf), (-math.inf, math.nan)):
            assert platform.update(frame(0x201, fuel, gear), 2) is PlatformStatus.OK
            state = platform.state_report
            assert state is not None
            assert (state.value.fuel, state.value.gear) == (40, Gear.DRIVE)
        assert platform.counters["unknown_state.fuel"] == 2
        assert platform.counters["unknown_state.gear"] == 2
        assert platform.update(frame(0x200, 3.0, 0.0), 3) is PlatformStatus.OK
        assert platform.update(frame(0x200, 4.0, math.nan), 4) is PlatformStatus.INVALID
        assert platform.counters["bad_counter"] == 1
        assert platform.update(frame(0x200, math.inf, 1.0), 5) is PlatformStatus.OK
        odometry = platform.odometry
        assert odometry is not None
        assert odometry.value.velocity_mps == math.inf  # a measurement: judged downstream
    finally:
        bus.shutdown()
