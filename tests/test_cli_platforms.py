"""``vigateway check`` and ``vigateway sim``."""

from __future__ import annotations

import math
import uuid
from pathlib import Path

import can
import pytest

from vigateway.cli import main
from vigateway.config import load_config
from vigateway.platforms.dbc import DbcPlatform
from vigateway.platforms.factory import build_platform, no_bus

ROOT = Path(__file__).resolve().parents[1]
RAPTOR_DBC = ROOT.parent / "shared" / "realdata" / "raptor" / "New_Eagle_DBW_3.4.3.dbc"
needs_raptor_dbc = pytest.mark.skipif(
    not RAPTOR_DBC.exists(), reason=f"{RAPTOR_DBC} is absent (the shared real-data folder)"
)


def test_check_reference(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["check", "--config", str(ROOT / "configs" / "sim.toml")]) == 0
    out = capsys.readouterr().out
    assert "platform: reference (ReferencePlatform)" in out
    assert "sends    VGW_ControlCmd 0x100: every 20 ms, control, enable EnableCmd" in out
    assert "receives VEH_Odometry 0x200: every 20 ms" in out
    assert "features live: gear, hazard_lights, headlights, horn, turn_indicators, wipers" in out
    assert "envelope (value@speed m/s; wheelbase 2.8 m):" in out
    assert "  lat_acc_mps2: 5@0.1 5@0.3 5@20 4@30 (default)" in out
    assert "  steer_diff_rad: 1@0.1 1@0.3 1@20 0.8@30 (default)" in out


def test_check_names_the_envelopes_source_and_what_is_off(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    cfg = tmp_path / "car.toml"
    cfg.write_text('[node]\ncontrol_command = "raw"\n[envelope]\nlat_jerk_mps3 = 3.5\n')
    assert main(["check", "--config", str(cfg)]) == 0
    out = capsys.readouterr().out
    assert "  lat_jerk_mps3: 3.5 (config)" in out
    assert "  lat_acc_mps2: 5@0.1 5@0.3 5@20 4@30 (default)" in out
    assert "raw commands: the lateral envelope is off" in out


@needs_raptor_dbc
def test_check_raptor_with_dbc(capsys: pytest.CaptureFixture[str]) -> None:
    config = str(ROOT / "configs" / "raptor.toml")
    assert main(["check", "--config", config, "--dbc", str(RAPTOR_DBC)]) == 0
    out = capsys.readouterr().out
    assert "platform: raptor (RaptorPlatform)" in out
    assert "sends    AKit_SteeringRequest 0x2F03 ext" in out
    assert "hand_brake" not in out.split("features supported:")[1].splitlines()[0]


def test_check_raptor_without_its_dbc_is_one_line(capsys: pytest.CaptureFixture[str]) -> None:
    config = str(ROOT / "configs" / "raptor.toml")
    assert main(["check", "--config", config]) == 2
    # The key is in the config, not in the mapping that asked for a DBC.
    assert capsys.readouterr().err == (
        f"error: {config}: platform.dbc: /etc/vigateway/New_Eagle_DBW_3.4.3.dbc: DBC not found\n"
    )


def test_a_bad_dbc_given_on_the_command_line_is_named_so(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    config = str(ROOT / "configs" / "sim.toml")
    missing = tmp_path / "none.dbc"
    assert main(["check", "--config", config, "--dbc", str(missing)]) == 2
    assert capsys.readouterr().err == f"error: --dbc: {missing}: DBC not found\n"
    broken = tmp_path / "broken.dbc"
    broken.write_text('VERSION ""\nBO_ 12 X: 8 Y\nBO_ x\n')
    assert main(["check", "--config", config, "--dbc", str(broken)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"error: --dbc: {broken}: not a valid DBC: ")
    assert err.count("\n") == 1


def test_an_unknown_platform_names_the_file_and_the_key(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    config = tmp_path / "car.toml"
    config.write_text('[platform]\nname = "refrence"\n')
    assert main(["check", "--config", str(config)]) == 2
    assert capsys.readouterr().err.startswith(
        f"error: {config}: platform.name: unknown platform 'refrence' (did you mean 'reference'?)"
    )


def test_check_rejects_an_unsupported_feature(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    config = tmp_path / "car.toml"
    config.write_text(
        f'[platform]\nname = "raptor"\ndbc = "{RAPTOR_DBC.as_posix()}"\n'
        '[node]\nfeatures = ["gear", "hand_brake"]\n'
    )
    if not RAPTOR_DBC.exists():
        pytest.skip(f"{RAPTOR_DBC} is absent")
    assert main(["check", "--config", str(config)]) == 2
    err = capsys.readouterr().err
    assert "node.features: the raptor platform does not support hand_brake" in err


def test_check_bad_feature_name(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    config = tmp_path / "car.toml"
    config.write_text('[node]\nfeatures = ["gears"]\n')
    assert main(["check", "--config", str(config)]) == 2
    err = capsys.readouterr().err
    assert "node.features[0]: Invalid enum value 'gears' (allowed: 'gear'," in err


def test_sim_serves_reports_on_a_virtual_bus(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    channel = f"sim-{uuid.uuid4().hex}"
    listener = can.Bus(interface="virtual", channel=channel)
    try:
        # python-can's short options, as `run` takes them, over a SocketCAN config.
        args = ["sim", "--config", str(ROOT / "configs" / "vcan0.toml"), "-i", "virtual"]
        args += ["-c", channel]
        assert main([*args, "--duration", "0.3", "--silent", "VEH_WheelSpeeds"]) == 0
        ids = set()
        while (frame := listener.recv(timeout=0)) is not None:
            ids.add(frame.arbitration_id)
    finally:
        listener.shutdown()
    assert ids == {0x200, 0x201, 0x202}  # odometry, state report, DBW; wheel speeds silenced
    assert "simulated reference vehicle on virtual" in capsys.readouterr().err


def test_sim_rejects_an_unknown_report(capsys: pytest.CaptureFixture[str]) -> None:
    args = ["sim", "--config", str(ROOT / "configs" / "sim.toml"), "--freeze", "VEH_Odo"]
    assert main(args) == 2
    assert "--freeze: no report 'VEH_Odo'; reports: VEH_Odometry" in capsys.readouterr().err


def test_sim_on_missing_vcan_is_one_line(capsys: pytest.CaptureFixture[str]) -> None:
    if Path("/sys/class/net/vcan0").exists():
        pytest.skip("vcan0 exists here: the error path cannot be shown")
    args = ["sim", "--config", str(ROOT / "configs" / "vcan0.toml"), "--duration", "0.1"]
    assert main(args) == 2
    assert capsys.readouterr().err.startswith("error: cannot open socketcan bus 'vcan0'")


def test_a_vehicles_geometry_is_its_configs_and_check_says_which(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    config = tmp_path / "car.toml"
    config.write_text('[platform]\nname = "reference"\nwheelbase_m = 2.79\n')
    assert main(["check", "--config", str(config)]) == 0
    out = capsys.readouterr().out
    assert "wheelbase_m: 2.79 (config)" in out
    assert "steering_ratio: 1 (the mapping's default: set platform.steering_ratio)" in out
    platform = build_platform(load_config(config), no_bus)
    assert platform.wheelbase_m == 2.79


@needs_raptor_dbc
def test_the_steering_ratio_of_the_config_scales_the_wheel(tmp_path: Path) -> None:
    config = tmp_path / "kit.toml"
    config.write_text(
        f'[platform]\nname = "raptor"\ndbc = "{RAPTOR_DBC}"\nsteering_ratio = 15.667\n'
    )
    platform = build_platform(load_config(config), no_bus)
    assert isinstance(platform, DbcPlatform)
    assert platform.mapping.platform.steering_ratio == 15.667
    binding = next(
        b
        for c in platform.mapping.tx
        for b in c.bindings
        if b.signal.name == "AKit_SteeringWhlAngleReq"
    )
    assert binding.conversion.factor == pytest.approx(15.667 * 180 / math.pi)
