"""Reproduce the paper's experiments: every method on every env, Figures 2-5, Table 1, a report.

    python -m psrl_jax.reproduce                                  # six envs, 8 seeds, configs/<env>.yaml budgets
    python -m psrl_jax.reproduce --envs cartpole,pendulum --seeds 4 --out results/
    python -m psrl_jax.reproduce --envs cartpole --seeds 2 --total-steps 20000 --set image_size=32
    python -m psrl_jax.reproduce --envs reacher --cells psrl     # one cell first: Table 1's, probed
    python -m psrl_jax.reproduce --dry-run --out results/       # what a run would skip, resume and train
    python -m psrl_jax.reproduce --merge machine-a/results machine-b/results --out results/   # parts made one

Per env, six cells (`--cells` picks some), each one compiled program vmapped over seeds (and
its grid), each a training run folder out/<env>/<cell>/ as `psrl_jax.train` writes it:
    true-state, e2e, adqn (DDQN envs) or appo (PPO envs),
    psrl          K in {0, 1, 2, 4} x beta in {0, config beta}: PSRL-K, and E2E-(K+n) (beta 0),
    repr-first, policy-first    pretrain_frac in {0.5, 0.25, 0.1}.
A finished cell (summary.json) is skipped on a rerun, an interrupted one resumed from its
checkpoints; a folder holding another config or grid is refused. Then, from the cells' own
files (so a rerun that trains nothing writes them again), writes (the figures, table and
report by `psrl_jax.paper`):
    out/<env>/psrl/probe.json   Table 1's per-agent numbers: test MSE of g(o) for PSRL-0 and
                                E2E-(0+n), and a linear probe of each g (probe.py)
    out/figures/fig2_ddqn.png, fig3_ppo.png              the paper's Figures 2 and 3: return
        against env steps, mean and +- std over seeds; a row per env, columns PSRL-0 and the
        baselines, PSRL-K over K, E2E-(K+n) beside PSRL-K
    out/figures/fig4_ablations_ddqn.png, fig5_ablations_ppo.png    Figures 4 and 5: PSRL-0,
        repr-first and policy-first; a row per env, a column per pretrain_frac
    out/table1.csv, out/table1.md   Table 1, mean +- std over seeds, beside the paper's
    out/report.md                   the paper's claims env by env, each with our numbers and
                                    a verdict computed from them
    out/timing.json                 wall, compile and run time per cell and per env
    out/xla-cache/                  the compiled programs, which a rerun on the same machine loads
                                    (runner.keep_compiled; safe to delete)
Figures and rows cover every env folder under out, not only the envs of this invocation.
`--merge DIR ...` trains nothing: it copies the finished cells of other results folders into out
(`merge`), then writes the figures, table and report of everything there.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import threading
import time
from pathlib import Path
from typing import NamedTuple

import jax
import yaml

from psrl_jax import probe, runner, train
from psrl_jax.config import Config, ConfigError, make_config, parse_overrides, to_dict
from psrl_jax.paper import CELLS, ENVS, FRACS, KS, PROBE_EPISODES, load_timing, write_results

PROBE_SEED = 1


class Cell(NamedTuple):
    name: str  # the folder under out/<env>/
    config: Config
    grid: dict  # traced hyperparameters -> values, vmapped (train.agent_grid)


def plan(env: str, overrides: dict) -> list[Cell]:
    """The six cells of `env`: configs/<env>.yaml < overrides, one method each. Raises ConfigError."""
    if "method" in overrides:
        raise ConfigError("--set method=... does not apply: reproduce runs every method")
    base = make_config(env, overrides=overrides)
    if base.beta <= 0:
        raise ConfigError(f"beta must be > 0 for PSRL-K (beta 0 is E2E-(K+n)); got {base.beta}")

    def config(method):
        return make_config(env, overrides={**overrides, "method": method})

    asym = "adqn" if base.algo == "ddqn" else "appo"
    fracs = {"pretrain_frac": list(FRACS)}
    return [Cell("true-state", config("true-state"), {}), Cell("e2e", config("e2e"), {}),
            Cell("psrl", config("psrl"), {"k": [k for k in KS if k <= base.k_max], "beta": [0.0, base.beta]}),
            Cell(asym, config(asym), {}), Cell("repr-first", config("repr-first"), fracs),
            Cell("policy-first", config("policy-first"), fracs)]


# config keys that may differ within an experiment: when a run is saved (runner.execute), and
# whether its kernels sum in a fixed order (runner.compiler_options), never what it computes
HOW_RUN = ("checkpoint_every", "deterministic")


def check_folder(folder: Path, config: Config, agents: list[dict]) -> None:
    """Refuse a cell folder that holds a run of another config (but for HOW_RUN) or other agents:
    skipping or resuming it would mix two experiments."""
    if not (folder / "run.json").is_file():
        return
    old_config, old_agents, _ = train.load_run(folder)
    old = to_dict(old_config)
    changed = [f"{k} {old[k]!r} there, {v!r} now" for k, v in to_dict(config).items()
               if old[k] != v and k not in HOW_RUN]
    if old_agents != json.loads(json.dumps(agents)):
        changed.append("other agents (seeds or grid)")
    if changed:
        raise ConfigError(f"{folder} holds a run of another experiment ({'; '.join(changed)}); "
                          "delete it or choose another --out")


def save_timing(out: Path, timing: dict) -> None:
    """Per env, the wall time in all is the sum of its cells' and its probe's."""
    if jax.process_index() != 0:  # one process of a multi-host run writes the files
        return
    for entry in timing["envs"].values():
        entry["wall_s"] = sum(c.get("wall_s") or 0.0 for c in entry["cells"].values()) + entry.get("probe_s", 0.0)
    out.mkdir(parents=True, exist_ok=True)
    (out / "timing.json").write_text(json.dumps(timing, indent=1))


class CompileAhead:
    """runner.prepare of a cell in a daemon thread, so that it compiles while the cell before it
    trains (and an interrupt does not wait for it). programs() -> runner.Programs, or None if
    compiling failed: execute then compiles again and reports the error itself."""

    def __init__(self, cell: Cell, folder: Path, agents: list[dict]):
        self._programs = None
        self._thread = threading.Thread(target=self._compile, args=(cell, folder, agents), daemon=True)
        self._thread.start()

    def _compile(self, cell, folder, agents):
        try:
            self._programs = runner.prepare(cell.config, agents, folder)
        except Exception:  # noqa: BLE001 - any failure is met again, and reported, by execute
            self._programs = None

    def programs(self):
        self._thread.join()
        return self._programs


def run_cell(cell: Cell, folder: Path, agents: list[dict], progress: bool, programs=None) -> dict:
    """Train one cell, or resume it from its checkpoints, and write its run folder; programs: its
    runner.prepare, compiled earlier. -> train.execute's result."""
    if not (folder / "run.json").is_file():
        train.write_spec(folder, cell.config, agents, None)
    result = train.execute(cell.config, agents, folder, progress, None, programs)
    summary = train.summarise(result)
    train.print_summary(cell.config, result, summary)
    train.write_outputs(folder, cell.config, result, summary)
    return result


def probe_env(env_dir: Path) -> None:
    """Write out/<env>/psrl/probe.json, Table 1's per-agent numbers: probe.probe_run on the
    psrl cell's K = 0 agents (PSRL-0 and E2E-(0+n)), each on its own episodes; and each
    E2E-(0+n) agent's g again on the episodes of the PSRL-0 agent of its seed ("on_psrl0_"
    keys), where both are scored on the same states."""
    folder = env_dir / "psrl"
    agents = json.loads((folder / "run.json").read_text())["agents"]
    k0 = [i for i, a in enumerate(agents) if a["k"] == 0]
    rows = probe.probe_run(folder, k0, PROBE_EPISODES, PROBE_SEED)
    psrl0 = {agents[i]["seed"]: i for i in k0 if agents[i]["beta"] > 0}
    e2e = [i for i in k0 if agents[i]["beta"] == 0 and agents[i]["seed"] in psrl0]
    if e2e:
        shared = probe.probe_run(folder, e2e, PROBE_EPISODES, PROBE_SEED, [psrl0[agents[i]["seed"]] for i in e2e])
        by_agent = dict(zip(e2e, shared))
        rows = [{**row, **{f"on_psrl0_{key}": by_agent[i][key] for key in ("raw_mse", "probe_mse", "state_var")}}
                if i in by_agent else row for i, row in zip(k0, rows)]
    if jax.process_index() == 0:
        (folder / "probe.json").write_text(json.dumps({"episodes": PROBE_EPISODES, "seed": PROBE_SEED,
                                                       "agents": rows}, indent=1))


def check_cells(names: list[str]) -> None:
    """ConfigError for a name that is no cell's."""
    for name in names:
        if name not in CELLS:
            raise ConfigError(f"unknown cell {name!r}; valid cells: {', '.join(CELLS)}")


def select(env: str, cells: list[Cell], names: list[str] | None) -> list[Cell]:
    """The cells of `env` named in `names` (None: all), in the plan's order. Raises ConfigError."""
    if names is None:
        return cells
    check_cells(names)
    chosen = [c for c in cells if c.name in names]
    if not chosen:
        raise ConfigError(f"none of the cells {', '.join(names)} is one of {env}'s "
                          f"({', '.join(c.name for c in cells)})")
    return chosen


def cell_state(folder: Path) -> str:
    """What a run does with a cell's folder: "finished" (skips it), "resume" (from its checkpoints:
    its run.json is written before it trains) or "train"."""
    if (folder / "summary.json").is_file():
        return "finished"
    return "resume" if (folder / "run.json").is_file() else "train"


def plan_grid(env_names: list[str], seeds: int, out: Path, overrides: dict | None = None,
              cell_names: list[str] | None = None) -> dict[str, list[tuple[Cell, list[dict]]]]:
    """env -> its cells (those of `cell_names`, None: all) with their agents, every cell's folder
    under `out` checked against them (ConfigError)."""
    if seeds < 1:
        raise ConfigError(f"--seeds must be >= 1; got {seeds}")
    plans = {env: [(cell, train.agent_grid(cell.config, cell.grid, seeds))
                   for cell in select(env, plan(env, dict(overrides or {})), cell_names)] for env in env_names}
    for env, cells in plans.items():
        for cell, agents in cells:
            check_folder(out / env / cell.name, cell.config, agents)
    return plans


def print_plan(plans: dict, out: Path) -> None:
    """One line per cell: what a run would do with it (skip, resume or train), its agents and
    their memory plan (train.plan_line); then the agents and env steps to train in all."""
    todo_agents, todo_steps = 0, 0
    total = sum(map(len, plans.values()))
    for n, (env, cell, agents) in enumerate(((e, c, a) for e, cells in plans.items() for c, a in cells), 1):
        state = cell_state(out / env / cell.name)
        if state != "finished":
            todo_agents, todo_steps = todo_agents + len(agents), todo_steps + len(agents) * cell.config.total_steps
        status = {"finished": "finished, skipped", "resume": "resumed from its checkpoints", "train": "to train"}[state]
        print(f"[{n}/{total}] {status}: {train.plan_line(cell.config, agents, None)}")
    print(f"to train: {todo_agents} agent(s), {todo_steps:,} env steps in all")


def run(env_names: list[str], seeds: int, out: str | Path, overrides: dict | None = None,
        progress: bool = True, cell_names: list[str] | None = None) -> dict:
    """Train every cell of every env (skipping finished ones), or those named in `cell_names`, then
    probe each env's psrl cell once it has finished (once); each cell after the first compiles
    while the one before it trains. -> the timing,
    also in out/timing.json. Every cell is planned and its folder checked before anything
    compiles (ConfigError). A cell that fails (non-finite values, too
    little memory) is recorded as failed and the others go on; runner.Interrupted stops the
    run, and a rerun continues it."""
    out = Path(out)
    plans = plan_grid(env_names, seeds, out, overrides, cell_names)
    timing = load_timing(out)
    total, n = sum(map(len, plans.values())), 0
    todo = [(out / env / cell.name, cell, agents) for env, cells in plans.items() for cell, agents in cells
            if cell_state(out / env / cell.name) != "finished"]
    following = {a[0]: b for a, b in zip(todo, todo[1:])}  # folder -> the next cell to train
    ahead = {}  # folder -> its CompileAhead
    for env, cells in plans.items():
        entry = timing["envs"].setdefault(env, {"cells": {}})
        for cell, agents in cells:
            n, folder = n + 1, out / env / cell.name
            head = f"[{n}/{total}] {env} / {cell.name}: {len(agents)} agent(s)"
            state = cell_state(folder)
            if state == "finished":
                print(f"{head}, finished earlier: skipped", flush=True)
                continue
            resumed = state == "resume"
            print(f"{head} ({cell.config.algo}, {cell.config.total_steps:,} env steps each)"
                  f"{', resuming' if resumed else ''}; compiling...", flush=True)
            previous = entry["cells"].get(cell.name, {})  # an interrupted call's time counts too
            t0 = time.perf_counter() - (previous.get("wall_s", 0.0) if previous.get("status") == "interrupted" else 0.0)
            record = {"status": "interrupted", "agents": len(agents)}  # unless it ends otherwise
            programs = ahead.pop(folder).programs() if folder in ahead else None
            if folder in following:
                after, after_cell, after_agents = following[folder]
                ahead[after] = CompileAhead(after_cell, after, after_agents)
            try:
                result = run_cell(cell, folder, agents, progress, programs)
                record.update({"status": "resumed" if resumed else "trained",
                               **{k: result[k] for k in ("compile_s", "compiled_ahead", "run_s", "checkpoint_s")}})
            except runner.RunFailed as e:
                record.update(status="failed", error=str(e))
                print(f"\nerror: {env} / {cell.name}: {e}; going on with the next cell", file=sys.stderr)
            finally:
                entry["cells"][cell.name] = {**record, "wall_s": time.perf_counter() - t0}
                save_timing(out, timing)
        psrl = out / env / "psrl"
        if (psrl / "summary.json").is_file() and not (psrl / "probe.json").is_file():
            print(f"{env}: linear probe of PSRL-0 and E2E-(0+n)...", flush=True)
            t0 = time.perf_counter()
            probe_env(out / env)
            entry["probe_s"] = time.perf_counter() - t0
            save_timing(out, timing)
    return timing


def _experiment(folder: Path) -> tuple[dict, list[int]]:
    """A cell's config as written (with the defaults of keys added since), less what differs between
    the cells of one experiment (method, HOW_RUN), and the seeds of its agents."""
    config = {**to_dict(Config()), **yaml.safe_load((folder / "config.yaml").read_text())}
    seeds = sorted({a["seed"] for a in json.loads((folder / "run.json").read_text())["agents"]})
    return {k: v for k, v in config.items() if k not in ("method", *HOW_RUN)}, seeds


def merge(sources: list[str | Path], out: str | Path, env_names=ENVS, cell_names=None, copy: bool = True) -> list[str]:
    """Copy the finished cells of other results folders into `out`, for a grid run in parts on
    several machines: each cell folder whole, with its entry in timing.json (and the probe's, with
    a psrl cell). Unfinished cells (no summary.json) are left where they are. Everything is checked
    before anything is copied (ConfigError): a cell that `out` or an earlier source holds already is
    refused, and so is one whose config or seeds differ from those of the env's other cells, which
    the report sets side by side. copy=False checks and copies nothing. -> the cells copied (or
    that would be), as "env/cell"."""
    out = Path(out)
    incoming = {}  # (env, cell) -> its folder
    for source in map(Path, sources):
        if not source.is_dir():
            raise ConfigError(f"--merge: {source} is not a folder")
        if source.resolve() == out.resolve():
            raise ConfigError(f"--merge: {source} is the --out folder itself")
        for env in env_names:
            for cell in cell_names or CELLS:
                folder = source / env / cell
                if not (folder / "summary.json").is_file():
                    continue
                if (env, cell) in incoming or (out / env / cell).exists():
                    there = incoming.get((env, cell), out / env / cell)
                    raise ConfigError(f"--merge: {env}/{cell} is in {there} and in {source}; delete one of them")
                incoming[(env, cell)] = folder
    if not incoming:
        raise ConfigError(f"--merge: no finished cell of {', '.join(env_names)} in {', '.join(map(str, sources))}")
    for env in dict.fromkeys(env for env, _ in incoming):  # in the order found: the same first refusal on every run
        cells = {c: out / env / c for c in CELLS if (out / env / c / "run.json").is_file()}
        cells.update({c: folder for (e, c), folder in incoming.items() if e == env})
        (first, reference), *others = cells.items()
        config0, seeds0 = _experiment(reference)
        for cell, folder in others:
            config, seeds = _experiment(folder)
            changed = [f"{k} {config0.get(k)!r} in {first}, {config.get(k)!r} in {cell}"
                       for k in sorted(set(config) | set(config0)) if config.get(k) != config0.get(k)]
            if seeds != seeds0:
                changed.append(f"seeds {seeds0} in {first}, {seeds} in {cell}")
            if changed:
                raise ConfigError(f"--merge: {env}'s cells ran other experiments ({'; '.join(changed)}): "
                                  f"{reference} and {folder}")
    names = [f"{env}/{cell}" for env, cell in incoming]
    if not copy:
        return names
    timing = load_timing(out)
    timings = {s: load_timing(s) for s in {f.parent.parent for f in incoming.values()}}  # each source's, read once
    for (env, cell), folder in incoming.items():
        shutil.copytree(folder, out / env / cell)
        source = timings[folder.parent.parent]["envs"].get(env, {})
        entry = timing["envs"].setdefault(env, {"cells": {}})
        if cell in source.get("cells", {}):
            entry["cells"][cell] = source["cells"][cell]
        if cell == "psrl" and "probe_s" in source:
            entry["probe_s"] = source["probe_s"]
    save_timing(out, timing)
    return names


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m psrl_jax.reproduce", description=__doc__.split("\n")[0])
    p.add_argument("--envs", default=",".join(ENVS), help=f"comma list of envs (default all: {','.join(ENVS)})")
    p.add_argument("--seeds", type=int, default=None, help="seeds per method and grid point, vmapped (default 8)")
    p.add_argument("--out", default="results", help="output folder (default results/)")
    p.add_argument("--cells", default=None, help=f"comma list of cells to run (default all: {', '.join(CELLS)}; "
                   "adqn is the DDQN envs', appo the PPO envs')")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config key for every env and method (repeatable)")
    p.add_argument("--total-steps", type=int, default=None, help="env steps per agent (default: each env's config)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.add_argument("--dry-run", action="store_true",
                   help="print what a run would do with each cell (skip, resume, train; agents, memory), or which "
                        "cells --merge would copy, and exit")
    p.add_argument("--merge", nargs="+", default=None, metavar="DIR",
                   help="train nothing: copy the finished cells of these results folders (of --envs and --cells) "
                        "into --out, then write the results of everything there")
    return p


def main(argv=None) -> int:
    a = build_parser().parse_args(argv)
    names = [e.strip() for e in a.envs.split(",") if e.strip()]
    try:
        for name in names or [a.envs]:
            train.check_env(name)
        overrides = parse_overrides(a.set)
        if a.total_steps is not None:
            overrides["total_steps"] = a.total_steps
        cells = None if a.cells is None else [c.strip() for c in a.cells.split(",")]
        seeds = 8 if a.seeds is None else a.seeds  # None tells --merge that none was given
        t0 = time.perf_counter()
        if a.merge is not None:
            if overrides or a.seeds is not None:
                raise ConfigError("--merge trains nothing: it takes --envs, --cells and --out, "
                                  "not --seeds, --set or --total-steps")
            check_cells(cells or [])
            merged = merge(a.merge, a.out, names, cells, copy=not a.dry_run)
            if a.dry_run:
                print(f"would merge {len(merged)} cell(s) into {a.out}/: {', '.join(merged)}")
                return 0
            done = f"merged {len(merged)} cell(s) ({', '.join(merged)})"
        elif a.dry_run:
            print_plan(plan_grid(names, seeds, Path(a.out), overrides, cells), Path(a.out))
            return 0
        else:
            with runner.keep_compiled(Path(a.out) / "xla-cache"):
                run(names, seeds, a.out, overrides, not a.no_progress, cells)
            done = f"{len(names)} env(s) in {time.perf_counter() - t0:.0f} s"
    except ConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except runner.Interrupted as e:
        print(f"\n{e}. Rerun the same command to continue.", file=sys.stderr)
        return 130
    except KeyboardInterrupt:  # a Ctrl-C while compiling, or a second one while training
        print("\naborted by Ctrl-C; rerun the same command to continue from the cells' last checkpoints",
              file=sys.stderr)
        return 130
    if jax.process_index() != 0:  # one process of a multi-host run writes the files
        return 0
    written = write_results(a.out)
    print(f"{done}; wrote {a.out}/: timing.json, "
          + ", ".join(str(p.relative_to(a.out)) for p in written))
    failed = [(env, cell) for env, e in load_timing(Path(a.out))["envs"].items()
              for cell, t in e["cells"].items() if t["status"] == "failed"]
    if failed:
        print("error: failed cells: " + ", ".join(f"{e}/{c}" for e, c in failed), file=sys.stderr)
        return 3
    return 0


if __name__ == "__main__":
    sys.exit(main())
