"""A run's readable outputs: metrics.csv, summary.json and curves.png, written by `RunFolderWriter`,
the observer that `runner.run_agents` adds for a run with a folder; and the summary table.

metrics.csv and curves.png are written at every checkpoint with the evaluations so far, so a long or
interrupted run can be looked at before it ends; summary.json at the end.
"""

from __future__ import annotations

import csv
import re
from collections import defaultdict
from pathlib import Path

import jax
import numpy as np

from psrl_jax import plots
from psrl_jax.agents import hparam_names, point_label
from psrl_jax.config import Config
from psrl_jax.observers import Observer, RunResult
from psrl_jax.run_folder import RunFolder, write_atomic

TIMING = ("compile_s", "run_s", "env_steps_per_s", "checkpoint_s", "device")  # summary.json's timing keys


def write_csv(rows: list[dict], fields: list[str], path: Path) -> None:
    """One CSV row per dict of `rows`, columns `fields` (written whole or not at all: files.write_atomic)."""
    def write(partial):
        with open(partial, "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=fields)
            w.writeheader()
            w.writerows(rows)

    write_atomic(Path(path), write)


def dimension_key(name: str) -> str:
    """A state dimension's name as a column or tag: "tip - target x" -> "tip_target_x"."""
    return re.sub(r"[^0-9A-Za-z]+", "_", name)


def curve_scores(returns, state_mse) -> dict[str, float]:
    """One agent's evaluations, f[E] each in order -> final_return (the last evaluation's), auc (the mean
    of its evaluation returns) and final_state_mse (raw units; NaN for methods without a state predictor)."""
    return {"final_return": float(returns[-1]), "auc": float(np.mean(returns)), "final_state_mse": float(state_mse[-1])}


def agent_scores(result: RunResult, i: int) -> dict[str, float]:
    """Agent i's curve_scores."""
    return curve_scores(result.metrics["return"][i], result.metrics["state_mse"][i])


def summarise(result: RunResult) -> list[dict]:
    """Final return and state MSE per grid point (k, beta, ...): mean and std over seeds."""
    names = hparam_names(result.agents)
    groups = defaultdict(list)
    for i, a in enumerate(result.agents):
        groups[tuple(a[n] for n in names)].append(i)
    rows = []
    m = result.metrics
    for point, idx in groups.items():
        ret, mse = m["return"][idx, -1], m["state_mse"][idx, -1]
        rows.append({**dict(zip(names, point)), "seeds": len(idx),
                     "return_mean": float(np.mean(ret)), "return_std": float(np.std(ret)),
                     "state_mse_mean": float(np.mean(mse)), "state_mse_std": float(np.std(mse)),
                     "state_mse_dims_mean": np.mean(m["state_mse_dims"][idx, -1], 0).tolist()})
    return rows


def format_summary(config: Config, result: RunResult, summary: list[dict]) -> str:
    """The run's timing, then a row per grid point: final return and state MSE, mean +- std over seeds."""
    names = hparam_names(result.agents)
    lines = [f"\n{config.env} / {config.method} / {config.algo}: {len(result.agents)} agents, "
             f"{result.env_steps_per_agent:,} env steps each; compile {result.compile_s:.1f} s, "
             f"run {result.run_s:.1f} s, {result.env_steps_per_s:,.0f} env steps/s summed",
             "".join(f" {'K' if n == 'k' else n:>{max(5, len(n))}}" for n in names)
             + f" {'seeds':>5}  {'final return':>20}  {'state MSE (raw)':>22}"]
    for r in summary:
        lines.append("".join(f" {r[n]:>{max(5, len(n))}g}" for n in names)
                     + f" {r['seeds']:>5}  {r['return_mean']:>10.1f} +- {r['return_std']:<7.1f}"
                     f"  {r['state_mse_mean']:>10.4g} +- {r['state_mse_std']:<9.3g}")
    return "\n".join(lines)


def write_metrics(folder: RunFolder, config: Config, agents: list[dict], groups: list[dict]) -> None:
    """metrics.csv: a row per agent and evaluation. groups: metrics name -> [agents, evaluations, ...]
    of consecutive groups of `agents` from the first (later ones may have fewer evaluations, or be
    missing, in a run not yet finished)."""
    scalar = [k for k, v in groups[0].items() if v.ndim == 2 and k != "env_steps"]
    state_names = config.make_env(pixels=False).state_names
    dims = [f"state_mse_{dimension_key(d)}" for d in state_names]
    names = hparam_names(agents)

    def write(path):
        with open(path, "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["agent", "seed", *names, "eval", "env_steps", *scalar, *dims])
            rows = ((m, j) for m in groups for j in range(len(m["env_steps"])))  # agent i is row j of its group
            for i, (m, j) in enumerate(rows):
                a = agents[i]
                for e in range(m["env_steps"].shape[1]):
                    w.writerow([i, a["seed"], *[a[n] for n in names], e, int(m["env_steps"][j, e]),
                                *[f"{m[k][j, e]:.6g}" for k in scalar],
                                *[f"{v:.6g}" for v in m["state_mse_dims"][j, e]]])

    write_atomic(folder.metrics_file, write)


def write_curves(folder: RunFolder, config: Config, agents: list[dict], groups: list[dict]) -> None:
    """curves.png: return and state MSE against env steps per grid point (mean, spread over seeds).
    groups as for write_metrics. Of a run not yet finished it draws the groups with the most
    evaluations: the groups done while a later one trains (its agents join when it is done), else
    the first so far."""
    evals = max(g["env_steps"].shape[1] for g in groups)
    drawn = [g for g in groups if g["env_steps"].shape[1] == evals]  # the first groups: all but a last one begun
    m = {k: np.concatenate([g[k] for g in drawn]) for k in ("env_steps", "return", "state_mse")}
    names = hparam_names(agents)
    points = defaultdict(list)
    for i, a in enumerate(agents[: len(m["env_steps"])]):
        points[point_label({n: a[n] for n in names})].append(i)
    curves = {name: {"env_steps": m["env_steps"][idx[0]], "return": m["return"][idx], "state_mse": m["state_mse"][idx]}
              for name, idx in points.items()}
    title = f"{config.env}: {config.method} ({config.algo})"
    write_atomic(folder.curves_file, lambda path: plots.learning_curves(curves, path, title))


def summary_info(config: Config, result: RunResult, summary: list[dict]) -> dict:
    """summary.json's contents: timing, device, agents, state names and the summary table."""
    info = {"compile_s": result.compile_s, "run_s": result.run_s, "env_steps_per_agent": result.env_steps_per_agent,
            "env_steps_per_s": result.env_steps_per_s, "checkpoint_s": result.checkpoint_s, "groups": result.groups,
            "chunk": result.group_size}
    info.update(device=jax.devices()[0].device_kind, agents=len(result.agents),
                state_names=list(config.make_env(pixels=False).state_names), summary=summary)
    return info


class RunFolderWriter(Observer):
    """Writes a run's metrics.csv and curves.png at each checkpoint, and summary.json (and the two,
    where no checkpoint of this call covered the whole run) at the end. Only process 0 writes."""

    def __init__(self, folder: RunFolder, config: Config, agents: list[dict]):
        self.folder, self.config, self.agents = folder, config, agents
        self._whole = False  # whether the last write covered every evaluation of every agent

    def _write(self, groups: list[dict]) -> None:
        write_metrics(self.folder, self.config, self.agents, groups)
        write_curves(self.folder, self.config, self.agents, groups)
        self._whole = (sum(len(g["env_steps"]) for g in groups) == len(self.agents)
                       and groups[-1]["env_steps"].shape[1] == self.config.num_evals)

    def on_checkpoint(self, group, evals_done, metrics):
        if jax.process_index() == 0:
            self._write(metrics)

    def on_done(self, result):
        if jax.process_index() != 0:
            return
        reopened = result.steps_run == 0 and self.folder.is_finished()  # a finished run opened again: keep its timing
        kept = self.folder.read_summary() if reopened else {}  # read first: a broken one stops before any write
        if not self._whole:
            self._write([result.metrics])
        info = summary_info(self.config, result, summarise(result))
        info.update({k: v for k, v in kept.items() if k in TIMING})
        self.folder.write_summary(info)
