"""Run the systemd tests in a VM whose PID 1 is systemd: ``make test-systemd``.

    python -m tests.kernel.systemd_vm

They install the service as the README says, so they run only in a VM (copy-on-write: nothing
reaches this machine). virtme-ng's ``--systemd`` boots Debian's kernel over this machine's own
filesystem with its systemd as PID 1. Two things make that work here: ``container=`` on the
kernel's command line (PID 1's environment: "not a container"), because this filesystem has a
``/.dockerenv`` and systemd, believing itself in Docker, would ignore the kernel's command line
and run no udev; and ``systemd.unit=rescue.target`` with ``SYSTEMD_SULOGIN_FORCE=1``, a root
shell on the console without booting the host's own services. This runner answers the shell's
prompt with ``tests/kernel/systemd-inside.sh`` (the overlays, then pytest) and takes the exit
status from what it prints. The service needs a virtual environment of its own, as on a vehicle
PC (the clone's may live under ``/root``, which the unit's ``ProtectHome=`` hides): it is built
here, where there is a network, with the README's ``python3 -m venv`` and ``pip install``.
"""

from __future__ import annotations

import contextlib
import os
import re
import shlex
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

from .rig import ROOT, readme_steps
from .vm import EMULATION_SLOW, kernel_image

VENV = ROOT / "build" / "systemd-venv"
EXIT = re.compile(rb"vigateway-systemd-tier-exit (\d+)")
BOOT_TIMEOUT_S = 1800
"""Boot to the rescue shell under emulation: 1 min 45 s in earlier runs, 13 min in one run here
(the machine's emulation speed varies a lot); CI's 90 minutes hold the tier at its limits."""
TIER_TIMEOUT_S = 2400


def build_venv() -> None:
    """The README's steps that make the virtual environment (the lock, then the package), run
    here with ``VENV`` for ``/opt/vigateway`` and this clone for its ``src``."""
    python = shutil.which("python3", path="/usr/bin:/bin") or "python3"
    for step in readme_steps():
        if "/opt/vigateway" not in step or not step.startswith(("python3 ", "/opt/vigateway/")):
            continue
        if step.startswith("python3 ") and (VENV / "bin" / "python").exists():
            continue
        here = step.replace("/opt/vigateway/src", str(ROOT)).replace("/opt/vigateway", str(VENV))
        here = re.sub(r"^python3 ", f"{shlex.quote(python)} ", here)
        subprocess.run(here + " --quiet" * ("pip install" in here), shell=True, check=True)  # noqa: S602 (the README's own commands)


def converse(proc: subprocess.Popen[bytes], inside: str) -> int | None:
    """Echo the console; answer the rescue prompt, then the shell's, with ``inside``; the exit
    status it prints (None: no shell, or no end, in time)."""
    stdin, stdout = proc.stdin, proc.stdout
    assert stdin is not None
    assert stdout is not None
    start = time.monotonic()
    seen, state = b"", "boot"
    os.set_blocking(stdout.fileno(), False)
    while proc.poll() is None:
        try:
            chunk = os.read(stdout.fileno(), 65536)
        except BlockingIOError:
            time.sleep(0.1)
            chunk = b""
        sys.stdout.buffer.write(chunk)
        sys.stdout.buffer.flush()
        seen = (seen + chunk)[-65536:]
        answer = None
        if state == "boot" and b"Press Enter" in seen:
            answer, state = b"\n", "login"
        elif state == "login" and seen.endswith(b"# "):
            answer, state = f"{inside}; poweroff -f\n".encode(), "tier"
        elif state == "tier" and (found := EXIT.search(seen)):
            return int(found[1])
        if answer is not None:
            stdin.write(answer)
            stdin.flush()
            seen = b""
        limit = BOOT_TIMEOUT_S if state != "tier" else BOOT_TIMEOUT_S + TIER_TIMEOUT_S
        if time.monotonic() - start > limit:
            print(f"error: {state} did not end within {limit} s", file=sys.stderr)
            return None
    return None


def main() -> int:
    """Boot, run the tests in the rescue shell, power off; the tests' exit status."""
    bin_dir = Path(sys.executable).parent
    path = f"{bin_dir}{os.pathsep}{os.environ.get('PATH', '')}"
    vng, kernel = shutil.which("vng", path=path), kernel_image()
    if vng is None or kernel is None or shutil.which("qemu-system-x86_64") is None:
        print("error: needs qemu, a kernel, virtme-ng: tests/kernel/install-vm.sh", file=sys.stderr)
        return 2
    build_venv()
    vm = [vng, "--run", str(kernel), "--disable-kvm", "--systemd", "--memory", "3G", "--cpus", "2"]
    for arg in (
        "container=",
        "systemd.unit=rescue.target",
        "systemd.setenv=SYSTEMD_SULOGIN_FORCE=1",
        "systemd.show_status=0",
    ):
        vm += ["--append", arg]
    script = ROOT / "tests" / "kernel" / "systemd-inside.sh"
    inside = shlex.join(["sh", str(script), str(ROOT), str(VENV), str(EMULATION_SLOW)])
    print(f"in a VM with systemd as PID 1 ({kernel.name}, emulated)", file=sys.stderr)
    start = time.monotonic()
    env = {**os.environ, "PATH": path}
    pipe, out = subprocess.PIPE, subprocess.STDOUT
    # A session of its own: on a timeout the whole group goes, qemu with vng (killing vng alone
    # left qemu running, and using the cores, after the tier had given up).
    with subprocess.Popen(
        vm, env=env, stdin=pipe, stdout=pipe, stderr=out, start_new_session=True
    ) as proc:
        try:
            code = converse(proc, inside)
        finally:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(proc.pid, signal.SIGKILL)
    print(f"systemd tier: exit status {code} in {time.monotonic() - start:.0f} s", file=sys.stderr)
    return 1 if code is None else code


if __name__ == "__main__":
    sys.exit(main())
