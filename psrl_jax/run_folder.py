"""A run's folder, and a reproduction's folder of run folders: the one module that knows their files'
names and formats. Every other module asks these classes.

    folder = RunFolder("runs/cartpole")
    config, agents, chunk = folder.load_spec()
    folder.status()                        # "finished", "resume" or "train"
    params = folder.load_part([0, 3])      # agents 0 and 3's parameters, from their last checkpoints

A run folder holds:
    config.yaml, run.json        the resolved config; the agents and the chunk (what a resume needs)
    metrics.csv, summary.json, curves.png     every evaluation so far; the final table; learning curves
    checkpoint/plan.json         agents per group
    checkpoint/group-NNN/        per group: evals-MMMM/ (the TrainState after MMMM evaluations),
                                 evals-MMMM.npz (the metrics so far), progress.json (which MMMM is whole)
    sweep.json, sweep.csv, sweep.png, best.yaml     a sweep's grid, table, figure and best config
    probe.json, probe-report.json, watch/           Table 1's numbers (a reproduction's psrl cell),
                                                    psrl_jax.probe's report, psrl_jax.watch's episodes
    tensorboard/agent-NNN/, wandb/                  the curves for TensorBoard and W&B (--log)
Text files are written to a temporary name in the folder and then renamed, so a reader never sees
half a file; a group's checkpoint is written in the order above, so that an interruption at any
moment leaves the previous one whole. In a run of several processes, process 0 writes all but the
checkpoints' arrays, which every process writes for its own agents.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np
import yaml

from psrl_jax import checkpoint
from psrl_jax.config import Config, ConfigError, make_config, to_dict


def _writes() -> bool:
    """Whether this process writes the shared files (process 0 of a multi-host run)."""
    return jax.process_index() == 0


def write_atomic(path: Path, write: Callable[[Path], None]) -> None:
    """write(temporary path in path's folder, with path's suffix), then rename it to `path`."""
    partial = path.with_name(f"{path.stem}.tmp{path.suffix}")
    write(partial)
    os.replace(partial, path)


def write_text(path: Path, text: str) -> None:
    write_atomic(path, lambda p: p.write_text(text))


def write_json(path: Path, data, indent: int | None = 1) -> None:
    write_text(path, json.dumps(data, indent=indent))


def unfinished(evals_done: int, num_evals: int) -> str:
    """"" for parameters read at the end of training, else a note of how far it had got."""
    return "" if evals_done == num_evals else f"after {evals_done} of {num_evals} evaluations: the run has not finished"


class GroupCheckpoint:
    """The checkpoints of one group of a run's agents: the latest is the one progress.json names."""

    def __init__(self, path: Path):
        self.path = path
        self._progress = path / "progress.json"

    def exists(self) -> bool:
        return self._progress.is_file()

    def evals_done(self) -> int:
        """Evaluations run at the latest checkpoint (0: none yet)."""
        return json.loads(self._progress.read_text())["evals_done"] if self.exists() else 0

    def _name(self, evals_done: int) -> str:
        return f"evals-{evals_done:04d}"

    def save(self, state, metrics: dict, evals_done: int) -> None:
        """Checkpoint the group after `evals_done` evaluations; metrics: name -> [agents, evals_done, ...].
        Raises checkpoint.WriteFailed when the state cannot be written."""
        self.path.mkdir(parents=True, exist_ok=True)
        name = self._name(evals_done)
        checkpoint.save(self.path / name, state)  # every process writes its own agents' arrays
        if not _writes():
            return
        np.savez(self.path / f"{name}.npz", **metrics)
        write_json(self._progress, {"evals_done": evals_done}, indent=None)
        for old in self.path.glob("evals-*"):  # earlier checkpoints of this group
            if not old.name.startswith(name):
                shutil.rmtree(old) if old.is_dir() else old.unlink()

    def load(self, like):
        """-> (state shaped as `like`, metrics, evals_done) of the latest checkpoint, or None if none."""
        if not self.exists():
            return None
        done = self.evals_done()
        with np.load(self.path / f"{self._name(done)}.npz") as data:
            metrics = {k: data[k] for k in data.files}
        return checkpoint.restore(self.path / self._name(done), like), metrics, done

    def load_part(self, part: str):
        """Only the TrainState entry `part` of the latest checkpoint (checkpoint.restore_part). A run
        still training may replace the checkpoint while it is read: then the new one is read."""
        for attempt in range(3):
            path = self.path / self._name(self.evals_done())
            try:
                return checkpoint.restore_part(path, part)
            except Exception:  # noqa: BLE001 - replaced meanwhile: read the new one
                if path.exists() or attempt == 2:
                    raise


class RunFolder:
    """The files of one training run (or sweep): see the module docstring."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.config_file = self.path / "config.yaml"
        self.spec_file = self.path / "run.json"
        self.metrics_file = self.path / "metrics.csv"
        self.summary_file = self.path / "summary.json"
        self.curves_file = self.path / "curves.png"
        self.checkpoints = self.path / "checkpoint"
        self.plan_file = self.checkpoints / "plan.json"
        self.sweep_file = self.path / "sweep.json"
        self.sweep_table_file = self.path / "sweep.csv"
        self.sweep_plot_file = self.path / "sweep.png"
        self.best_config_file = self.path / "best.yaml"
        self.probe_file = self.path / "probe.json"
        self.probe_report_file = self.path / "probe-report.json"
        self.watch_dir = self.path / "watch"
        self.tensorboard_dir = self.path / "tensorboard"
        self.wandb_dir = self.path / "wandb"

    def __repr__(self) -> str:
        return f"RunFolder({str(self.path)!r})"

    def listing(self, sweep: bool = False) -> str:
        """The names of what a finished run (or sweep) holds, for a line that says what was written."""
        files = [self.config_file, self.spec_file, self.metrics_file, self.summary_file, self.curves_file]
        if sweep:
            files.insert(2, self.sweep_file)
        names = [f.name for f in files] + [f"{self.checkpoints.name}/"]
        if sweep:
            names += [f.name for f in (self.sweep_table_file, self.sweep_plot_file, self.best_config_file)]
        return " ".join(names)

    # what the folder holds --------------------------------------------------------------------

    def holds_run(self) -> bool:
        """Whether a run was started here (its spec is written before it trains)."""
        return self.spec_file.is_file()

    def is_finished(self) -> bool:
        return self.summary_file.is_file()

    def status(self) -> str:
        """"finished", "resume" (a run started here: continue from its checkpoints) or "train"."""
        if self.is_finished():
            return "finished"
        return "resume" if self.holds_run() else "train"

    def has_checkpoint(self) -> bool:
        """Whether any group of the run has a whole checkpoint."""
        return any(self.checkpoints.glob("group-*/progress.json"))

    def refuse_existing(self, command: str) -> None:
        """ConfigError if a run was checkpointed here, naming `command`'s --resume."""
        if self.checkpoints.exists():
            raise ConfigError(f"{self.path} already holds a run; continue it with python -m {command} --resume "
                              f"{self.path}, or choose another --out")

    # the spec, the plan, the summary ------------------------------------------------------------

    def write_spec(self, config: Config, agents: list[dict], chunk: int | None) -> None:
        """What a resume needs: the resolved config and the agents (written before training)."""
        if not _writes():
            return
        self.path.mkdir(parents=True, exist_ok=True)
        write_text(self.config_file, yaml.safe_dump(to_dict(config), sort_keys=False))
        write_json(self.spec_file, {"agents": agents, "chunk": chunk})

    def load_spec(self) -> tuple[Config, list[dict], int | None]:
        """-> (config, agents, chunk) as write_spec wrote them; ConfigError if no run is here."""
        if not self.holds_run():
            raise ConfigError(f"{self.path} holds no run (no run.json)")
        spec = json.loads(self.spec_file.read_text())
        return make_config(config_file=self.config_file), spec["agents"], spec["chunk"]

    def read_config(self) -> dict:
        """The config as written (plain values, without the defaults of keys added since)."""
        return yaml.safe_load(self.config_file.read_text())

    def read_agents(self) -> list[dict]:
        return json.loads(self.spec_file.read_text())["agents"]

    def read_plan(self) -> int | None:
        """The agents per group that the run's checkpoints were made with (None: not planned yet)."""
        return json.loads(self.plan_file.read_text())["agents_per_group"] if self.plan_file.is_file() else None

    def write_plan(self, size: int) -> None:
        if _writes():
            self.plan_file.parent.mkdir(parents=True, exist_ok=True)
            write_json(self.plan_file, {"agents_per_group": size}, indent=None)

    def read_summary(self) -> dict:
        return json.loads(self.summary_file.read_text())

    def write_summary(self, info: dict) -> None:
        if _writes():
            write_json(self.summary_file, info)

    # checkpoints --------------------------------------------------------------------------------

    def group(self, g: int) -> GroupCheckpoint:
        return GroupCheckpoint(self.checkpoints / f"group-{g:03d}")

    def _agents_per_group(self) -> int | None:
        size = self.read_plan()
        return self.read_summary()["chunk"] if size is None and self.is_finished() else size

    def evals_done(self, agents) -> list[int]:
        """The evaluations each of `agents` (indices into run.json) had run at its group's latest
        checkpoint (a finished run's: all of them); 0 for an agent whose group has none yet."""
        size = self._agents_per_group()
        if size is None:
            return [0 for _ in agents]
        done = {g: self.group(g).evals_done() for g in {i // size for i in agents}}  # once a group
        return [done[i // size] for i in agents]

    def load_part(self, agents: list[int], part: str = "params"):
        """The parameters (or another TrainState entry, `part`) of `agents` (indices into run.json) from
        their groups' latest checkpoints, stacked on a leading [len(agents)] axis. Only that entry is
        read: the rest of a TrainState (DDQN's replay buffer) can be gigabytes per agent."""
        size = self._agents_per_group()
        groups = {g: self.group(g).load_part(part) for g in sorted({i // size for i in agents})}
        chosen = [jax.tree.map(lambda p: p[i % size], groups[i // size]) for i in agents]
        return jax.tree.map(lambda *x: jnp.stack(x), *chosen)

    def check_trained(self, agents: list[int]) -> tuple[Config, list[dict], list[int]]:
        """-> (config, run.json's agents, `evals_done` of each of them) of a run whose checkpoints hold
        `agents`; ConfigError naming what is missing or which agents exist otherwise. The run need not
        have finished: its agents are then read from their latest checkpoints."""
        if not self.holds_run():
            raise ConfigError(f"{self.path} holds no run (no run.json): give the --out folder of a train or "
                              "sweep run")
        config, spec, _ = self.load_spec()
        bad = [i for i in agents if not 0 <= i < len(spec)]
        if bad:
            raise ConfigError(f"no agent {', '.join(map(str, bad))} in {self.path}: it has agents 0 to "
                              f"{len(spec) - 1}")
        done = self.evals_done(range(len(spec)))
        missing = [i for i in agents if done[i] == 0]
        if missing or not any(done):
            which = f"of agent {', '.join(map(str, missing))} " if missing else ""
            raise ConfigError(f"{self.path} has no checkpoint {which}yet to read the parameters from: training "
                              "has not reached it")
        return config, spec, done

    # a sweep's and the probe's files ------------------------------------------------------------

    def write_sweep(self, grid: dict) -> None:
        if _writes():
            write_json(self.sweep_file, {"grid": grid})

    def holds_sweep(self) -> bool:
        return self.sweep_file.is_file()

    def read_sweep(self) -> dict:
        """The swept grid: key -> values."""
        return json.loads(self.sweep_file.read_text())["grid"]

    def holds_probe(self) -> bool:
        return self.probe_file.is_file()

    def read_probe(self) -> dict:
        return json.loads(self.probe_file.read_text())

    def write_probe(self, data: dict) -> None:
        if _writes():
            write_json(self.probe_file, data)


class ResultsFolder:
    """A reproduction's folder: a run folder per env and cell, and the files made from them."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.timing_file = self.path / "timing.json"
        self.figures = self.path / "figures"
        self.table1_csv = self.path / "table1.csv"
        self.table1_dims_csv = self.path / "table1_dims.csv"
        self.table1_md = self.path / "table1.md"
        self.report_file = self.path / "report.md"
        self.compile_cache = self.path / "xla-cache"

    def cell(self, env: str, cell: str) -> RunFolder:
        return RunFolder(self.path / env / cell)

    def has_env(self, env: str) -> bool:
        return (self.path / env).is_dir()

    def load_timing(self) -> dict:
        """timing.json ({"envs": {}} where there is none yet)."""
        return json.loads(self.timing_file.read_text()) if self.timing_file.is_file() else {"envs": {}}

    def save_timing(self, timing: dict) -> None:
        """timing.json, with each env's wall time in all: the sum of its cells' and its probe's."""
        if not _writes():
            return
        for entry in timing["envs"].values():
            entry["wall_s"] = sum(c.get("wall_s") or 0.0 for c in entry["cells"].values()) + entry.get("probe_s", 0.0)
        self.path.mkdir(parents=True, exist_ok=True)
        write_json(self.timing_file, timing)
