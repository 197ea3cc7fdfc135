# psrl-jax: `make test` and `make train` set up .venv on first use.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed-$(shell cksum < pyproject.toml | cut -d' ' -f1)

.PHONY: setup test train show bench check-wheel clean

setup: $(STAMP)

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install -q -e ".[dev]"
	rm -f $(VENV)/.installed-* && touch $@

# one worker per core (pytest-xdist); each test file stays in one worker, so its fixtures build once
test: setup
	$(BIN)/python -m pytest -n auto --dist loadfile

# CartPole from 36x36 pixels, PSRL-0, 8 seeds in one program: 4 to 12 minutes on 2 CPU cores, by the machine.
train: setup
	$(BIN)/python -m psrl_jax.train --env cartpole --config configs/cartpole-small.yaml --k 0 --seeds 8 --out runs/make-train

# the wheel in a fresh venv outside the checkout: psrl-train --dry-run and a tiny run use the committed config
check-wheel: setup
	.ci/check-wheel

show: setup
	$(BIN)/python -m psrl_jax.envs.show --env all --out docs/envs.png

bench: setup
	$(BIN)/python -m psrl_jax.envs.bench

clean:
	rm -rf $(VENV) .pytest_cache
