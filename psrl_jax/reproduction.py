"""Running the paper's experiments (experiment.py) into a results folder: every cell of every env,
resumable, each cell compiled while the one before it trains; the probe of each env's psrl cell for
Table 1, and its explanation (explanation.py: policy maps, distilled trees); and the merge of results
folders run in parts.

    run_experiment(["cartpole", "pendulum"], seeds=4, out="results/")   # then report.write_results
"""

from __future__ import annotations

import json
import shutil
import sys
import threading
import time
from pathlib import Path
from typing import Callable

from psrl_jax import explanation, memory, programs as compiled, runner, state_probe
from psrl_jax.config import Config, ConfigError, method_keys, to_dict
from psrl_jax.errors import RunFailed
from psrl_jax.experiment import (CELLS, ENVS, EXPLAIN_DAGGER, EXPLAIN_DEPTH, EXPLAIN_EPISODES, EXPLAIN_SEED, HOW_RUN,
                                 PROBE_EPISODES, PROBE_SEED, Cell, cell_agents, cells)
from psrl_jax.observers import Observer, ProgressBar, RunResult
from psrl_jax.outputs import format_summary, summarise
from psrl_jax.run_folder import ResultsFolder, RunFolder


def check_folder(folder: RunFolder, config: Config, agents: list[dict]) -> None:
    """Refuse a cell folder that holds a run of another config (but for HOW_RUN) or other agents:
    skipping or resuming it would mix two experiments."""
    if not folder.holds_run():
        return
    old_config, old_agents, _ = folder.load_spec()
    old = to_dict(old_config)
    changed = [f"{k} {old[k]!r} there, {v!r} now" for k, v in to_dict(config).items()
               if old[k] != v and k not in HOW_RUN]
    if old_agents != json.loads(json.dumps(agents)):
        changed.append("other agents (seeds or grid)")
    if changed:
        raise ConfigError(f"{folder.path} holds a run of another experiment ({'; '.join(changed)}); "
                          "delete it or choose another --out")


class CompileAhead:
    """programs.compile_for of a cell in a daemon thread, so that it compiles while the cell before it
    trains (and an interrupt does not wait for it). programs() -> programs.Programs, or None if
    compiling failed: run_agents then compiles again and reports the error itself."""

    def __init__(self, cell: Cell, folder: RunFolder, agents: list[dict]):
        self._programs = None
        self._thread = threading.Thread(target=self._compile, args=(cell, folder, agents), daemon=True)
        self._thread.start()

    def _compile(self, cell, folder, agents):
        try:
            self._programs = compiled.compile_for(cell.config, agents, folder)
        except Exception:  # noqa: BLE001 - any failure is met again, and reported, by run_agents
            self._programs = None

    def programs(self):
        self._thread.join()
        return self._programs


def run_cell(cell: Cell, folder: RunFolder, agents: list[dict], observer: Observer | None = None,
             programs=None) -> RunResult:
    """Train one cell, or resume it from its checkpoints, into its run folder; programs: its
    programs.compile_for, compiled earlier."""
    return runner.run_agents(cell.config, agents, folder, observer, programs=programs)


def probe_env(results: ResultsFolder, env: str) -> None:
    """Write the psrl cell's probe.json, Table 1's per-agent numbers: state_probe.probe_agents on its
    K = 0 agents (PSRL-0 and E2E-(0+n)), each on its own episodes; and each E2E-(0+n) agent's g
    again on the episodes of the PSRL-0 agent of its seed ("on_psrl0_" keys), where both are
    scored on the same states."""
    folder = results.cell(env, "psrl")
    agents = folder.read_agents()
    k0 = [i for i, a in enumerate(agents) if a["k"] == 0]
    rows = state_probe.probe_agents(folder.path, k0, PROBE_EPISODES, PROBE_SEED)
    psrl0 = {agents[i]["seed"]: i for i in k0 if agents[i]["beta"] > 0}
    e2e = [i for i in k0 if agents[i]["beta"] == 0 and agents[i]["seed"] in psrl0]
    if e2e:
        shared = state_probe.probe_agents(folder.path, e2e, PROBE_EPISODES, PROBE_SEED,
                                          [psrl0[agents[i]["seed"]] for i in e2e])
        by_agent = dict(zip(e2e, shared))
        rows = [{**row, **{f"on_psrl0_{key}": by_agent[i][key] for key in ("raw_mse", "probe_mse", "state_var")}}
                if i in by_agent else row for i, row in zip(k0, rows)]
    folder.write_probe({"episodes": PROBE_EPISODES, "seed": PROBE_SEED, "agents": rows})


def explain_env(results: ResultsFolder, env: str) -> None:
    """Explain the psrl cell's K = 0 agents (PSRL-0 and E2E-(0+n)) into <env>/psrl/explain/: policy maps,
    sensitivity, and trees of depth up to EXPLAIN_DEPTH (and 1 to 8) distilled from each and run as the policy."""
    folder = results.cell(env, "psrl")
    k0 = [i for i, a in enumerate(folder.read_agents()) if a["k"] == 0]
    explanation.explain_run(folder.path, k0, EXPLAIN_EPISODES, depth=EXPLAIN_DEPTH, seed=EXPLAIN_SEED,
                            dagger=EXPLAIN_DAGGER)


def check_cells(names: list[str]) -> None:
    """ConfigError for a name that is no cell's."""
    for name in names:
        if name not in CELLS:
            raise ConfigError(f"unknown cell {name!r}; valid cells: {', '.join(CELLS)}")


def select(env: str, env_cells: list[Cell], names: list[str] | None) -> list[Cell]:
    """The cells of `env` named in `names` (None: all), in the plan's order. Raises ConfigError."""
    if names is None:
        return env_cells
    check_cells(names)
    chosen = [c for c in env_cells if c.name in names]
    if not chosen:
        raise ConfigError(f"none of the cells {', '.join(names)} is one of {env}'s "
                          f"({', '.join(c.name for c in env_cells)})")
    return chosen


def experiment_cells(env_names: list[str], seeds: int, out: str | Path, overrides: dict | None = None,
               cell_names: list[str] | None = None) -> dict[str, list[tuple[Cell, list[dict]]]]:
    """env -> its cells (those of `cell_names`, None: all) with their agents, every cell's folder
    under `out` checked against them (ConfigError)."""
    if seeds < 1:
        raise ConfigError(f"--seeds must be >= 1; got {seeds}")
    results = ResultsFolder(out)
    plans = {env: [(cell, cell_agents(cell, seeds))
                   for cell in select(env, cells(env, dict(overrides or {})), cell_names)] for env in env_names}
    for env, planned in plans.items():
        for cell, agents in planned:
            check_folder(results.cell(env, cell.name), cell.config, agents)
    return plans


STATUS = {"finished": "finished, skipped", "resume": "resumed from its checkpoints", "train": "to train"}


def format_cells(plans: dict, out: str | Path) -> str:
    """One line per cell: what a run would do with it (skip, resume or train), its agents and their
    memory plan (memory.plan_text); then the agents and env steps to train in all."""
    results = ResultsFolder(out)
    todo_agents, todo_steps, lines = 0, 0, []
    total = sum(map(len, plans.values()))
    for n, (env, cell, agents) in enumerate(((e, c, a) for e, planned in plans.items() for c, a in planned), 1):
        status = results.cell(env, cell.name).status()
        if status != "finished":
            todo_agents, todo_steps = todo_agents + len(agents), todo_steps + len(agents) * cell.config.total_steps
        lines.append(f"[{n}/{total}] {STATUS[status]}: {memory.plan_text(cell.config, agents, None)}")
    return "\n".join(lines + [f"to train: {todo_agents} agent(s), {todo_steps:,} env steps in all"])


def run_experiment(env_names: list[str], seeds: int, out: str | Path, overrides: dict | None = None,
                   cell_names: list[str] | None = None, progress: bool = True,
                   log: Callable[[str], None] | None = None) -> dict:
    """Train every cell of every env (skipping finished ones), or those named in `cell_names`, then
    probe and explain each env's psrl cell once it has finished (once; explaining needs its checkpoints);
    each cell after the first compiles while the one before it trains. -> the timing, also in
    timing.json. Every cell is planned and its folder checked before anything compiles (ConfigError).
    A cell that fails (non-finite values, too little memory) is recorded as failed and the others go
    on; errors.Interrupted stops the run, and a rerun continues it. progress: a progress bar per cell; log(line) tells of each step (default: printed)."""
    log = log or (lambda line: print(line, flush=True))
    results = ResultsFolder(out)
    plans = experiment_cells(env_names, seeds, out, overrides, cell_names)
    timing = results.load_timing()
    total, n = sum(map(len, plans.values())), 0
    todo = [(results.cell(env, cell.name), cell, agents) for env, planned in plans.items() for cell, agents in planned
            if results.cell(env, cell.name).status() != "finished"]
    following = {a[0].path: b for a, b in zip(todo, todo[1:])}  # folder -> the next cell to train
    ahead = {}  # folder -> its CompileAhead
    for env, planned in plans.items():
        entry = timing["envs"].setdefault(env, {"cells": {}})
        for cell, agents in planned:
            n, folder = n + 1, results.cell(env, cell.name)
            head = f"[{n}/{total}] {env} / {cell.name}: {len(agents)} agent(s)"
            status = folder.status()
            if status == "finished":
                log(f"{head}, finished earlier: skipped")
                continue
            log(f"{head} ({cell.config.algo}, {cell.config.total_steps:,} env steps each)"
                f"{', resuming' if status == 'resume' else ''}; compiling...")
            previous = entry["cells"].get(cell.name, {})  # an interrupted call's time counts too
            t0 = time.perf_counter() - (previous.get("wall_s", 0.0) if previous.get("status") == "interrupted" else 0.0)
            record = {"status": "interrupted", "agents": len(agents)}  # unless it ends otherwise
            programs = ahead.pop(folder.path).programs() if folder.path in ahead else None
            if folder.path in following:
                after, after_cell, after_agents = following[folder.path]
                ahead[after.path] = CompileAhead(after_cell, after, after_agents)
            bar = ProgressBar(cell.config.num_evals, progress)
            try:
                result = run_cell(cell, folder, agents, bar, programs)
                bar.close()
                log(format_summary(cell.config, result, summarise(result)))
                record.update({"status": "resumed" if status == "resume" else "trained",
                               "compile_s": result.compile_s, "compiled_ahead": result.compiled_ahead,
                               "run_s": result.run_s, "checkpoint_s": result.checkpoint_s})
            except RunFailed as e:
                record.update(status="failed", error=str(e))
                print(f"\nerror: {env} / {cell.name}: {e}; going on with the next cell", file=sys.stderr)
            finally:
                bar.close()
                entry["cells"][cell.name] = {**record, "wall_s": time.perf_counter() - t0}
                results.save_timing(timing)
        psrl = results.cell(env, "psrl")
        if psrl.is_finished() and not psrl.holds_probe():
            log(f"{env}: linear probe of PSRL-0 and E2E-(0+n)...")
            t0 = time.perf_counter()
            probe_env(results, env)
            entry["probe_s"] = time.perf_counter() - t0
            results.save_timing(timing)
        if psrl.is_finished() and psrl.has_checkpoint() and explanation.read_explanation(psrl.path) is None:
            log(f"{env}: policy maps, sensitivity and depth-{EXPLAIN_DEPTH} trees of PSRL-0 and E2E-(0+n)...")
            t0 = time.perf_counter()
            explain_env(results, env)
            entry["explain_s"] = time.perf_counter() - t0
            results.save_timing(timing)
    return timing


def _experiment(folder: RunFolder) -> tuple[dict, list[int]]:
    """A cell's config as written (with the defaults of keys added since), less what differs between
    the cells of one experiment (method, HOW_RUN, the keys its env's config sets per method), and the
    seeds of its agents."""
    config = {**to_dict(Config()), **folder.read_config()}
    seeds = sorted({a["seed"] for a in folder.read_agents()})
    apart = ("method", *HOW_RUN, *method_keys(config["env"]))
    return {k: v for k, v in config.items() if k not in apart}, seeds


def merge(sources: list[str | Path], out: str | Path, env_names=ENVS, cell_names=None, copy: bool = True) -> list[str]:
    """Copy the finished cells of other results folders into `out`, for a grid run in parts on
    several machines: each cell folder whole, with its entry in timing.json (and the probe's, with
    a psrl cell). Unfinished cells are left where they are. Everything is checked before anything
    is copied (ConfigError): a cell that `out` or an earlier source holds already is refused, and so
    is one whose config or seeds differ from those of the env's other cells, which the report sets
    side by side. copy=False checks and copies nothing. -> the cells copied (or that would be), as
    "env/cell"."""
    results = ResultsFolder(out)
    incoming = {}  # (env, cell) -> (its source, its folder)
    for source in map(ResultsFolder, sources):
        if not source.path.is_dir():
            raise ConfigError(f"--merge: {source.path} is not a folder")
        if source.path.resolve() == results.path.resolve():
            raise ConfigError(f"--merge: {source.path} is the --out folder itself")
        for env in env_names:
            for cell in cell_names or CELLS:
                folder = source.cell(env, cell)
                if not folder.is_finished():
                    continue
                if (env, cell) in incoming or results.cell(env, cell).path.exists():
                    there = incoming[(env, cell)][1].path if (env, cell) in incoming else results.cell(env, cell).path
                    raise ConfigError(f"--merge: {env}/{cell} is in {there} and in {source.path}; delete one of them")
                incoming[(env, cell)] = (source, folder)
    if not incoming:
        raise ConfigError(f"--merge: no finished cell of {', '.join(env_names)} in {', '.join(map(str, sources))}")
    for env in dict.fromkeys(env for env, _ in incoming):  # in the order found: the same first refusal on every run
        present = {c: results.cell(env, c) for c in CELLS if results.cell(env, c).holds_run()}
        present.update({c: folder for (e, c), (_, folder) in incoming.items() if e == env})
        (first, reference), *others = present.items()
        config0, seeds0 = _experiment(reference)
        for cell, folder in others:
            config, seeds = _experiment(folder)
            changed = [f"{k} {config0.get(k)!r} in {first}, {config.get(k)!r} in {cell}"
                       for k in sorted(set(config) | set(config0)) if config.get(k) != config0.get(k)]
            if seeds != seeds0:
                changed.append(f"seeds {seeds0} in {first}, {seeds} in {cell}")
            if changed:
                raise ConfigError(f"--merge: {env}'s cells ran other experiments ({'; '.join(changed)}): "
                                  f"{reference.path} and {folder.path}")
    names = [f"{env}/{cell}" for env, cell in incoming]
    if not copy:
        return names
    timing = results.load_timing()
    timings = {s.path: s.load_timing() for s, _ in incoming.values()}  # each source's, read once
    for (env, cell), (source, folder) in incoming.items():
        shutil.copytree(folder.path, results.cell(env, cell).path)
        theirs = timings[source.path]["envs"].get(env, {})
        entry = timing["envs"].setdefault(env, {"cells": {}})
        if cell in theirs.get("cells", {}):
            entry["cells"][cell] = theirs["cells"][cell]
        for step in ("probe_s", "explain_s"):
            if cell == "psrl" and step in theirs:
                entry[step] = theirs[step]
    results.save_timing(timing)
    return names

