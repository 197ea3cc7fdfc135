"""A run's folder, and a reproduction's folder of run folders: the one module that knows their files'
names and formats. Every other module asks these classes.

    folder = RunFolder("runs/cartpole")
    config, agents, chunk = folder.load_spec()
    folder.status()                        # "finished", "resume" or "train"
    params = folder.load_part([0, 3])      # agents 0 and 3's parameters, from their last checkpoints

A run folder holds:
    config.yaml, run.json        the resolved config; the agents, the chunk, the version of psrl-jax
                                 and config.yaml's digest (what a resume needs)
    metrics.csv, summary.json, curves.png     every evaluation so far; the final table; learning curves
    lock.json                    while a process trains into the folder: its id and host (folder_lock.py)
    checkpoint/plan.json         agents per group
    checkpoint/group-NNN/        per group: evals-MMMM/ (the TrainState after MMMM evaluations),
                                 evals-MMMM.npz (the metrics so far), evals-MMMM.json (the files of
                                 evals-MMMM/ and their sizes), progress.json (which MMMM is whole)
    sweep.json, sweep.csv, sweep.png, best.yaml     a sweep's grid, table, figure and best config
    probe.json, probe-report.json, watch/           Table 1's numbers (a reproduction's psrl cell),
                                                    psrl_jax.probe's report, psrl_jax.watch's episodes
    tensorboard/agent-NNN/, wandb/                  the curves for TensorBoard and W&B (--log)
Every file is read through files.py: one that is missing, cut short, edited or of another version's
schema stops in one line (errors.BrokenFile) that names it and says what to do; for a checkpoint,
which one is whole and the --resume that continues from it. Files are written to a temporary name
in their folder and then renamed, so a reader never sees half a file; a group's checkpoint is
written in the order above, so that a kill at any instant leaves the previous one whole and named
by progress.json. In a run of several processes, process 0 writes all but the checkpoints' arrays,
which every process writes for its own agents, and holds the lock.
"""

from __future__ import annotations

import contextlib
import hashlib
import shutil
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import yaml

import psrl_jax
from psrl_jax import checkpoint
from psrl_jax.config import Config, ConfigError, HParams, load_yaml, make_config, to_dict
from psrl_jax.errors import BrokenFile
from psrl_jax.files import (Invalid, check, read, read_csv, read_json, read_npz, read_yaml, write_atomic, write_json,
                            write_text)
from psrl_jax.folder_lock import FolderLock

RESUME = "python -m psrl_jax.train --resume"  # continues a sweep too


def _writes() -> bool:
    """Whether this process writes the shared files (process 0 of a multi-host run)."""
    return jax.process_index() == 0


def unfinished(evals_done: int, num_evals: int) -> str:
    """"" for parameters read at the end of training, else a note of how far it had got."""
    return "" if evals_done == num_evals else f"after {evals_done} of {num_evals} evaluations: the run has not finished"


def digest(text: str) -> str:
    """config.yaml's digest in run.json, by which an edited or cut-short config.yaml is told."""
    return hashlib.sha256(text.encode()).hexdigest()


def _broken(path, problem: str, fix) -> BrokenFile:
    """errors.BrokenFile for `path`; fix: what to do, or a function that finds it out."""
    return BrokenFile(str(path), problem, fix() if callable(fix) else fix)


def _other_version(written: str | None) -> str:
    """A note where a run folder was written by another version of psrl-jax ("" for this one, or an
    old one that did not say)."""
    if written in (None, psrl_jax.__version__):
        return ""
    return f"the run was written by psrl-jax {written}, and this is {psrl_jax.__version__}: resume it with that version"


class GroupCheckpoint:
    """The checkpoints of one group of a run's agents: the latest is the one progress.json names.
    Reading one checks that its parts agree (progress.json, evals-MMMM.npz, the files listed in
    evals-MMMM.json) before orbax reads its arrays."""

    def __init__(self, path: Path):
        self.path = path
        self.run = path.parent.parent  # the run folder, for the --resume line of an error
        self._progress = path / "progress.json"

    def exists(self) -> bool:
        return self._progress.is_file()

    def _name(self, evals_done: int) -> str:
        return f"evals-{evals_done:04d}"

    def evals_done(self) -> int:
        """Evaluations run at the latest checkpoint (0: none yet)."""
        if not self.exists():
            return 0
        done = read_json(self._progress, {"evals_done": int}, self.advice)["evals_done"]
        if done < 1:
            raise _broken(self._progress, f"names evaluation {done}", self.advice)
        return done

    # what to do with a broken checkpoint -------------------------------------------------------

    def _whole(self, evals_done: int) -> bool:
        """Whether the checkpoint after `evals_done` evaluations has every part, whole."""
        try:
            self._metrics(evals_done, None, "")
            self._check_files(evals_done, "")
        except BrokenFile:
            return False
        return True

    def advice(self, broken: int | None = None) -> str:
        """What to do where this group's latest checkpoint (or the one of `broken` evaluations) cannot
        be read: name the last whole one and how to resume from it, or, with none, how to train the
        group's agents again."""
        found = sorted({int(p.name[6:10]) for p in self.path.glob("evals-[0-9][0-9][0-9][0-9].npz")} - {broken})
        whole = [m for m in found if self._whole(m)]
        if whole:
            m = whole[-1]
            return (f"the group's last whole checkpoint is {self.path / self._name(m)}: write "
                    f'{{"evals_done": {m}}} into {self._progress}, then {RESUME} {self.run}')
        return (f"no whole checkpoint of this group is left: delete {self.path}, then {RESUME} {self.run} "
                "trains its agents again from the start")

    # reading ------------------------------------------------------------------------------------

    def _fix(self, evals_done: int):
        """The advice for a broken checkpoint of `evals_done` evaluations, found when it is needed."""
        return lambda: self.advice(evals_done)

    def _metrics(self, evals_done: int, size: int | None, fix) -> dict:
        """evals-MMMM.npz, checked to hold `evals_done` evaluations of `size` agents (None: any)."""
        path = self.path / f"{self._name(evals_done)}.npz"
        if not path.is_file():
            raise _broken(path, f"is missing, though {self._progress.name} names evaluation {evals_done}", fix)
        metrics = read_npz(path, fix)
        for name, v in metrics.items():
            if v.ndim < 2 or v.shape[1] != evals_done or (size is not None and v.shape[0] != size):
                agents = "" if size is None else f" of {size} agents"
                raise _broken(path, f"holds {name} of shape {list(v.shape)}, not {evals_done} evaluations{agents} "
                              f"as {self._progress.name} says", fix)
        if "env_steps" not in metrics:
            raise _broken(path, "has no env_steps", fix)
        return metrics

    def _check_files(self, evals_done: int, fix) -> None:
        """BrokenFile where evals-MMMM/ is missing, or lacks a file that evals-MMMM.json lists or holds
        it at another size (a checkpoint written before these lists were kept is taken as it is)."""
        name = self._name(evals_done)
        listing = self.path / f"{name}.json"
        if not listing.is_file():
            if not (self.path / name).is_dir():
                raise _broken(self.path / name, f"is missing, though {self._progress.name} names it", fix)
            return
        listed = read_json(listing, {"files": {str: int}}, fix)["files"]
        damage = checkpoint.damage(self.path / name, listed)
        if damage:
            raise _broken(self.path / name, damage, fix)

    def latest(self, size: int, num_evals: int) -> tuple[int, dict] | None:
        """-> (evaluations done, metrics) of the latest checkpoint, its parts checked to agree with each
        other and with a run of `num_evals` evaluations in groups of `size`; None without one."""
        if not self.exists():
            return None
        done = self.evals_done()
        if done > num_evals:
            raise _broken(self._progress, f"names evaluation {done}, but the run has {num_evals}", self._fix(done))
        metrics = self._metrics(done, size, self._fix(done))
        self._check_files(done, self._fix(done))
        return done, metrics

    def load(self, like, num_evals: int):
        """-> (state shaped as `like`, metrics, evals_done) of the latest checkpoint, or None if none.
        BrokenFile for one whose parts are missing or disagree; checkpoint.Incompatible for one of
        another TrainState."""
        size = jax.tree.leaves(like)[0].shape[0]
        found = self.latest(size, num_evals)
        if found is None:
            return None
        done, metrics = found
        path = self.path / self._name(done)
        try:
            state = checkpoint.restore(path, like)
        except checkpoint.Incompatible:
            raise
        except Exception as e:  # noqa: BLE001 - orbax's many ways of saying a file is damaged
            raise _broken(path, f"cannot be read ({str(e).splitlines()[0][:200]})", self._fix(done)) from None
        return state, metrics, done

    def load_part(self, part: str):
        """Only the TrainState entry `part` of the latest checkpoint (checkpoint.restore_part). A run
        still training may replace the checkpoint while it is read: then the new one is read."""
        for attempt in range(3):
            done = self.evals_done()
            path = self.path / self._name(done)
            try:
                self._check_files(done, self._fix(done))
                return checkpoint.restore_part(path, part)
            except Exception as e:  # noqa: BLE001 - orbax's many ways of saying a file is damaged
                if attempt < 2 and self.evals_done() != done:  # replaced meanwhile: read the new one
                    continue
                if isinstance(e, BrokenFile):
                    raise
                raise _broken(path, f"cannot be read ({str(e).splitlines()[0][:200]})", self._fix(done)) from None

    # writing ------------------------------------------------------------------------------------

    def save(self, state, metrics: dict, evals_done: int) -> None:
        """Checkpoint the group after `evals_done` evaluations; metrics: name -> [agents, evals_done, ...].
        The state, then the metrics, then the list of the state's files, then progress.json: only then
        is it the latest, and only then are the earlier ones removed. Raises checkpoint.WriteFailed
        when the state cannot be written."""
        self.path.mkdir(parents=True, exist_ok=True)
        name = self._name(evals_done)
        checkpoint.save(self.path / name, state)  # every process writes its own agents' arrays
        if not _writes():
            return
        try:
            write_atomic(self.path / f"{name}.npz", lambda p: np.savez(p, **metrics))
            write_json(self.path / f"{name}.json", {"files": checkpoint.contents(self.path / name)}, indent=None)
            write_json(self._progress, {"evals_done": evals_done}, indent=None)
        except OSError as e:  # the earlier checkpoint is still the latest
            raise checkpoint.WriteFailed(f"could not write the checkpoint {self.path / name}: {e.strerror or e}") from None
        self.remove_others(evals_done)

    def remove_others(self, evals_done: int) -> None:
        """Remove every checkpoint of the group but that of `evals_done` evaluations: the earlier ones,
        and what a kill left of a write or of a removal."""
        keep = {f"{self._name(evals_done)}{suffix}" for suffix in ("", ".npz", ".json")}
        for old in self.path.glob("evals-*") if _writes() else ():
            if old.name not in keep:
                shutil.rmtree(old) if old.is_dir() else old.unlink()


class RunFolder:
    """The files of one training run (or sweep): see the module docstring."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.config_file = self.path / "config.yaml"
        self.spec_file = self.path / "run.json"
        self.metrics_file = self.path / "metrics.csv"
        self.summary_file = self.path / "summary.json"
        self.curves_file = self.path / "curves.png"
        self.lock_file = self.path / "lock.json"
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

    # what the folder holds, and who writes into it ----------------------------------------------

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

    def lock(self):
        """The folder's lock, held while a `with` block writes into it (folder_lock.FolderLock):
        errors.FolderInUse while another process holds it. Only process 0 of several takes it."""
        return FolderLock(self.lock_file, str(self.path)) if _writes() else contextlib.nullcontext()

    def refuse_existing(self, command: str) -> None:
        """ConfigError if a run was started here, naming `command`'s --resume (errors.FolderInUse
        while a process trains into it)."""
        if self.lock_file.exists():
            with self.lock():  # FolderInUse, or a stale lock taken over and given back
                pass
        if self.holds_run() or self.checkpoints.exists():
            raise ConfigError(f"{self.path} already holds a run; continue it with python -m {command} --resume "
                              f"{self.path}, or choose another --out")

    # the spec, the plan, the summary ------------------------------------------------------------

    def write_spec(self, config: Config, agents: list[dict], chunk: int | None) -> None:
        """What a resume needs: the resolved config and the agents (written before training), under the
        folder's lock. ConfigError where a run was started here meanwhile."""
        if not _writes():
            return
        self.path.mkdir(parents=True, exist_ok=True)
        with self.lock():
            if self.holds_run():
                raise ConfigError(f"{self.path} already holds a run, started meanwhile; continue it with {RESUME} "
                                  f"{self.path}, or choose another --out")
            text = yaml.safe_dump(to_dict(config), sort_keys=False)
            write_text(self.config_file, text)
            write_json(self.spec_file, {"agents": agents, "chunk": chunk, "version": psrl_jax.__version__,
                                        "config_sha256": digest(text)})

    def _spec(self) -> dict:
        """run.json, checked: its agents (each a seed and traced hyperparameters this version knows)
        and the chunk."""
        restart = "restore it from a copy, or start the run again with another --out"
        spec = read_json(self.spec_file, dict, restart)
        try:
            check(spec, {"agents": [{"seed": int}], "chunk": (int, None)})
            known = set(HParams.__dataclass_fields__)
            for i, agent in enumerate(spec["agents"]):
                unknown = sorted(set(agent) - known - {"seed"})
                if unknown:
                    raise Invalid(f"has agents[{i}].{unknown[0]}, which is no hyperparameter of psrl-jax "
                                  f"{psrl_jax.__version__}")
                check(agent, {str: float}, f"agents[{i}]")
            if not spec["agents"]:
                raise Invalid("lists no agents")
        except Invalid as e:
            raise _broken(self.spec_file, str(e), _other_version(spec.get("version")) or restart) from None
        return spec

    def _config(self, spec: dict) -> Config:
        """config.yaml, checked against run.json's digest of it (where it has one) and against this
        version's keys."""
        fix = _other_version(spec.get("version")) or "restore it from a copy, or start the run again with another --out"
        if "config_sha256" in spec:
            text = read(self.config_file, lambda p: p.read_text(), fix)
            if digest(text) != spec["config_sha256"]:
                raise BrokenFile(f"config file {str(self.config_file)!r}", "is not the config the run was started "
                                 f"with (cut short or edited: its digest is not {self.spec_file.name}'s)",
                                 "restore it; to train another config, start a new run with --config and another --out")
        values = load_yaml(self.config_file, fix)
        try:
            return make_config(overrides=values)
        except ConfigError as e:
            raise BrokenFile(f"config file {str(self.config_file)!r}", f"is not a valid config: {e}", fix) from None

    def load_spec(self) -> tuple[Config, list[dict], int | None]:
        """-> (config, agents, chunk) as write_spec wrote them; ConfigError if no run is here, and
        errors.BrokenFile for a run.json or config.yaml that is broken or of another version."""
        if not self.holds_run():
            raise ConfigError(f"{self.path} holds no run (no run.json)")
        spec = self._spec()
        return self._config(spec), spec["agents"], spec["chunk"]

    def read_config(self) -> dict:
        """The config as written (plain values, without the defaults of keys added since)."""
        return read_yaml(self.config_file, "restore it from a copy, or train this run again")

    def read_agents(self) -> list[dict]:
        return self._spec()["agents"]

    def _plan_fix(self) -> str:
        """What to do with a broken plan.json: its size is that of the groups' checkpoints."""
        for progress in sorted(self.checkpoints.glob("group-*/progress.json")):
            try:
                m = GroupCheckpoint(progress.parent).evals_done()
                size = len(read_npz(progress.parent / f"evals-{m:04d}.npz")["env_steps"])
            except BrokenFile:
                continue
            return f'write {{"agents_per_group": {size}}} into it (the groups its checkpoints hold), then {RESUME} {self.path}'
        return f"delete it, then {RESUME} {self.path}"

    def read_plan(self) -> int | None:
        """The agents per group that the run's checkpoints were made with (None: not planned yet)."""
        if not self.plan_file.is_file():
            return None
        size = read_json(self.plan_file, {"agents_per_group": int}, self._plan_fix)["agents_per_group"]
        if size < 1:
            raise _broken(self.plan_file, f"names groups of {size} agents", self._plan_fix)
        return size

    def write_plan(self, size: int) -> None:
        if _writes() and self.read_plan() != size:
            self.plan_file.parent.mkdir(parents=True, exist_ok=True)
            write_json(self.plan_file, {"agents_per_group": size}, indent=None)

    def read_summary(self) -> dict:
        return read_json(self.summary_file, {"chunk": int, "device": str},
                         f"delete it: {RESUME} {self.path} writes it again (without the training's timing)")

    def write_summary(self, info: dict) -> None:
        if _writes():
            write_json(self.summary_file, info)

    def read_metrics(self) -> list[dict]:
        """metrics.csv's rows (dicts of strings), each with at least an agent, seed, eval, env_steps,
        return and state_mse, all numbers."""
        return read_csv(self.metrics_file, ["agent", "seed", "eval", "env_steps", "return", "state_mse"],
                        f"delete it: {RESUME} {self.path} writes it again from the checkpoints")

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
            with self.lock():
                write_json(self.sweep_file, {"grid": grid})

    def holds_sweep(self) -> bool:
        return self.sweep_file.is_file()

    def read_sweep(self) -> dict:
        """The swept grid: key -> values."""
        return read_json(self.sweep_file, {"grid": {str: list}},
                         f"restore it from a copy, or continue the run without the sweep's table and figure: "
                         f"{RESUME} {self.path}")["grid"]

    def holds_probe(self) -> bool:
        return self.probe_file.is_file()

    def read_probe(self) -> dict:
        return read_json(self.probe_file, {"agents": [dict]},
                         "delete it: python -m psrl_jax.reproduce with the same --out probes the env again")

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
        self.unmarked = self.path / "unmarked"  # the grid again without the last-action marker: a ResultsFolder

    def cell(self, env: str, cell: str) -> RunFolder:
        return RunFolder(self.path / env / cell)

    def has_env(self, env: str) -> bool:
        return (self.path / env).is_dir()

    def load_timing(self) -> dict:
        """timing.json ({"envs": {}} where there is none yet)."""
        if not self.timing_file.is_file():
            return {"envs": {}}
        return read_json(self.timing_file, {"envs": {str: {"cells": {str: dict}}}},
                         "delete it: the cells are kept, and the command run again writes it anew (without "
                         "the times of the cells trained before)")

    def save_timing(self, timing: dict) -> None:
        """timing.json, with each env's wall time in all: the sum of its cells', its probe's and its explanation's."""
        if not _writes():
            return
        for entry in timing["envs"].values():
            entry["wall_s"] = (sum(c.get("wall_s") or 0.0 for c in entry["cells"].values())
                               + entry.get("probe_s", 0.0) + entry.get("explain_s", 0.0))
        self.path.mkdir(parents=True, exist_ok=True)
        write_json(self.timing_file, timing)
