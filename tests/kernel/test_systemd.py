"""The gateway as a service of a real systemd (PID 1): the README's install steps as written.

Runs only where it may change the system: systemd is PID 1 and ``VIGATEWAY_SYSTEMD_TIER=1``
says so (``make test-systemd`` boots a VM with systemd as PID 1 and copy-on-write ``/etc``,
``/usr``, ``/opt``, ``/var``; ``tests/kernel/systemd_vm.py``). The steps are taken from the
README's "Install on a vehicle PC" block, for ``vcan0`` instead of ``can0``: the ``can0`` files
are the ``vcan0`` ones, the config is ``configs/vcan0.toml`` (under emulation with its deadlines
stretched, as the rest of the tier), and the virtual environment is one built from this clone
by ``python3 -m venv`` and ``pip install`` outside (the VM has no network). Under emulation a
drop-in stretches the unit's start timeout and watchdog as the tier stretches every wait.

The tests run in order on one installed service: it starts and is ready with its phase in the
status line, sandboxed as the unit says; its JSON lines reach the journal; a stopped process is
killed by systemd's watchdog and the restarted gateway is disengaged; ``systemctl stop`` is the
orderly stop; ``systemd-analyze security`` of the loaded unit.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import time
from collections.abc import AsyncIterator, Iterator
from pathlib import Path

import pytest
import pytest_asyncio

from vigateway.link.client import GatewayClient

from .rig import ROOT, SLOW, Process, moving, readme_steps, seconds, streaming, tier_config, vehicle

pytestmark = [pytest.mark.kernel, pytest.mark.asyncio]

UNIT = "vigateway@vcan0.service"
VENV = Path(os.environ.get("VIGATEWAY_SYSTEMD_VENV", "/nonexistent"))
"""A virtual environment with vigateway installed from this clone (``systemd_vm.py`` builds it)."""
EXPOSURE_GOAL = 2.0


def _systemd_here() -> str | None:
    """Why this test may not run here, or None."""
    if os.environ.get("VIGATEWAY_SYSTEMD_TIER") != "1":
        return "it installs a service: VIGATEWAY_SYSTEMD_TIER=1 (make test-systemd, in a VM)"
    if not Path("/run/systemd/system").is_dir():
        return "systemd is not PID 1 here"
    if not (VENV / "bin" / "vigateway").exists():
        return f"no virtual environment with vigateway at {VENV} (VIGATEWAY_SYSTEMD_VENV)"
    return None


def run(command: str) -> str:
    """A shell command from the clone (as the README's steps are); its output. Fails the test
    with the command's output if it fails."""
    done = subprocess.run(  # noqa: S602 (the README's steps are shell commands)
        command, shell=True, cwd=ROOT, capture_output=True, text=True, check=False, timeout=600
    )
    assert done.returncode == 0, f"{command}: exit {done.returncode}\n{done.stdout}{done.stderr}"
    return done.stdout


def show(prop: str) -> str:
    """A property of the unit, as ``systemctl show`` has it."""
    return run(f"systemctl show -p {prop} --value {UNIT}").strip()


def wait(what: str, condition: object, timeout: float) -> None:
    """Poll ``condition()`` (a callable) until it is true; fail saying ``what`` after
    ``timeout`` seconds, with the unit's status and journal tail."""
    assert callable(condition)
    end = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > end:
            status = subprocess.run(  # noqa: S602 (two commands, for the failure's text)
                f"systemctl status --no-pager {UNIT}; journalctl -n 30 --no-pager -u {UNIT}",
                shell=True,
                capture_output=True,
                text=True,
                check=False,
            ).stdout
            raise AssertionError(f"{what}: not within {timeout:g} s\n{status}")
        time.sleep(0.2)


def for_vcan0(step: str, config: Path) -> str:
    """One of the README's steps, for ``vcan0`` in this VM (see the module's text)."""
    if step.startswith("/opt/vigateway/bin/pip install"):
        return ":"  # ran outside with the venv (below)
    if "python3 -m venv /opt/vigateway" in step:
        # No network here: the venv's steps ran outside (systemd_vm.py); copy their result where the
        # README puts it and point its scripts at it.
        return (
            f"cp -a {VENV} /opt/vigateway && "
            "find /opt/vigateway/bin -maxdepth 1 -type f -exec "  # the scripts, not the links
            "sed -i '1s|^#!.*python.*$|#!/opt/vigateway/bin/python|' {} +"
        )
    step = step.replace("configs/raptor.toml", str(config))
    step = step.replace(
        "systemd/80-can0.network", "systemd/80-vcan0.netdev systemd/80-vcan0.network"
    )
    return re.sub(r"\bcan0\b", "vcan0", step)


@pytest.fixture(scope="module")
def staged(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[Path, Path]]:
    """The config the README's steps install (``configs/vcan0.toml``, stretched under
    emulation, its mapping already in ``/etc/vigateway``) and the folder of the test's files;
    the service is stopped at the end."""
    why = _systemd_here()
    if why is not None:
        pytest.skip(f"systemd tier: {why}")
    workdir = tmp_path_factory.mktemp("systemd")
    config = tier_config(workdir)
    if SLOW != 1:
        dropin = Path("/etc/systemd/system/vigateway@.service.d")
        dropin.mkdir(parents=True, exist_ok=True)
        (dropin / "emulation.conf").write_text(
            "[Service]\n"
            f"TimeoutStartSec={30 * SLOW:g}s\n"
            f"TimeoutStopSec={30 * SLOW:g}s\n"
            f"WatchdogSec={2 * SLOW:g}s\n"
        )
        # The stretched config names its mapping by its path; the service sees no /tmp of ours.
        mapping = workdir / "reference-stretched.toml"
        run(f"install -d -m 755 /etc/vigateway && install -m 644 {mapping} /etc/vigateway/")
        text = config.read_text().replace(str(mapping), "/etc/vigateway/" + mapping.name)
        config.write_text(text)
    yield config, workdir
    subprocess.run(["systemctl", "stop", UNIT], check=False, timeout=600)  # noqa: S607


@pytest_asyncio.fixture(loop_scope="module", scope="module")
async def service(staged: tuple[Path, Path]) -> AsyncIterator[list[Process]]:
    """The README's steps, run: the service started by its ``enable --now``, beside the
    simulated vehicle (started once systemd-networkd made ``vcan0``: ready means the gateway
    heard it)."""
    config, workdir = staged
    procs: list[Process] = []
    try:
        for step in readme_steps():
            command = for_vcan0(step, config)
            if "enable --now" in command:
                wait("vcan0 made by systemd-networkd", Path("/sys/class/net/vcan0").exists, 60)
                await vehicle(procs, "vcan0", workdir, config=config)
            run(command)
        yield procs
    finally:
        for p in procs:
            if p.proc.returncode is None:
                p.proc.kill()
                await p.proc.wait()


def _main_pid() -> int:
    return int(show("MainPID"))


def _proc_status(pid: int) -> dict[str, str]:
    lines = Path(f"/proc/{pid}/status").read_text().splitlines()
    return dict(line.split(":\t", 1) for line in lines if ":\t" in line)


@pytest.mark.asyncio(loop_scope="module")
async def test_the_readme_steps_start_a_ready_sandboxed_gateway(
    service: list[Process],
) -> None:
    wait("active (READY=1)", lambda: show("ActiveState") == "active", seconds(30))
    assert show("Type") == "notify"
    # The phase and the engagement in words ("waiting, disengaged": the vehicle is heard, no
    # stack has engaged).
    assert re.fullmatch(r"waiting, disengaged", show("StatusText")), show("StatusText")
    status = _proc_status(_main_pid())
    uid = status["Uid"].split()[0]
    assert run(f"getent passwd {uid}").startswith("vigateway:")  # the user from sysusers
    assert int(status["CapEff"], 16) == 0  # no capabilities
    assert status["NoNewPrivs"].strip() == "1"
    assert status["Seccomp"].strip() == "2"  # the system-call filter
    policy = os.sched_getscheduler(_main_pid())  # real-time, as the unit asks; children not
    assert policy & ~os.SCHED_RESET_ON_FORK == os.SCHED_FIFO
    assert policy & os.SCHED_RESET_ON_FORK
    assert os.sched_getparam(_main_pid()).sched_priority == 10
    assert Path("/run/vigateway/vcan0").is_dir()  # the runtime directory
    # ProtectSystem=strict: the gateway's view of / is read-only.
    mounts = Path(f"/proc/{_main_pid()}/mountinfo").read_text().splitlines()
    root = next(m for m in mounts if m.split()[4] == "/")
    assert "ro" in root.split()[5].split(",")


@pytest.mark.asyncio(loop_scope="module")
async def test_its_json_lines_reach_the_journal(service: list[Process]) -> None:
    lines = run(f"journalctl -u {UNIT} -o cat --no-pager").splitlines()
    events = [json.loads(line) for line in lines if line.startswith("{")]
    names = {e.get("event") for e in events}
    assert {"link_listening", "ready"} <= names, names


@pytest.mark.asyncio(loop_scope="module")
async def test_a_stopped_gateway_is_killed_by_the_watchdog_and_restarts_disengaged(
    service: list[Process],
) -> None:
    wait("active", lambda: show("ActiveState") == "active", seconds(30))
    client = await GatewayClient.connect("127.0.0.1", 47800)
    try:
        await client.subscribe()
        async with streaming(client):
            await moving(client, above_mps=1.0)
        first, restarts = _main_pid(), int(show("NRestarts"))
        os.kill(first, signal.SIGSTOP)  # a stuck gateway: no more WATCHDOG=1
        stopped = time.monotonic()
        wait("restarted by the watchdog", lambda: int(show("NRestarts")) > restarts, seconds(30))
        wait("ready again", lambda: show("ActiveState") == "active", seconds(30))
        assert _main_pid() != first
        print(f"stopped process replaced and ready in {time.monotonic() - stopped:.1f} s")
        journal = run(f"journalctl -u {UNIT} --no-pager -o cat")
        assert "Watchdog timeout" in journal
        assert "disengaged" in show("StatusText")  # it never engages by itself
    finally:
        client.close()


@pytest.mark.asyncio(loop_scope="module")
async def test_systemctl_stop_is_the_orderly_stop(service: list[Process]) -> None:
    wait("active", lambda: show("ActiveState") == "active", seconds(30))
    since = run("date +%s").strip()
    run(f"systemctl stop {UNIT}")
    assert show("ActiveState") == "inactive"
    assert show("Result") == "success"  # exit status 0 on SIGTERM, no kill after the timeout
    lines = run(f"journalctl -u {UNIT} -o cat --no-pager --since @{since}").splitlines()
    events = [json.loads(line).get("event") for line in lines if line.startswith("{")]
    assert "stopping" in events, events  # the orderly stop, not a kill


@pytest.mark.asyncio(loop_scope="module")
async def test_the_exposure_score_of_the_loaded_unit(service: list[Process]) -> None:
    assert shutil.which("systemd-analyze")
    out = run(f"systemd-analyze security --no-pager {UNIT}")
    score = re.search(r"Overall exposure level for \S+: ([0-9.]+)", out)
    assert score is not None, out
    print(f"exposure of the loaded {UNIT}: {score[1]}")
    assert float(score[1]) <= EXPOSURE_GOAL, out
