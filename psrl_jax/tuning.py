"""Equal tuning of the methods of Figures 2 and 3: for every env, each of true-state, E2E, E2E-(0+n),
ADQN or APPO and PSRL-0 gets the same sweep (the learning rate times one key of its algorithm, the
same number of points and of seeds, on seeds apart from the grid's), and the point of best AUC is
chosen. The choices become the `methods:` section of the env's config, which the reproduction reads.

    tuning = tune(["cartpole"], out="results/tuning")   # <out>/<env>/<method>/: one sweep folder each
    sections(tuning, "cartpole")                        # {"e2e": {"lr": 0.0015, ...}, ...}
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Callable

from psrl_jax import grid_search, runner
from psrl_jax.agents import agent_grid, point_label
from psrl_jax.config import METHOD_SECTION, Config, ConfigError, env_config_path, load_yaml, make_config
from psrl_jax.experiment import TUNE_BASE_SEED, TUNE_LR_FACTORS, TUNE_SEEDS, asym_method
from psrl_jax.methods import METHODS
from psrl_jax.observers import Observers, ProgressBar
from psrl_jax.reproduction import check_folder
from psrl_jax.run_folder import RunFolder, write_text

TUNING_FILE, TUNING_TABLE = "tuning.json", "tuning.md"
TUNED_KEYS = ("lr", "beta", "eps_decay_steps", "ent_coef")  # every key a tuning grid may hold


def tuned_methods(algo: str) -> list[str]:
    """The methods of Figures 2 and 3 for `algo`, in their order: E2E-(0+n) is e2e-bottleneck."""
    return ["true-state", "e2e", "e2e-bottleneck", asym_method(algo), "psrl"]


def top_level(env: str, method: str, overrides: dict | None = None) -> Config:
    """`method` on `env` with the tuned keys at the top level of the env's config (its `methods:`
    section left out: a tuning grid never moves with the values chosen before), under `overrides`."""
    values = load_yaml(env_config_path(env))
    top = {k: values.get(k, getattr(Config(), k)) for k in TUNED_KEYS}
    return make_config(env, overrides={**top, **(overrides or {}), "method": method})


def tuning_grid(config: Config) -> dict[str, list]:
    """The sweep of `config`'s method: lr times TUNE_LR_FACTORS (to 3 digits), and the key of its algorithm at two
    values, the config's and another: beta for PSRL (1, or 100 where it is 1), the epsilon decay for
    DDQN (four times as long), the entropy bonus for PPO (0.01, or 0 where it is set)."""
    lr = [float(f"{config.lr * f:.3g}") for f in TUNE_LR_FACTORS]  # 3 digits: as a config file writes them
    if METHODS[config.method].supervised:
        return {"lr": lr, "beta": [config.beta, 100.0 if config.beta == 1 else 1.0]}
    if config.algo == "ddqn":
        return {"lr": lr, "eps_decay_steps": [config.eps_decay_steps, 4 * config.eps_decay_steps]}
    return {"lr": lr, "ent_coef": [config.ent_coef, 0.01 if config.ent_coef == 0 else 0.0]}


def plan(env_names: list[str], out: str | Path, seeds: int = TUNE_SEEDS, overrides: dict | None = None,
         methods: list[str] | None = None) -> list[tuple[str, str, Config, dict, list[dict], RunFolder]]:
    """(env, method, config, grid, agents, folder) of every sweep, each folder checked against them
    (ConfigError) before anything compiles."""
    if seeds < 1:
        raise ConfigError(f"--seeds must be >= 1; got {seeds}")
    if "method" in (overrides or {}):
        raise ConfigError("--set method=... does not apply: tune runs every method")
    sweeps = []
    for env in env_names:
        algo = make_config(env, overrides=overrides).algo
        valid = tuned_methods(algo)
        for name in methods or valid:
            if name not in valid:
                raise ConfigError(f"{env} ({algo}) tunes {', '.join(valid)}; not {name!r}")
        for name in (m for m in valid if m in (methods or valid)):
            config = top_level(env, name, overrides)
            grid = grid_search.check_grid(config, tuning_grid(config))
            agents = agent_grid(config, grid, seeds, TUNE_BASE_SEED)
            folder = RunFolder(Path(out) / env / name)
            check_folder(folder, config, agents)
            sweeps.append((env, name, config, grid, agents, folder))
    return sweeps


def by_auc(rows: list[dict], keys: list[str], committed: dict) -> list[dict]:
    """grid_search.rank's points, best first by mean AUC over seeds; ties go to the committed point (a
    sweep where nothing learned changes nothing), then to the higher final return."""
    return sorted(grid_search.rank(rows, keys),
                  key=lambda p: (-p["auc_mean"], any(p[k] != committed[k] for k in keys)))


def tune(env_names: list[str], out: str | Path, seeds: int = TUNE_SEEDS, overrides: dict | None = None,
         methods: list[str] | None = None, progress: bool = True,
         log: Callable[[str], None] | None = None) -> dict:
    """Run (or resume, or read back once finished) every sweep of `plan` into <out>/<env>/<method>/,
    then write <out>/tuning.json and <out>/tuning.md -> the tuning: {"seeds", "base_seed", "envs":
    {env: {method: {"grid", "agents", "points" (by_auc), "chosen", "committed"}}}}."""
    log = log or (lambda line: print(line, flush=True))
    sweeps = plan(env_names, out, seeds, overrides, methods)
    path = Path(out) / TUNING_FILE
    tuning = json.loads(path.read_text()) if path.is_file() else {"envs": {}}
    tuning.update(seeds=seeds, base_seed=TUNE_BASE_SEED)
    for n, (env, name, config, grid, agents, folder) in enumerate(sweeps, 1):
        keys = list(grid)
        status = folder.status()
        log(f"[{n}/{len(sweeps)}] {env} / {name}: {' x '.join(f'{len(v)} {k}' for k, v in grid.items())} x "
            f"{seeds} seed(s) = {len(agents)} agents; {'finished earlier: read' if status == 'finished' else 'compiling...'}")
        if not folder.holds_sweep():
            folder.write_sweep(grid)
        if status != "finished":
            bar = ProgressBar(config.num_evals, progress)
            try:
                runner.run_agents(config, agents, folder, Observers([bar, grid_search.SweepWriter(folder, config, grid)]))
            finally:
                bar.close()
        committed = {k: getattr(config, k) for k in keys}
        points = by_auc(grid_search.folder_table(folder, keys), keys, committed)  # metrics.csv's: runs and reruns alike
        tuning["envs"].setdefault(env, {})[name] = {
            "grid": grid, "agents": len(agents), "points": points,
            "chosen": {k: points[0][k] for k in keys}, "committed": committed}
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(tuning, indent=1))
    write_text(Path(out) / TUNING_TABLE, tuning_markdown(tuning))
    return tuning


def sections(tuning: dict, env: str) -> dict[str, dict]:
    """The `methods:` section of `env`'s config that the tuning chose: method -> its chosen values."""
    return {name: dict(entry["chosen"]) for name, entry in tuning["envs"][env].items()}


def section_yaml(chosen: dict[str, dict]) -> str:
    """A `methods:` block: one line per method, its values in flow style."""
    lines = [f"{METHOD_SECTION}:   # chosen by python -m psrl_jax.tune (docs/sweeps.md)"]
    for name, values in chosen.items():
        inner = ", ".join(f"{k}: {_number(v)}" for k, v in values.items())
        lines.append(f"  {name}: {{{inner}}}")
    return "\n".join(lines) + "\n"


def _number(value) -> str:
    return str(int(value)) if float(value).is_integer() and abs(value) >= 1 else f"{float(value):.6g}"


def write_section(path: str | Path, chosen: dict[str, dict]) -> None:
    """Replace the `methods:` block of the config file at `path` (or add one at its end) with `chosen`,
    the rest of the file (its comments too) kept as it is."""
    path = Path(path)
    text = path.read_text().rstrip("\n") + "\n"
    block = re.compile(rf"^{METHOD_SECTION}:.*\n(?:[ \t#].*\n|\n)*", re.M)
    body = block.sub("", text).rstrip("\n") + "\n"
    path.write_text(body + section_yaml(chosen))
    load_yaml(path)  # the file still reads as a config (raises BrokenFile if not)


def tuning_markdown(tuning: dict) -> str:
    """tuning.md: per env, one row per method: its grid, agents, the chosen point with its AUC, and
    the committed point's AUC."""
    lines = [f"Each method: the same sweep, {tuning['seeds']} seed(s) per point from seed {tuning['base_seed']} "
             "(the grid's seeds start at 0); chosen by mean AUC (the mean evaluation return over training).", ""]
    for env, entries in tuning["envs"].items():
        lines += [f"### {env}", "", "| method | grid | agents | chosen | AUC | committed point's AUC |",
                  "| --- | --- | ---: | --- | --- | --- |"]
        for name, e in entries.items():
            keys = list(e["grid"])
            grid = "; ".join(f"{k} {', '.join(f'{v:.3g}' for v in vals)}" for k, vals in e["grid"].items())
            best = e["points"][0]
            at = [p for p in e["points"] if all(p[k] == e["committed"][k] for k in keys)]
            committed = f"{at[0]['auc_mean']:.1f} +- {at[0]['auc_std']:.1f}" if at else "-"
            lines.append(f"| {name} | {grid} | {e['agents']} | {point_label({k: best[k] for k in keys})} | "
                         f"{best['auc_mean']:.1f} +- {best['auc_std']:.1f} | {committed} |")
        lines.append("")
    return "\n".join(lines)
