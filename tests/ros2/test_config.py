"""The ``[ros2]`` section: its mistakes name the key; without the extra, what to install."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from vigateway.cli import main
from vigateway.config import parse_config
from vigateway.errors import ConfigError

ROOT = Path(__file__).resolve().parents[2]


def test_the_defaults_are_autowares_on_loopback() -> None:
    ros2 = parse_config("[ros2]\nenabled = true\n").ros2
    assert (ros2.domain_id, ros2.interface, ros2.multicast, ros2.peers) == (
        0,
        "lo",
        False,
        ["127.0.0.1"],
    )
    assert ros2.generation == "universe"
    assert ros2.topics.control_cmd == "/control/command/control_cmd"
    assert ros2.topics.control_mode_request == "/control/control_mode_request"


@pytest.mark.parametrize(
    ("text", "key"),
    [
        ('interface = "any"', "ros2.interface"),
        ('interface = "0.0.0.0"', "ros2.interface"),
        ('interface = "lo\\"/><x a=\\""', "ros2.interface"),  # no markup reaches the XML
        ('peers = ["1.2.3.4\\"/>"]', "ros2.peers"),
        ("peers = []", "ros2.peers"),
        ("peers = [" + ", ".join(['"10.0.0.1"'] * 65) + "]", "ros2.peers"),  # a bounded list
        ("domain_id = 233", "ros2.domain_id"),
        ("domain_id = -1", "ros2.domain_id"),
        ('generation = "humble"', "ros2.generation"),
        ('namespace = "vehicle1"', "ros2.namespace"),
        ("max_rate_hz = 0", "ros2.max_rate_hz"),
        ("colour = 1", "ros2"),
    ],
)
def test_a_mistake_names_the_file_and_the_key(text: str, key: str) -> None:
    with pytest.raises(ConfigError) as info:
        parse_config(f"[ros2]\n{text}\n", "car.toml")
    assert str(info.value).startswith(f"car.toml: {key}"), str(info.value)


@pytest.mark.parametrize("name", ["bad name", "/a//b", "/1abc", "/a/b/", "x" * 201])
def test_topic_names_are_ros_names(name: str) -> None:
    with pytest.raises(ConfigError, match=r"ros2\.topics\.gear_cmd"):
        parse_config(f'[ros2.topics]\ngear_cmd = "{name}"\n', "car.toml")


def test_without_the_extra_the_config_says_what_to_install(tmp_path) -> None:
    """A Python where cyclonedds cannot be imported: the error names the key and the fix."""
    blocker = tmp_path / "cyclonedds"
    blocker.mkdir()
    (blocker / "__init__.py").write_text("raise ImportError('absent', name='cyclonedds')\n")
    config = tmp_path / "ros2.toml"
    config.write_text(
        '[bus]\ninterface = "virtual"\n[sim]\nenabled = true\n[ros2]\nenabled = true\n'
    )
    env = {"PYTHONPATH": str(tmp_path), "PATH": "/usr/bin:/bin"}
    out = subprocess.run(
        [sys.executable, "-m", "vigateway", "run", "--config", str(config)],
        capture_output=True,
        text=True,
        env=env,
        timeout=120,
        check=False,
    )
    assert out.returncode == 2, out.stderr
    assert f"{config}: ros2.enabled: the ROS 2 link needs the ros2 extra" in out.stderr
    assert "pip install 'vigateway[ros2]'" in out.stderr
    assert "Traceback" not in out.stderr


def test_check_tells_how_the_link_joins_and_what_would_stop_it(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["check", "--config", str(ROOT / "configs" / "ros2.toml")]) == 0
    out = capsys.readouterr().out
    assert "ros2: domain 0 on lo (peers 127.0.0.1), universe messages, namespace /" in out
    assert "stamp_clock" not in out  # the shipped config stamps on ROS time
    monotonic = tmp_path / "m.toml"
    monotonic.write_text('[ros2]\nenabled = true\ndomain_id = 7\nnamespace = "/car2"\n')
    assert main(["check", "--config", str(monotonic)]) == 0
    out = capsys.readouterr().out
    assert "ros2: domain 7 on lo (peers 127.0.0.1), universe messages, namespace /car2" in out
    assert 'set node.stamp_clock = "realtime"' in out
