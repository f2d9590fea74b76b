# Two commands for a fresh machine: `make demo` and `make test`. Both create .venv first.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test test-slow test-kernel test-systemd bench mutation mutation-gate man lock \
	outdated clean

# The venv holds exactly the lock (versions and hashes: requirements/dev.txt), then vigateway
# itself without resolving again; a newer release on the registry changes nothing here.
$(STAMP): pyproject.toml requirements/dev.txt
	@$(PYTHON) -m venv $(VENV) || { echo "error: '$(PYTHON) -m venv' failed; on Debian install python3-venv" >&2; exit 1; }
	$(BIN)/python -m pip install --quiet --require-hashes --no-deps -r requirements/dev.txt
	$(BIN)/python -m pip install --quiet --no-deps --no-build-isolation -e .
	$(BIN)/python -m pip check --quiet || { echo "error: requirements/dev.txt is incomplete: make lock" >&2; exit 1; }
	@touch $@

# The locks, from pyproject.toml's lists: dev (every extra that `make test`, the tiers and CI
# install), vehicle (the runtime dependencies) and ros2 (those and the ros2 extra). Each keeps
# the pins it has unless `make lock UPGRADE=1`; the build backend is locked too, so the
# package installs with --no-build-isolation from the lock alone.
COMPILE := $(BIN)/pip-compile --quiet --generate-hashes --allow-unsafe --strip-extras \
	--no-emit-index-url --no-emit-find-links --all-build-deps $(if $(UPGRADE),--upgrade)
lock: $(STAMP)
	$(COMPILE) --extra dev --extra plot --extra kernel --extra mutation \
	    -o requirements/dev.txt pyproject.toml
	$(COMPILE) -o requirements/vehicle.txt pyproject.toml
	$(COMPILE) --extra ros2 -o requirements/ros2.txt pyproject.toml

# What the registry has that is newer than the lock (`make lock UPGRADE=1` takes it).
outdated: $(STAMP)
	$(BIN)/python -m pip list --outdated

demo: $(STAMP)
	$(BIN)/vigateway demo

test: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/mypy --strict vigateway
	$(BIN)/coverage erase
	$(BIN)/pytest -n 2 --dist worksteal --durations=25 --cov --cov-report= -m "not slow and not kernel"
	$(BIN)/coverage report --include='vigateway/safety/*' --fail-under=100
	$(BIN)/coverage report --fail-under=90

# The real-time tier (the soak): CI runs it after `make test`.
test-slow: $(STAMP)
	$(BIN)/pytest -m slow

# The kernel tier (tests/kernel): the gateway on the real Linux CAN stack with can-utils as
# peers; in a VM (virtme-ng, qemu) where this machine's kernel cannot make vcan interfaces.
# The VM's system packages: tests/kernel/install-vm.sh (CI runs it first).
test-kernel: $(STAMP)
	$(BIN)/python -m tests.kernel.vm

# The service under a real systemd (tests/kernel/test_systemd.py): the README's install steps
# in a VM whose PID 1 is systemd, copy-on-write; the same system packages as test-kernel.
test-systemd: $(STAMP)
	$(BIN)/python -m tests.kernel.systemd_vm

bench: $(STAMP)
	$(BIN)/python bench/bench_safety.py

mutation: $(STAMP)
	$(BIN)/python bench/mutation.py

# CI's gate: fails on a surviving mutant not in tests/safety/equivalent_mutants.toml.
mutation-gate: $(STAMP)
	$(BIN)/python bench/mutation.py --gate tests/safety/equivalent_mutants.toml

# The manual page, from the parser (argparse-manpage): man -l man/vigateway.1
man: $(STAMP)
	@mkdir -p man
	$(BIN)/argparse-manpage --module vigateway.cli --function build_parser --prog vigateway \
	    --project-name vigateway --version "$$($(BIN)/vigateway --version | cut -d' ' -f2)" \
	    --description "safe vehicle interface between a driving stack and a drive-by-wire car" \
	    --output man/vigateway.1

clean:
	rm -rf $(VENV) man .coverage .pytest_cache .mypy_cache .ruff_cache .hypothesis mutants
