"""The paper's Figures 2-5 from a reproduction's curves: a row per env, return against env steps."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from psrl_jax import plots
from psrl_jax.experiment import FRACS, KS, TITLES, asym_label
from psrl_jax.run_folder import ResultsFolder

FIGURES = ((2, "main", "ddqn", "fig2_ddqn.png"), (3, "main", "ppo", "fig3_ppo.png"),
           (4, "ablations", "ddqn", "fig4_ablations_ddqn.png"), (5, "ablations", "ppo", "fig5_ablations_ppo.png"))


def figure_columns(figure: str, algo: str) -> list[tuple[str, list[str]]]:
    """The panels of one row (an env) of a figure: (title, method labels)."""
    psrl, e2e = [f"PSRL-{k}" for k in KS], [f"E2E-({k}+n)" for k in KS]
    if figure == "main":
        return [("PSRL-0 and the baselines", ["true-state", "E2E", "E2E-(0+n)", asym_label(algo), "PSRL-0"]),
                ("PSRL-K", psrl), ("E2E-(K+n) beside PSRL-K", [x for pair in zip(psrl, e2e) for x in pair])]
    return [(f"{100 * f:g}% pretrained", ["PSRL-0", f"repr-first {100 * f:g}%", f"policy-first {100 * f:g}%"])
            for f in FRACS]


def style(label: str) -> dict:
    """One colour per method in every panel; E2E-(K+n) dashed in the colour family of its K."""
    if label.startswith(("PSRL-", "E2E-(")):
        k = KS.index(int(label.split("-")[1].strip("(").split("+")[0]))
        cmap = plt.cm.Blues if label.startswith("PSRL") else plt.cm.Reds
        return {"color": cmap(0.95 - 0.17 * k), "linestyle": "-" if label.startswith("PSRL") else "--"}
    colours = {"true-state": "black", "E2E": "tab:orange", "ADQN": "tab:purple", "APPO": "tab:purple"}
    if label in colours:
        return {"color": colours[label], "linestyle": "-"}
    return {"color": "tab:green" if label.startswith("repr") else "tab:brown", "linestyle": "-"}


def plot_figure(rows: list[dict], figure: str, path: Path, title: str) -> Path:
    """A paper figure: one row per env (read_env's data), its columns from figure_columns;
    return against env steps, mean over seeds and a band of +- one std (policy-first's pi~ on s dotted)."""
    fig, axes = plt.subplots(len(rows), 3, figsize=(13, 3.2 * len(rows)), squeeze=False)
    for data, row in zip(rows, axes):
        for ax, (panel, labels) in zip(row, figure_columns(figure, data["algo"])):
            drawn = [lab for lab in labels if lab in data["curves"]]
            for lab in drawn:
                c = data["curves"][lab]
                mean, std = c["return"].mean(0), c["return"].std(0)
                ax.plot(c["env_steps"], mean, label=lab, **style(lab))
                ax.fill_between(c["env_steps"], mean - std, mean + std, alpha=0.15, color=style(lab)["color"])
                if c.get("return_on_s") is not None:  # policy-first's pi~ on s, beside its return from pixels
                    ax.plot(c["env_steps"], c["return_on_s"].mean(0), label=f"{lab}, pi~ on s",
                            **{**style(lab), "linestyle": ":"})
            if not drawn:
                ax.text(0.5, 0.5, "not run", ha="center", va="center", transform=ax.transAxes)
            ax.set_title(f"{TITLES[data['env']]}: {panel}", fontsize=9)
            ax.set_xlabel("env steps per agent", fontsize=8)
            ax.set_ylabel("return", fontsize=8)
            ax.tick_params(labelsize=7)
            ax.grid(alpha=0.3)
            if drawn:
                ax.legend(fontsize=6, ncol=2 if len(drawn) > 5 else 1)
    fig.suptitle(title)
    return plots.save(fig, path)


def write_figures(data: dict[str, dict], results: ResultsFolder) -> list[Path]:
    """Figures 2-5 for the envs that ran, DDQN envs in 2 and 4, PPO envs in 3 and 5 (a figure
    none of whose envs ran is not written)."""
    results.figures.mkdir(parents=True, exist_ok=True)
    written = []
    for number, figure, algo, name in FIGURES:
        rows = [d for d in data.values() if d["algo"] == algo]
        if not rows:
            continue
        seeds = max(len(c["seeds"]) for d in rows for c in d["curves"].values())
        what = "PSRL-K and the baselines" if figure == "main" else "PSRL-0, representation-first and policy-first"
        title = f"Figure {number}: {algo.upper()} envs, {what}; mean +- std over {seeds} seeds"
        written.append(plot_figure(rows, figure, results.figures / name, title))
    return written
