# Two commands for a fresh machine: `make demo` and `make test`. Both create .venv first.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test test-slow test-kernel test-systemd bench mutation man clean

$(STAMP): pyproject.toml
	@$(PYTHON) -m venv $(VENV) || { echo "error: '$(PYTHON) -m venv' failed; on Debian install python3-venv" >&2; exit 1; }
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev,plot]'
	@touch $@

demo: $(STAMP)
	$(BIN)/vigateway demo

test: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/mypy --strict vigateway
	$(BIN)/coverage erase
	$(BIN)/pytest -n 2 --dist worksteal --cov --cov-report= -m "not slow and not kernel"
	$(BIN)/coverage report --include='vigateway/safety/*' --fail-under=100
	$(BIN)/coverage report --fail-under=90

# The real-time tier (the soak): CI runs it after `make test`.
test-slow: $(STAMP)
	$(BIN)/pytest -m slow

# The kernel tier (tests/kernel): the gateway on the real Linux CAN stack with can-utils as
# peers; in a VM (virtme-ng, qemu) where this machine's kernel cannot make vcan interfaces.
# The VM's system packages: tests/kernel/install-vm.sh (CI runs it first).
test-kernel: $(STAMP)
	$(BIN)/python -m pip install --quiet -e '.[kernel]'
	$(BIN)/python -m tests.kernel.vm

# The service under a real systemd (tests/kernel/test_systemd.py): the README's install steps
# in a VM whose PID 1 is systemd, copy-on-write; the same system packages as test-kernel.
test-systemd: $(STAMP)
	$(BIN)/python -m pip install --quiet -e '.[kernel]'
	$(BIN)/python -m tests.kernel.systemd_vm

bench: $(STAMP)
	$(BIN)/python bench/bench_safety.py

mutation: $(STAMP)
	$(BIN)/python -m pip install --quiet -e '.[mutation]'
	$(BIN)/python bench/mutation.py

# The manual page, from the parser (argparse-manpage): man -l man/vigateway.1
man: $(STAMP)
	@mkdir -p man
	$(BIN)/argparse-manpage --module vigateway.cli --function build_parser --prog vigateway \
	    --project-name vigateway --version "$$($(BIN)/vigateway --version | cut -d' ' -f2)" \
	    --description "safe vehicle interface between a driving stack and a drive-by-wire car" \
	    --output man/vigateway.1

clean:
	rm -rf $(VENV) man .coverage .pytest_cache .mypy_cache .ruff_cache .hypothesis mutants
