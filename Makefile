# The two set-up commands of the README: `make demo` (the live system: Cloud, Edge and Remote as
# processes over Zenoh) and `make test`. Each creates the virtual environment .venv on first use
# and installs teleseg into it; nothing else is needed.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
export OPENBLAS_NUM_THREADS ?= 1
export TELESEG_DATA ?= $(abspath ../shared/data/2Dletters)

.PHONY: demo console test lint bench clean

$(BIN)/activate:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip

$(VENV)/.installed: pyproject.toml | $(BIN)/activate
	$(BIN)/python -m pip install --quiet -e ".[arm,live,fast]"
	touch $@

$(VENV)/.installed-test: pyproject.toml | $(BIN)/activate
	$(BIN)/python -m pip install --quiet -e ".[test,arm,live,console,fast]"
	touch $@

demo: $(VENV)/.installed
	$(BIN)/teleseg live

$(VENV)/.installed-console: pyproject.toml | $(BIN)/activate
	$(BIN)/python -m pip install --quiet -e ".[arm,live,fast,console]"
	touch $@

# the operator's console in the browser, with a local Cloud and Edge (prints the address)
console: $(VENV)/.installed-console
	$(BIN)/teleseg console --with-robot

# the tests without a live process on both cores; then the live ones (real processes, real
# Zenoh, real browser: their timings need the cores) one at a time
test: $(VENV)/.installed-test lint
	bash .ci/install-toxiproxy
	bash .ci/install-chromium
	$(BIN)/python -m pytest -q -n 2 -m "not live"
	$(BIN)/python -m pytest -q -m live

lint: $(VENV)/.installed-test
	$(BIN)/ruff check .

bench: $(VENV)/.installed-test
	$(BIN)/python bench/train_bench.py

clean:
	rm -rf $(VENV) out .pytest_cache
