# The two commands a new user needs: `make demo` and `make test`. Both set everything up first.
VENV ?= .venv
BIN := $(VENV)/bin

.PHONY: setup setup-test demo demo-quick test test-all bench lock

$(VENV)/.installed: pyproject.toml scripts/setup.sh constraints.txt
	bash scripts/setup.sh

setup: $(VENV)/.installed

setup-test: $(VENV)/.installed
	bash scripts/setup.sh --with-browser

demo: setup
	$(BIN)/sfmwb demo

demo-quick: setup
	$(BIN)/sfmwb demo --quick

test: setup-test
	$(BIN)/python -m pytest -q

test-all: setup-test
	$(BIN)/python -m pytest -q -m ''

bench: setup
	$(BIN)/python benchmarks/run_all.py

# Re-resolve every dependency afresh and write constraints.txt (then run make test before committing).
lock:
	bash scripts/lock.sh
