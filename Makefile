# Two commands on a fresh clone: `make serve` (install what is missing, start the service on its
# embedded defaults) and `make test` (install what is missing, lint, type-check, test; CI runs it).
PYTHON ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
# re-install when the dependencies or their pins change; the stamp lives inside the venv
STAMP := $(VENV)/.installed-$(shell cat pyproject.toml constraints.txt | cksum | cut -d' ' -f1)
EXTRAS ?= dev

.PHONY: install serve test lint
install: $(STAMP)

$(STAMP): pyproject.toml constraints.txt
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	# the CPU build of torch from this machine's disk: pinned, or pip pulls a multi-GB CUDA build
	$(BIN)/python -m pip install --quiet "torch==2.13.0"
	$(BIN)/python -m pip install --quiet -c constraints.txt -e ".[$(EXTRAS)]"
	rm -f $(VENV)/.installed-*
	touch $@

serve: $(STAMP)
	$(BIN)/metafollower-service serve

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/mypy

test: lint
	$(BIN)/python -m pytest
