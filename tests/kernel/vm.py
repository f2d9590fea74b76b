"""Run the kernel tier: on this machine if its kernel has CAN, else in a VM that has.

    python -m tests.kernel.vm [PYTEST OPTIONS...]      # what `make test-kernel` runs
    python -m tests.kernel.vm --run COMMAND...         # e.g. bench/soak_vcan.py, the same way

Where this machine can create ``vcan`` interfaces (root, the ``vcan`` module: a developer's
laptop, a vehicle PC) the tier runs directly. Elsewhere (a container, CI) it boots Debian's
kernel under qemu with virtme-ng over this machine's own filesystem (the project's folder and
``/tmp`` are copy-on-write in the guest, so nothing it writes reaches the host) and runs the
tier there, as root, with every wait stretched for software emulation. Needs, on Debian:
``apt-get install qemu-system-x86 linux-image-amd64 can-utils busybox-static`` and
``pip install virtme-ng`` (the ``kernel`` extra).
"""

from __future__ import annotations

import os
import shlex
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

from .rig import ROOT, unavailable

EMULATION_SLOW = 20
"""Software emulation runs Python about 17 times slower than the host: every wait x20."""


def _pytest(args: list[str]) -> list[str]:
    return [
        sys.executable,
        "-m",
        "pytest",
        "-m",
        "kernel",
        "-p",
        "no:cacheprovider",
        "tests/kernel",
        *args,
    ]


def kernel_image() -> Path | None:
    kernels = sorted(Path("/boot").glob("vmlinuz-*"), key=lambda p: p.stat().st_mtime)
    return kernels[-1] if kernels else None


def main(args: list[str]) -> int:
    """Run the tier (or, after ``--run``, a command) here or in the VM; its exit status."""
    command = args[1:] if args[:1] == ["--run"] else None
    why = unavailable()
    if why is None:
        return subprocess.run(command or _pytest(args), cwd=ROOT, check=False).returncode
    bin_dir = Path(sys.executable).parent
    path = f"{bin_dir}{os.pathsep}{os.environ.get('PATH', '')}"
    vng = shutil.which("vng", path=path)
    kernel = kernel_image()
    if vng is None or kernel is None or shutil.which("qemu-system-x86_64") is None:
        print(
            f"error: the kernel tier cannot run here ({why}), nor in a VM: it needs "
            "qemu-system-x86, linux-image-amd64, can-utils, busybox-static "
            "(tests/kernel/install-vm.sh) and virtme-ng (pip install -e '.[kernel]')",
            file=sys.stderr,
        )
        return 2
    logs = Path(tempfile.mkdtemp(prefix="vigateway-kernel-"))
    if command is None:
        command = _pytest([*args, "--basetemp", str(logs / "tests")])
    # The VM's shell is root's: the system's tools (ip, tc) are in the sbin folders, which a
    # CI runner's PATH may lack. VIGATEWAY_KERNEL_VM: inside, a tier that cannot run fails.
    sbin = "/usr/local/sbin:/usr/sbin:/sbin"
    inside = (
        f"cd {shlex.quote(str(ROOT))} && export PATH={shlex.quote(path + os.pathsep + sbin)} "
        f"VIGATEWAY_KERNEL_SLOW={EMULATION_SLOW} VIGATEWAY_KERNEL_VM=1 "
        "PYTHONDONTWRITEBYTECODE=1 && " + shlex.join(command)
    )
    vm = [vng, "--run", str(kernel), "--user", "root", "--memory", "2G", "--cpus", "2"]
    kvm = os.environ.get("VIGATEWAY_VM_KVM") == "1"  # KVM guests did not boot everywhere
    if not kvm:
        vm.append("--disable-kvm")
    vm += ["--overlay-rwdir", str(ROOT), "--rwdir", str(logs), "--exec", inside]
    print(f"in a VM ({kernel.name}, {'KVM' if kvm else 'emulated'})", file=sys.stderr)
    # The VM's console comes through a pipe: qemu reopens a file given as its standard output
    # and truncates it, which would lose what a CI log held before the tier ran.
    with subprocess.Popen(
        vm, env={**os.environ, "PATH": path}, stdout=subprocess.PIPE, stderr=subprocess.STDOUT
    ) as proc:
        out = proc.stdout
        assert out is not None
        for chunk in iter(lambda: os.read(out.fileno(), 65536), b""):
            sys.stdout.buffer.write(chunk)
            sys.stdout.buffer.flush()
    code = proc.returncode
    print(f"exit status {code}; files and logs of the tests: {logs}/tests", file=sys.stderr)
    return code


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
