#!/usr/bin/env bash
# What the kernel tier needs to boot its VM, on Debian, as root: qemu, Debian's kernel (its
# modules have vcan, vxcan, can-gw and the tbf queueing discipline), can-utils as peers, and a
# static busybox for virtme-ng's guest; systemd and udev for the VM of `make test-systemd`
# (it boots this machine's own systemd). `make test-kernel` installs virtme-ng itself.
set -euo pipefail
packages=(qemu-system-x86 linux-image-amd64 can-utils busybox-static iproute2 kmod systemd udev)
missing=()
for p in "${packages[@]}"; do
    dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
[ ${#missing[@]} -eq 0 ] && exit 0
export DEBIAN_FRONTEND=noninteractive
apt-get update -qq
apt-get install -y -qq "${missing[@]}" >/dev/null
