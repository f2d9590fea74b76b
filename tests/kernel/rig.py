"""The kernel tier's rig: CAN interfaces of the Linux kernel, vigateway processes, can-utils peers.

Every test makes its own interfaces (``vcan``, a ``vxcan`` pair, two ``vcan`` joined by
``can-gw``) and deletes them after; the gateway (``vigateway run``) and the simulated vehicle
(``vigateway sim``) run as separate processes with ``configs/vcan0.toml`` and the test's
interface as ``--channel``, exactly as a user starts them; the test drives the gateway over its
UDP link, as a stack would. Nothing here needs more than the kernel's CAN modules, iproute2,
can-utils and the right to create interfaces (root, or ``CAP_NET_ADMIN``).

Under software emulation (the VM of ``make test-kernel``) everything runs about 17 times
slower: ``VIGATEWAY_KERNEL_SLOW`` (the VM runner sets it) stretches every wait of the tier, and
the gateway's deadlines with them (:func:`tier_config`).
"""

from __future__ import annotations

import asyncio
import contextlib
import itertools
import json
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
from collections.abc import AsyncIterator, Callable
from pathlib import Path
from typing import Any

import can

from vigateway.link.client import GatewayClient
from vigateway.messages import (
    NS_PER_MS,
    AckermannControlCommand,
    AckermannLateralCommand,
    Gear,
    LongitudinalCommand,
    VehicleStateCommand,
)
from vigateway.sim.ecu import ENABLE_TIMEOUT_NS

ROOT = Path(__file__).resolve().parents[2]


def readme_steps() -> list[str]:
    """The README's "Install on a vehicle PC" block, one command per line."""
    text = (ROOT / "README.md").read_text()
    section = text.split("## Install on a vehicle PC", 1)[1]
    block = section.split("```sh\n", 1)[1].split("```", 1)[0]
    steps = []
    for line in block.splitlines():
        command = line.split("  #", 1)[0].strip()
        if not command or (command.startswith("journalctl") and " -f" in command):
            continue  # following the journal never ends
        steps.append(command)
    return steps


VCAN0 = ROOT / "configs" / "vcan0.toml"
DBC = ROOT / "dbc" / "vigateway_dbw.dbc"
SLOW = float(os.environ.get("VIGATEWAY_KERNEL_SLOW", "1"))
"""How much slower than a real machine this one runs (20 under emulation)."""

_TOOLS = ("ip", "tc", "candump", "cansend", "cangen", "canplayer", "cangw")
_names = itertools.count()


def tier_config(workdir: Path) -> Path:
    """``configs/vcan0.toml`` as it is; under emulation, with its deadlines stretched.

    Under software emulation the gateway, the vehicle and the stack are each about 17 times
    slower, and a 20 ms report more than 60 ms late (three cycles: stale, a critical stop) or
    a command gap over 200 ms happens every minute or so with no fault at all
    (``bench/soak_vcan.py``). The tier tests the kernel's paths, not the VM's timing: there,
    every report's deadline and the command timeout are ``SLOW`` times longer, and so is the
    engage's debounce: the "disabled" reports the gateway may still read after its enable went
    out (three at 20 ms on a real machine; under emulation its reading lags further behind the
    vehicle's reports, and an engage was refused now and then with no fault at all). So are
    the plausibility monitor's durations: a starved vehicle process moves off late.
    """
    if SLOW == 1:
        return VCAN0
    reference = ROOT / "vigateway" / "platforms" / "mappings" / "reference.toml"
    head, *reports = reference.read_text().split("[[rx]]\n")
    head, debounced = re.subn(
        r"^dbw_debounce = (\d+)$",
        lambda m: f"dbw_debounce = {round(int(m[1]) * SLOW)}",
        head,
        flags=re.MULTILINE,
    )
    assert debounced == 1, "the reference mapping's dbw_debounce line has moved"
    stretched = [
        re.sub(
            r"^cycle_ms = (\d+)$",
            lambda m: f"{m[0]}\nstale_after_ms = {3 * int(m[1]) * SLOW:g}",
            block,
            count=1,
            flags=re.MULTILINE,
        )
        for block in reports
    ]
    mapping = workdir / "reference-stretched.toml"
    mapping.write_text("[[rx]]\n".join([head, *stretched]))
    config = workdir / "vcan0-stretched.toml"
    text = VCAN0.read_text().replace(
        'name = "reference"\n', f'name = "reference"\nmapping = "{mapping.as_posix()}"\n', 1
    )
    plausibility = (
        f"[plausibility]\naccel_ms = {1000 * SLOW:g}\nstart_ms = {2000 * SLOW:g}\n"
        f"steer_ms = {1000 * SLOW:g}\n"
    )
    config.write_text(f"{text}\n[watchdog]\ncommand_timeout_ms = {200 * SLOW:g}\n{plausibility}")
    return config


def seconds(s: float) -> float:
    """A wait of ``s`` seconds on a real machine, stretched for this one."""
    return s * SLOW


def sh(*args: str) -> None:
    """Run a command of the system (iproute2, tc, can-utils); fail the test if it fails."""
    done = subprocess.run(args, capture_output=True, text=True, check=False)
    assert done.returncode == 0, f"{' '.join(args)}: {done.stderr.strip()}"


def unavailable() -> str | None:
    """Why the kernel tier cannot run here, or None."""
    if not sys.platform.startswith("linux") or not hasattr(socket, "AF_CAN"):
        return "not Linux with AF_CAN"
    missing = [tool for tool in _TOOLS if shutil.which(tool) is None]
    if missing:
        return f"missing {', '.join(missing)} (iproute2, can-utils)"
    for module in ("vcan", "vxcan", "can-gw", "sch_tbf"):
        subprocess.run(["modprobe", module], capture_output=True, check=False)  # noqa: S607
    name = interface_name()
    made = subprocess.run(
        ["ip", "link", "add", name, "type", "vcan"],  # noqa: S607
        capture_output=True,
        text=True,
        check=False,
    )
    if made.returncode != 0:
        return f"cannot create a vcan interface: {made.stderr.strip()} (root and vcan needed)"
    sh("ip", "link", "del", name)
    return None


def interface_name() -> str:
    """A name no other test of this run uses (at most 15 characters, the kernel's limit)."""
    return f"vgk{os.getpid() % 10_000}n{next(_names)}"


@contextlib.contextmanager
def vcan() -> Any:
    """A fresh ``vcan`` interface, up."""
    name = interface_name()
    sh("ip", "link", "add", name, "type", "vcan")
    sh("ip", "link", "set", name, "up")
    try:
        yield name
    finally:
        subprocess.run(["ip", "link", "del", name], capture_output=True, check=False)  # noqa: S607


@contextlib.contextmanager
def vxcan() -> Any:
    """A ``vxcan`` pair, both ends up: what one end sends, the other receives (a cable)."""
    near, far = interface_name(), interface_name()
    sh("ip", "link", "add", near, "type", "vxcan", "peer", "name", far)
    sh("ip", "link", "set", near, "up")
    sh("ip", "link", "set", far, "up")
    try:
        yield near, far
    finally:
        subprocess.run(["ip", "link", "del", near], capture_output=True, check=False)  # noqa: S607


def join(a: str, b: str) -> None:
    """Route every frame between two interfaces both ways with the kernel's CAN gateway."""
    sh("cangw", "-A", "-s", a, "-d", b, "-e")
    sh("cangw", "-A", "-s", b, "-d", a, "-e")


class Process:
    """A process of the tier; a vigateway one's JSON log lines (stdout) are collected."""

    def __init__(self, name: str, proc: asyncio.subprocess.Process, out: Path) -> None:
        self.name = name
        self.proc = proc
        self.out = out
        self.events: list[dict[str, Any]] = []
        self._lines: list[str] = []
        self._reader = asyncio.create_task(self._read(), name=f"{name}-stdout")

    @classmethod
    async def start(cls, name: str, *args: str, workdir: Path) -> Process:
        """Start ``args`` (``vigateway ...`` runs this Python's vigateway)."""
        argv = [sys.executable, "-m", "vigateway", *args[1:]] if args[0] == "vigateway" else args
        env = {**os.environ, "PYTHONUNBUFFERED": "1"}
        err = (workdir / f"{name}.err").open("wb")
        proc = await asyncio.create_subprocess_exec(
            *argv, stdout=asyncio.subprocess.PIPE, stderr=err, env=env
        )
        err.close()
        return cls(name, proc, workdir / f"{name}.err")

    async def _read(self) -> None:
        assert self.proc.stdout is not None
        with (self.out.with_suffix(".out")).open("w") as copy:  # kept for a post-mortem
            async for raw in self.proc.stdout:
                line = raw.decode(errors="replace").rstrip("\n")
                print(line, file=copy, flush=True)
                self._take(line)

    def _take(self, line: str) -> None:
        self._lines.append(line)
        if line.startswith("{"):
            with contextlib.suppress(ValueError):
                self.events.append(json.loads(line))

    @property
    def lines(self) -> list[str]:
        """What it printed on stdout, line by line."""
        return list(self._lines)

    def tail(self, n: int = 15) -> str:
        """The last lines it printed, stdout and stderr, for a failing assertion."""
        err = self.out.read_text(errors="replace").splitlines() if self.out.exists() else []
        return "\n".join([f"--- {self.name}", *self._lines[-n:], *err[-n:]])

    async def event(
        self,
        name: str,
        predicate: Callable[[dict[str, Any]], bool] = lambda _e: True,
        **wait: float,
    ) -> dict[str, Any]:
        """The first log event ``name`` that satisfies ``predicate`` (waits for it)."""
        timeout = wait.get("timeout", seconds(5))
        loop = asyncio.get_running_loop()
        end = loop.time() + timeout
        while True:
            for e in self.events:
                if e.get("event") == name and predicate(e):
                    return e
            if self.proc.returncode is not None and self._reader.done():
                raise AssertionError(f"{self.name} ended before {name}\n{self.tail()}")
            if loop.time() > end:
                raise AssertionError(f"no {name} from {self.name} in {timeout} s\n{self.tail()}")
            await asyncio.sleep(0.05)

    async def printed(self, text: str, timeout: float) -> None:
        """Wait until it printed ``text`` on stderr."""
        loop = asyncio.get_running_loop()
        end = loop.time() + timeout
        while text not in self.out.read_text(errors="replace"):
            if self.proc.returncode is not None:
                raise AssertionError(f"{self.name} ended before it printed {text!r}\n{self.tail()}")
            if loop.time() > end:
                raise AssertionError(f"{self.name} did not print {text!r} in {timeout} s")
            await asyncio.sleep(0.05)

    async def stop(self, sig: int = signal.SIGTERM, timeout: float | None = None) -> int:
        """Signal it and wait for its exit status (killed if it takes longer than ``timeout``)."""
        if self.proc.returncode is None:
            self.proc.send_signal(sig)
        try:
            code = await asyncio.wait_for(self.proc.wait(), timeout or seconds(10))
        except TimeoutError:
            self.proc.kill()
            await self.proc.wait()
            raise AssertionError(
                f"{self.name} did not end on signal {sig}\n{self.tail()}"
            ) from None
        with contextlib.suppress(Exception):
            await asyncio.wait_for(self._reader, seconds(2))
        return code


class Processes(list[Process]):
    """The test's processes, and the clients of their links."""

    def __init__(self) -> None:
        super().__init__()
        self.clients: list[GatewayClient] = []


@contextlib.asynccontextmanager
async def processes() -> AsyncIterator[Processes]:
    """The test's processes: whatever is still running at the end is killed."""
    procs = Processes()
    try:
        yield procs
    except BaseException:
        for p in procs:  # what each said, in the failing test's captured output
            print(p.tail(40))
        raise
    finally:
        for client in procs.clients:
            client.close()
        for p in procs:
            if p.proc.returncode is None:
                p.proc.kill()
                await p.proc.wait()


async def gateway(
    procs: Processes,
    channel: str,
    workdir: Path,
    *extra: str,
    config: Path | None = None,
    wait_ready: bool = True,
) -> tuple[Process, GatewayClient]:
    """``vigateway run`` on ``channel`` and a subscribed client of its link, once it is ready
    (it heard the vehicle: ``wait_ready``)."""
    gw = await Process.start(
        "gateway",
        "vigateway",
        "run",
        "--config",
        str(config or tier_config(workdir)),
        "--channel",
        channel,
        "--port",
        "0",
        *extra,
        workdir=workdir,
    )
    procs.append(gw)
    listening = await gw.event("link_listening", timeout=seconds(15))
    port = int(str(listening["udp"]).rsplit(":", 1)[1])
    client = await GatewayClient.connect("127.0.0.1", port)
    procs.clients.append(client)
    await client.subscribe()
    if wait_ready:  # a stack engages once the gateway hears its vehicle
        await gw.event("ready", timeout=seconds(15))
    return gw, client


async def vehicle(
    procs: list[Process], channel: str, workdir: Path, *extra: str, config: Path | None = None
) -> Process:
    """``vigateway sim`` on ``channel``, started (its first report sent).

    Under emulation the vehicle's own command timeout (it drops out of by-wire when the enable
    requests stop) is ``SLOW`` times longer too, as the gateway's deadlines are.
    """
    stretched = ("--enable-timeout", f"{ENABLE_TIMEOUT_NS / NS_PER_MS * SLOW:g}")
    sim = await Process.start(
        "vehicle",
        "vigateway",
        "sim",
        "--config",
        str(config or tier_config(workdir)),
        "--channel",
        channel,
        *(stretched if SLOW != 1 else ()),
        *extra,
        workdir=workdir,
    )
    procs.append(sim)
    await sim.printed("simulated ", timeout=seconds(15))
    return sim


async def peer(name: str, *args: str, workdir: Path, procs: list[Process]) -> Process:
    """A can-utils peer (candump, cangen, canplayer) in its own process."""
    p = await Process.start(name, *args, workdir=workdir)
    procs.append(p)
    return p


def drive(speed: float = 5.0, accel: float = 1.0) -> AckermannControlCommand:
    """The stack's command (stamped by the client when it is sent)."""
    return AckermannControlCommand(
        stamp_ns=0,
        lateral=AckermannLateralCommand(steering_tire_angle=0.02),
        longitudinal=LongitudinalCommand(speed=speed, acceleration=accel),
    )


@contextlib.asynccontextmanager
async def streaming(client: GatewayClient, rate_hz: float = 20) -> AsyncIterator[list[float]]:
    """The stack sending commands at ``rate_hz`` in the background; yields a list that holds
    the longest gap between two commands so far [s] (a starved test process shows there)."""
    gap = [0.0]

    async def stream() -> None:
        loop = asyncio.get_running_loop()
        last = loop.time()
        while True:
            client.send(drive())
            now = loop.time()
            gap[0] = max(gap[0], now - last)
            last = now
            await asyncio.sleep(1 / rate_hz)

    task = asyncio.create_task(stream(), name="stack")
    try:
        yield gap
    finally:
        task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await task


def engage(client: GatewayClient) -> None:
    """Engage and ask for Drive."""
    client.engage()
    client.send(VehicleStateCommand(gear=Gear.DRIVE))


async def status(
    client: GatewayClient, predicate: Callable[[dict[str, Any]], bool], timeout: float
) -> dict[str, Any]:
    """The gateway's next status that satisfies ``predicate``."""
    return await client.wait_for("status", predicate, timeout=timeout)


async def moving(client: GatewayClient, above_mps: float = 1.0) -> dict[str, Any]:
    """Engage and wait until the car goes faster than ``above_mps`` (call inside a
    :func:`streaming`). The engage is asked again every second until then, as a stack that
    wants to drive does: under emulation the simulated vehicle's own command timeout can drop
    it out of by-wire before it ever moved, and the gateway then waits for a new engage."""
    loop = asyncio.get_running_loop()
    end = loop.time() + seconds(15)
    while True:
        engage(client)
        try:
            return await client.wait_for(
                "vehicle_odometry", lambda o: o["velocity_mps"] > above_mps, timeout=1.0
            )
        except TimeoutError:
            if loop.time() > end:
                raise


def read_log(path: Path) -> list[can.Message]:
    """The frames of a candump -L log."""
    with can.LogReader(path) as reader:
        return list(reader)
