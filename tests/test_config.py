"""Configuration files: the example is complete and true; mistakes name the file and the key."""

from __future__ import annotations

import re
import tomllib
from dataclasses import fields
from pathlib import Path

import msgspec
import pytest

from vigateway.cli import main
from vigateway.config import (
    BusSection,
    EmergencySection,
    LinkSection,
    NodeSection,
    PlatformSection,
    PlausibilitySection,
    Ros2Section,
    Ros2Topics,
    SimSection,
    StopSection,
    WatchdogSection,
    load_config,
    parse_config,
)
from vigateway.errors import ConfigError
from vigateway.safety import PROBLEMATIC_REPORTS, Limits, StateMachineConfig, StateMachineReport
from vigateway.safety.envelope import EnvelopeConfig
from vigateway.safety.supervisor import DEFAULT_CAUSES

EXAMPLE = Path(__file__).parent.parent / "configs" / "example.toml"


def _documented(section: str) -> set[str]:
    """Keys of a section, set or shown commented out (``# key = value``)."""
    whole = EXAMPLE.read_text()
    text = whole.split(f"[{section}]", 1)[1].split("\n[", 1)[0]
    tables = re.findall(rf"^\[{re.escape(section)}\.([a-z0-9_]+)\]$", whole, re.MULTILINE)
    return set(re.findall(r"^#? ?([a-z0-9_]+) = ", text, re.MULTILINE)) | set(tables)


@pytest.mark.parametrize(
    ("section", "struct"),
    [
        ("platform", PlatformSection),
        ("bus", BusSection),
        ("node", NodeSection),
        ("watchdog", WatchdogSection),
        ("stop", StopSection),
        ("emergency", EmergencySection),
        ("link", LinkSection),
        ("sim", SimSection),
        ("ros2", Ros2Section),
        ("ros2.topics", Ros2Topics),
        ("plausibility", PlausibilitySection),
    ],
)
def test_example_documents_every_key(section: str, struct: type) -> None:
    assert _documented(section) == set(struct.__struct_fields__)


def test_example_lists_every_key_with_its_default() -> None:
    doc = tomllib.loads(EXAMPLE.read_text())
    names = {f.name for f in fields(StateMachineConfig)}
    assert set(doc["safety"]) == names | {"on_violation", "raise_on"}
    config = load_config(EXAMPLE)
    settings = config.safety
    assert settings.state_machine == StateMachineConfig()
    assert settings.on_violation == "warn"
    assert settings.raise_on == PROBLEMATIC_REPORTS
    assert config.node == NodeSection()
    assert config.watchdog == WatchdogSection()
    assert msgspec.structs.replace(config.stop, causes={}) == StopSection()
    assert config.stop.causes == DEFAULT_CAUSES  # every cause, each with its default
    assert config.emergency == EmergencySection()
    assert config.link == LinkSection()
    assert config.sim == SimSection()
    assert config.ros2 == Ros2Section()
    assert config.envelope == EnvelopeConfig()
    assert set(doc["envelope"]) == {f.name for f in fields(EnvelopeConfig)} - {"wheelbase_m"}


def test_empty_file_is_all_defaults() -> None:
    settings = parse_config("").safety
    assert settings.state_machine == StateMachineConfig()
    assert settings.raise_on == PROBLEMATIC_REPORTS


def test_values_are_taken() -> None:
    settings = parse_config(
        b"""
[safety]
on_violation = "raise"
raise_on = ["remove_gear_command"]
time_step_ms = 20
accel_limits = { min = -4, max = 3, threshold = 0.5 }
"""
    ).safety
    assert settings.on_violation == "raise"
    assert settings.raise_on == frozenset({StateMachineReport.REMOVE_GEAR_COMMAND})
    assert settings.state_machine.time_step_ms == 20
    assert settings.state_machine.accel_limits == Limits(-4.0, 3.0, 0.5)
    assert settings.state_machine.front_wheel_limits == StateMachineConfig().front_wheel_limits


@pytest.mark.parametrize(
    ("doc", "key", "message"),
    [
        ("[saftey]\n", "saftey", "unknown key (did you mean 'safety'?)"),
        (
            "[safety]\nacel_limits = {min=1, max=2, threshold=0}\n",
            "safety.acel_limits",
            "did you mean 'accel_limits'?",
        ),
        ("[safety]\nzzz = 1\n", "safety.zzz", "known keys: on_violation, raise_on,"),
        (
            "[safety]\naccel_limits = {min=1, max=2, threshold=0, x=1}\n",
            "safety.accel_limits.x",
            "unknown key",
        ),
        ("[safety]\ntime_step_ms = -1\n", "safety.time_step_ms", "Expected `float` > 0.0"),
        ("[safety]\ntime_step_ms = 'fast'\n", "safety.time_step_ms", "got `str`"),
        (
            "[safety]\naccel_limits = {min=1, max=2}\n",
            "safety.accel_limits",
            "missing required field `threshold`",
        ),
        (
            "[safety]\naccel_limits = {min=2, max=1, threshold=0}\n",
            "safety.accel_limits",
            "min (2.0) must be below max (1.0)",
        ),
        (
            "[safety]\naccel_limits = {min=-1, max=1, threshold=-1}\n",
            "safety.accel_limits.threshold",
            ">= 0.0",
        ),
        (
            "[safety]\ntimeout_accel_mps2 = 5\n",
            "safety.timeout_accel_mps2",
            "must lie in accel_limits [-3.0, 3.0]",
        ),
        ("[safety]\nhf_window_ms = 50\n", "safety.hf_window_ms", "must be >= time_step_ms"),
        (
            "[safety]\ngear_shift_velocity_threshold_mps = 1e300\n",
            "safety.gear_shift_velocity_threshold_mps",
            "must be at most 5",
        ),
        (
            "[safety]\non_violation = 'loud'\n",
            "safety.on_violation",
            "Invalid enum value 'loud' (allowed: 'warn', 'raise')",
        ),
        (
            "[safety]\nraise_on = ['nope']\n",
            "safety.raise_on[0]",
            "(allowed: 'clamp_past_threshold', 'bad_state',",
        ),
    ],
)
def test_mistakes_name_file_and_key(doc: str, key: str, message: str) -> None:
    with pytest.raises(ConfigError) as info:
        parse_config(doc, "car.toml")
    err = info.value
    assert (err.path, err.key) == ("car.toml", key)
    assert message in str(err)
    assert str(err).startswith(f"car.toml: {key}: ")


def test_bad_toml_names_the_file_and_line() -> None:
    with pytest.raises(ConfigError, match=r"^car.toml: not valid TOML: .*line 2"):
        parse_config("[safety]\ntime_step_ms = \n", "car.toml")


def test_missing_file(tmp_path: Path) -> None:
    missing = tmp_path / "none.toml"
    with pytest.raises(ConfigError, match=r"none.toml: cannot read: No such file"):
        load_config(missing)


def test_cli_reports_config_errors_in_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bad = tmp_path / "car.toml"
    bad.write_text("[safety]\ngear_shift_velocity_threshold_mps = 0\n")
    assert main(["explain", "--config", str(bad)]) == 2
    err = capsys.readouterr().err
    assert err == (
        f"error: {bad}: safety.gear_shift_velocity_threshold_mps: Expected `float` > 0.0\n"
    )


def test_cli_debug_shows_the_traceback(tmp_path: Path) -> None:
    bad = tmp_path / "car.toml"
    bad.write_text("[safety]\nx = 1\n")
    with pytest.raises(ConfigError):
        main(["--debug", "explain", "--config", str(bad)])


def test_demo_in_raise_mode_reports_rejections(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    cfg = tmp_path / "raise.toml"
    cfg.write_text('[safety]\non_violation = "raise"\n')
    assert main(["explain", "--config", str(cfg)]) == 0
    out = capsys.readouterr().out
    assert "raise mode: command rejected (clamp_past_threshold)" in out
    assert "raise mode: command rejected (high_frequency_acceleration_command)" in out
    assert "raise mode: report raised state_transition_timeout" in out
    # The safe command is still what was sent.
    assert "headlight sent: ON" in out


@pytest.mark.parametrize(
    ("doc", "key", "message"),
    [
        (
            "[stop]\nemergency_decel_mps2 = 5\n",
            "stop.emergency_decel_mps2",
            "beyond the braking limit",
        ),
        ("[stop]\nhold_accel_mps2 = 3.5\n", "stop.hold_accel_mps2", "beyond the braking limit"),
        ("[stop]\ncauses = {shutdown = 'soft'}\n", "stop.causes.shutdown", "'comfortable'"),
        ("[stop]\ncauses = {shut_down = 'emergency'}\n", "stop.causes", "'shutdown'"),
        ("[watchdog]\nstop_decel_mps2 = 2\n", "watchdog.stop_decel_mps2", "moved to"),
        ("[emergency]\nheartbeat_timeout_ms = 0\n", "emergency.heartbeat_timeout_ms", ">= 1"),
        ("[watchdog]\ncommand_timeout_ms = 10\n", "watchdog.command_timeout_ms", "shorter than"),
        ("[node]\ncycle_time_ms = 1\n", "node.cycle_time_ms", ">= 5"),
        ("[node]\ncontrol_command = 'torque'\n", "node.control_command", "'high_level'"),
        ("[link]\nudp_port = 70000\n", "link.udp_port", "<= 65535"),
    ],
)
def test_node_sections_are_checked(doc: str, key: str, message: str) -> None:
    with pytest.raises(ConfigError) as info:
        parse_config(doc, "car.toml")
    assert info.value.key == key
    assert message in str(info.value)


@pytest.mark.parametrize(
    ("text", "key", "message"),
    [
        ("lat_acc_mps2 = [[5, 3.0], [1, 2.5]]", "envelope.lat_acc_mps2", "speeds must increase"),
        ("lat_acc_mps2 = 1e300", "envelope.lat_acc_mps2", "at most 20"),
        ("lat_acc_mps2 = nan", "envelope.lat_acc_mps2", "values must be finite"),
        ("lat_acc_mps2 = []", "envelope.lat_acc_mps2", "1 to 16"),
        ("steer_rate_rps = [[0, 1.0], [-1, 1.0]]", "envelope.steer_rate_rps", "speeds must"),
        ("transition_ms = -1", "envelope.transition_ms", "from 0 to 600000"),
        ("raw_steer_rate_per_s = inf", "envelope.raw_steer_rate_per_s", "must be finite"),
        ("lat_acc = 1", "envelope.lat_acc", "unknown key"),
        ("wheelbase_m = 2.7", "envelope.wheelbase_m", "unknown key"),
        ("lat_acc_mps2 = [[1, 2, 3]]", "envelope.lat_acc_mps2", "length 2"),
    ],
)
def test_an_envelope_mistake_names_the_key(text: str, key: str, message: str) -> None:
    with pytest.raises(ConfigError, match=re.escape(key)) as info:
        parse_config(f"[envelope]\n{text}\n", "car.toml")
    assert message in str(info.value)
    assert str(info.value).startswith("car.toml: ")


def test_an_envelope_table_or_number_is_taken() -> None:
    config = parse_config("[envelope]\nlat_acc_mps2 = [[0, 3.0], [30, 2.5]]\nsteer_rad = 0.5\n")
    assert config.envelope.lat_acc_mps2.at(15.0) == pytest.approx(2.75)
    assert config.envelope.steer_rad.at(40.0) == 0.5
    assert config.envelope_keys == {"lat_acc_mps2", "steer_rad"}
