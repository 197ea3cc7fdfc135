"""The paper's experiments as data: its envs, and per env the cells (one method each, one compiled
program vmapped over seeds and its grid) with their K and pretraining fractions.

Per env, six cells, each a training run folder <out>/<env>/<cell>/:
    true-state, e2e, adqn (DDQN envs) or appo (PPO envs),
    psrl          K in {0, 1, 2, 4} x beta in {0, config beta}: PSRL-K, and E2E-(K+n) (beta 0),
    repr-first, policy-first    pretrain_frac in {0.5, 0.25, 0.1}.
"""

from __future__ import annotations

from typing import NamedTuple

from psrl_jax.agents import agent_grid
from psrl_jax.config import Config, ConfigError, HParams, make_config

ENVS = ("acrobot", "cartpole", "mountaincar", "pendulum", "cartpole-continuous", "reacher")  # Figures 2, 3 order
TITLES = {"acrobot": "Acrobot", "cartpole": "CartPole", "mountaincar": "Mountain Car", "pendulum": "Pendulum",
          "cartpole-continuous": "Continuous CartPole", "reacher": "Reacher"}
CELLS = ("true-state", "e2e", "adqn", "appo", "psrl", "repr-first", "policy-first")  # folder names; tables' order
KS = (0, 1, 2, 4)
FRACS = (0.5, 0.25, 0.1)
PROBE_EPISODES = 32  # episodes per agent to fit the probe on, and as many held out to score it
PROBE_SEED = 1  # picks the probe's episodes
EXPLAIN_EPISODES = 32  # episodes per agent for psrl_jax.explain's trees: half fit them, half score them
EXPLAIN_DEPTH = 3  # the distilled tree's largest depth (depths 1 to 8 are scored as well)
EXPLAIN_SEED = 2  # picks the explanation's episodes
EXPLAIN_DAGGER = 6  # rounds of DAgger for the trees (psrl_jax.explain --dagger); 0: the agents' own episodes
SEEDS = 8  # seeds per method and grid point, unless asked otherwise
TUNE_SEEDS = 3  # seeds per point of a method's tuning sweep (psrl_jax.tune) ...
TUNE_BASE_SEED = 100  # ... from this seed: apart from the grid's, which start at 0
TUNE_LR_FACTORS = (1 / 3, 1.0, 3.0)  # a tuning sweep's learning rates: the config's times these
# config keys that may differ within an experiment: when a run is saved (runner.run_agents), and
# whether its kernels sum in a fixed order (programs.compiler_options), never what it computes
HOW_RUN = ("checkpoint_every", "deterministic")


class Cell(NamedTuple):
    name: str  # the folder under out/<env>/
    config: Config
    grid: dict  # traced hyperparameters -> values, vmapped (agents.agent_grid)
    e2e: dict = {}  # psrl cell: traced values of its beta-0 agents, E2E-(K+n), set apart (the e2e-bottleneck method's)


def cell_agents(cell: Cell, seeds: int) -> list[dict]:
    """The cell's agents: agent_grid of its grid, each also holding the keys of `cell.e2e`: those
    values where beta is 0, the config's elsewhere."""
    agents = agent_grid(cell.config, cell.grid, seeds)
    own = {k: getattr(cell.config, k) for k in cell.e2e}
    return [{**a, **(cell.e2e if a["beta"] == 0 else own)} for a in agents]


def e2e_values(env: str, overrides: dict, config: Config) -> dict:
    """The traced values that the e2e-bottleneck method's config (its `methods:` section) sets apart
    from `config`, the psrl cell's: what its E2E-(K+n) agents train with."""
    apart = make_config(env, overrides={**overrides, "method": "e2e-bottleneck"})
    differ = [k for k in Config.__dataclass_fields__ if getattr(apart, k) != getattr(config, k)]
    fixed = [k for k in differ if k not in HParams.__dataclass_fields__ and k not in ("method", "beta")]
    if fixed:
        raise ConfigError(f"{env}: the psrl cell's E2E-(K+n) agents share its program, so the e2e-bottleneck "
                          f"method's values may differ from psrl's in traced keys alone, not in {', '.join(fixed)}")
    return {k: getattr(apart, k) for k in differ if k in HParams.__dataclass_fields__ and k not in ("k", "beta")}


def cells(env: str, overrides: dict) -> list[Cell]:
    """The six cells of `env`: configs/<env>.yaml < overrides, one method each. Raises ConfigError."""
    if "method" in overrides:
        raise ConfigError("--set method=... does not apply: reproduce runs every method")
    base = make_config(env, overrides=overrides)
    if base.beta <= 0:
        raise ConfigError(f"beta must be > 0 for PSRL-K (beta 0 is E2E-(K+n)); got {base.beta}")

    def config(method):
        return make_config(env, overrides={**overrides, "method": method})

    asym = asym_method(base.algo)
    fracs = {"pretrain_frac": list(FRACS)}
    psrl = config("psrl")
    return [Cell("true-state", config("true-state"), {}), Cell("e2e", config("e2e"), {}),
            Cell("psrl", psrl, {"k": [k for k in KS if k <= base.k_max], "beta": [0.0, psrl.beta]},
                 e2e_values(env, overrides, psrl)),
            Cell(asym, config(asym), {}), Cell("repr-first", config("repr-first"), fracs),
            Cell("policy-first", config("policy-first"), fracs)]


def marked_envs() -> list[str]:
    """The envs whose configs show the last action in each frame (last_action: true), which the
    paper's observations do not: those that `psrl_jax.reproduce --unmarked` runs again without it."""
    return [env for env in ENVS if make_config(env).last_action]


def method_label(cell: str, agent: dict) -> str:
    """The paper's name of a cell's agent: PSRL-K / E2E-(K+n) in the psrl cell (by beta),
    "repr-first 50%" for the two-stage methods, else E2E, ADQN, APPO, true-state."""
    if cell == "psrl":
        k = int(float(agent["k"]))
        return f"PSRL-{k}" if float(agent["beta"]) > 0 else f"E2E-({k}+n)"
    if cell in ("repr-first", "policy-first"):
        return f"{cell} {100 * float(agent['pretrain_frac']):g}%"
    return {"true-state": "true-state", "e2e": "E2E", "adqn": "ADQN", "appo": "APPO"}[cell]


def asym_method(algo: str) -> str:
    """The asymmetric baseline's method (and cell) for `algo`."""
    return "adqn" if algo == "ddqn" else "appo"


def asym_label(algo: str) -> str:
    """The paper's name of the asymmetric baseline of `algo`."""
    return "ADQN" if algo == "ddqn" else "APPO"
