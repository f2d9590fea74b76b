#!/bin/sh
# In the VM that tests/kernel/systemd_vm.py boots with systemd as PID 1, from its rescue shell:
# copy-on-write overlays (their changes in the VM's memory, nothing reaches the host) over what
# the README's install steps and the tests write (the clone too: it may live under /tmp), then
# the systemd tests. Arguments: the clone, the virtual environment built outside, the slowdown
# factor.
set -u
root=$1 venv=$2 slow=$3
mkdir -p /run/vigateway-cow && mount -t tmpfs -o size=1200M,mode=0755 tmpfs /run/vigateway-cow || exit 1
for dir in /etc /usr /opt /var /root /tmp "$root"; do
    d=/run/vigateway-cow/$(echo "$dir" | tr / _)
    mkdir -p "$d/upper" "$d/work" &&
        mount -t overlay overlay -o "lowerdir=$dir,upperdir=$d/upper,workdir=$d/work" "$dir" ||
        exit 1
done
systemctl daemon-reload || exit 1
cd "$root" || exit 1
VIGATEWAY_SYSTEMD_TIER=1 VIGATEWAY_SYSTEMD_VENV=$venv VIGATEWAY_KERNEL_SLOW=$slow \
    PYTHONDONTWRITEBYTECODE=1 .venv/bin/python -m pytest -m kernel -p no:cacheprovider -v -rP \
    tests/kernel/test_systemd.py
echo "vigateway-systemd-tier-exit $?"
