# psrl-jax: `make test` and `make train` set up .venv on first use.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed-$(shell cksum < pyproject.toml | cut -d' ' -f1)

.PHONY: setup test train show bench clean

setup: $(STAMP)

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install -q -e ".[dev]"
	rm -f $(VENV)/.installed-* && touch $@

test: setup
	$(BIN)/python -m pytest

show: setup
	$(BIN)/python -m envs.show --env all --out docs/envs.png

bench: setup
	$(BIN)/python -m envs.bench

clean:
	rm -rf $(VENV) .pytest_cache
