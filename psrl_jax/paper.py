"""The paper's experiments as data, and its outputs made from a grid's files.

The grid (envs, cells, K, pretraining fractions), the paper's Table 1 and its claims env by env;
from the cell folders under a results folder (`psrl_jax.reproduce` writes them), Figures 2-5,
Table 1 (CSV and Markdown) and report.md, which sets each claim beside our numbers with a
verdict computed from them (`write_results`).
"""

from __future__ import annotations

import csv
import json
from collections import defaultdict
from pathlib import Path
from typing import NamedTuple

import matplotlib
import numpy as np
import yaml

import envs
from psrl_jax import plots, train
from psrl_jax.config import DEFAULT_ALGO

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

ENVS = ("acrobot", "cartpole", "mountaincar", "pendulum", "cartpole-continuous", "reacher")  # Figures 2, 3 order
TITLES = {"acrobot": "Acrobot", "cartpole": "CartPole", "mountaincar": "Mountain Car", "pendulum": "Pendulum",
          "cartpole-continuous": "Continuous CartPole", "reacher": "Reacher"}
CELLS = ("true-state", "e2e", "adqn", "appo", "psrl", "repr-first", "policy-first")  # folder names; tables' order
KS = (0, 1, 2, 4)
FRACS = (0.5, 0.25, 0.1)
PROBE_EPISODES = 32  # episodes per agent to fit the probe on, and as many held out to score it
# Paper Table 1, test MSE of PSRL-0 and of E2E (mean, std), in the order of its rows.
PAPER_TABLE1 = {"acrobot": ((0.78, 0.27), (16260, 7435)), "mountaincar": ((0.0003, 0.0001), (337, 37)),
                "cartpole": ((0.20, 0.005), (56, 5.6)), "reacher": ((0.30, 0.13), (0.88, 0.13)),
                "cartpole-continuous": ((0.05, 0.001), (805, 146)), "pendulum": ((1.04, 0.18), (134, 21))}
FIGURES = ((2, "main", "ddqn", "fig2_ddqn.png"), (3, "main", "ppo", "fig3_ppo.png"),
           (4, "ablations", "ddqn", "fig4_ablations_ddqn.png"), (5, "ablations", "ppo", "fig5_ablations_ppo.png"))
SOLVED = {"acrobot": -100.0, "cartpole": 475.0}  # Gym's reward thresholds of Acrobot-v1 and CartPole-v1


# Reading a grid back ----------------------------------------------------------------------


def load_timing(out: Path) -> dict:
    """A results folder's timing.json ({"envs": {}} where there is none yet)."""
    path = out / "timing.json"
    return json.loads(path.read_text()) if path.is_file() else {"envs": {}}


def method_label(cell: str, agent: dict) -> str:
    """The paper's name of a cell's agent: PSRL-K / E2E-(K+n) in the psrl cell (by beta),
    "repr-first 50%" for the two-stage methods, else E2E, ADQN, APPO, true-state."""
    if cell == "psrl":
        k = int(float(agent["k"]))
        return f"PSRL-{k}" if float(agent["beta"]) > 0 else f"E2E-({k}+n)"
    if cell in ("repr-first", "policy-first"):
        return f"{cell} {100 * float(agent['pretrain_frac']):g}%"
    return {"true-state": "true-state", "e2e": "E2E", "adqn": "ADQN", "appo": "APPO"}[cell]


def read_cell(folder: Path) -> dict[str, dict]:
    """A finished cell's learning curves from its metrics.csv, by method label:
    label -> {"seeds": [S], "env_steps": f64[E], "return": f64[S, E], "state_mse": f64[S, E]}."""
    by_agent = defaultdict(list)
    with open(folder / "metrics.csv", newline="") as f:
        for row in csv.DictReader(f):
            by_agent[int(row["agent"])].append(row)
    curves = {}
    for _, rows in sorted(by_agent.items()):
        rows.sort(key=lambda r: int(r["eval"]))
        c = curves.setdefault(method_label(folder.name, rows[0]), {"seeds": [], "return": [], "state_mse": []})
        c["seeds"].append(int(rows[0]["seed"]))
        c["env_steps"] = np.array([float(r["env_steps"]) for r in rows])
        c["return"].append([float(r["return"]) for r in rows])
        c["state_mse"].append([float(r["state_mse"]) for r in rows])
    return {name: {**c, "return": np.array(c["return"]), "state_mse": np.array(c["state_mse"])}
            for name, c in curves.items()}


def read_env(env_dir: Path) -> dict:
    """Everything written for one env: {"env", "algo", "total_steps", "device", "curves": label ->
    read_cell's curve (finished cells only), "probe": probe.json's rows or None}."""
    done = [env_dir / c for c in CELLS if (env_dir / c / "summary.json").is_file()]
    data = {"env": env_dir.name, "curves": {}, "probe": None, "algo": None, "total_steps": None, "device": None}
    for folder in done:
        data["curves"].update(read_cell(folder))
        config = yaml.safe_load((folder / "config.yaml").read_text())
        data["algo"], data["total_steps"] = config["algo"], config["total_steps"]
        data["device"] = json.loads((folder / "summary.json").read_text())["device"]
    if (env_dir / "psrl" / "probe.json").is_file():
        data["probe"] = json.loads((env_dir / "psrl" / "probe.json").read_text())["agents"]
    return data


# Figures 2-5 -------------------------------------------------------------------------------


def asym_label(algo: str) -> str:
    return "ADQN" if algo == "ddqn" else "APPO"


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
    return against env steps, mean over seeds and a band of +- one std."""
    fig, axes = plt.subplots(len(rows), 3, figsize=(13, 3.2 * len(rows)), squeeze=False)
    for data, row in zip(rows, axes):
        for ax, (panel, labels) in zip(row, figure_columns(figure, data["algo"])):
            drawn = [lab for lab in labels if lab in data["curves"]]
            for lab in drawn:
                c = data["curves"][lab]
                mean, std = c["return"].mean(0), c["return"].std(0)
                ax.plot(c["env_steps"], mean, label=lab, **style(lab))
                ax.fill_between(c["env_steps"], mean - std, mean + std, alpha=0.15, color=style(lab)["color"])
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


def write_figures(data: dict[str, dict], out: Path) -> list[Path]:
    """Figures 2-5 for the envs that ran, DDQN envs in 2 and 4, PPO envs in 3 and 5 (a figure
    none of whose envs ran is not written)."""
    (out / "figures").mkdir(parents=True, exist_ok=True)
    written = []
    for number, figure, algo, name in FIGURES:
        rows = [d for d in data.values() if d["algo"] == algo]
        if not rows:
            continue
        seeds = max(len(c["seeds"]) for d in rows for c in d["curves"].values())
        what = "PSRL-K and the baselines" if figure == "main" else "PSRL-0, representation-first and policy-first"
        title = f"Figure {number}: {algo.upper()} envs, {what}; mean +- std over {seeds} seeds"
        written.append(plot_figure(rows, figure, out / "figures" / name, title))
    return written


# Table 1 -----------------------------------------------------------------------------------

# (column, its header, the probe.json key, whether the PSRL-0 agent's (else E2E-(0+n)'s))
TABLE1_COLUMNS = [("psrl0", "PSRL-0", "raw_mse", True), ("e2e_raw", "E2E-(0+n), raw as the paper", "raw_mse", False),
                  ("e2e_probe", "E2E-(0+n), linear probe", "probe_mse", False),
                  ("e2e_probe_on_psrl0", "E2E-(0+n), linear probe on PSRL-0's episodes", "on_psrl0_probe_mse", False),
                  ("psrl0_probe", "PSRL-0, linear probe", "probe_mse", True),
                  ("psrl0_var", "variance of s, PSRL-0's episodes", "state_var", True),
                  ("e2e_var", "variance of s, E2E's episodes", "state_var", False)]


def table1_values(data: dict) -> dict[str, np.ndarray]:
    """Per-seed test MSEs (and variances of s) of one env from its probe rows: column name -> f64[S]
    (NaN where a probe.json predates the key)."""
    rows = data["probe"] or []
    return {name: np.array([r.get(key, np.nan) for r in rows if (r["beta"] > 0) == supervised and r["k"] == 0])
            for name, _, key, supervised in TABLE1_COLUMNS}


def table1(data: dict[str, dict]) -> list[dict]:
    """Rows of Table 1, in the paper's order, for the envs whose psrl cell was probed."""
    rows = []
    for env in PAPER_TABLE1:
        if env not in data or not data[env]["probe"]:
            continue
        values = table1_values(data[env])
        (p_mean, p_std), (e_mean, e_std) = PAPER_TABLE1[env]
        row = {"env": env, "n": envs.make(env, pixels=False).state_size, "seeds": len(values["psrl0"])}
        for name, v in values.items():
            row.update({f"{name}_mean": float(v.mean()), f"{name}_std": float(v.std())})
        rows.append({**row, "paper_psrl0_mean": p_mean, "paper_psrl0_std": p_std,
                     "paper_e2e_mean": e_mean, "paper_e2e_std": e_std})
    return rows


DIMENSION_SCORES = [("raw_mse", "MSE"), ("state_var", "variance of s"), ("explained", "explained (1 - MSE / var)"),
                    ("corr", "correlation of g with s")]


def table1_dims(data: dict[str, dict]) -> list[dict]:
    """PSRL-0's g per dimension of s on its held-out episodes (probe.dimension_scores), mean and
    std over seeds: one row per env and dimension, for the envs whose probe.json records them."""
    rows = []
    for env in PAPER_TABLE1:
        agents = [r for r in (data.get(env, {}).get("probe") or [])
                  if r["beta"] > 0 and r["k"] == 0 and "explained_dims" in r]
        for j, name in enumerate(envs.make(env, pixels=False).state_names if agents else ()):
            row = {"env": env, "dimension": name, "seeds": len(agents)}
            for key, _ in DIMENSION_SCORES:
                v = np.array([a[f"{key}_dims"][j] for a in agents])
                row.update({f"{key}_mean": float(v.mean()), f"{key}_std": float(v.std())})
            rows.append(row)
    return rows


def pm(mean: float, std: float, digits: int = 3) -> str:
    return f"{mean:.{digits}g} +- {std:.{digits}g}"


def table1_markdown(rows: list[dict]) -> str:
    headers = ["Environment", "n", "seeds", *(h for _, h, *_ in TABLE1_COLUMNS), "paper PSRL-0", "paper E2E"]
    head = "| " + " | ".join(headers) + " |\n|" + " --- |" * len(headers) + "\n"
    body = "".join(
        f"| {TITLES[r['env']]} | {r['n']} | {r['seeds']} | "
        + " | ".join(pm(r[f"{c}_mean"], r[f"{c}_std"]) if np.isfinite(r[f"{c}_mean"]) else "-"
                     for c, *_ in TABLE1_COLUMNS)
        + f" | {pm(r['paper_psrl0_mean'], r['paper_psrl0_std'])} | {pm(r['paper_e2e_mean'], r['paper_e2e_std'])} |\n"
        for r in rows)
    return head + body


def table1_dims_markdown(rows: list[dict]) -> str:
    headers = ["Environment", "dimension", "seeds", *(h for _, h in DIMENSION_SCORES)]
    head = "| " + " | ".join(headers) + " |\n|" + " --- |" * len(headers) + "\n"
    return head + "".join(f"| {TITLES[r['env']]} | {r['dimension']} | {r['seeds']} | "
                          + " | ".join(pm(r[f"{k}_mean"], r[f"{k}_std"]) for k, _ in DIMENSION_SCORES) + " |\n"
                          for r in rows)


def write_table1(rows: list[dict], dims: list[dict], out: Path) -> None:
    """table1.csv, table1_dims.csv (`table1_dims`' rows) and table1.md, which holds both."""
    fields = ["env", "n", "seeds"] + [f"{c}_{s}" for c, *_ in TABLE1_COLUMNS for s in ("mean", "std")] + \
        ["paper_psrl0_mean", "paper_psrl0_std", "paper_e2e_mean", "paper_e2e_std"]
    train.write_csv(rows, fields, out / "table1.csv")
    train.write_csv(dims, ["env", "dimension", "seeds"] + [f"{k}_{s}" for k, _ in DIMENSION_SCORES for s in ("mean", "std")],
                    out / "table1_dims.csv")
    per_dimension = ("\n## PSRL-0's g per dimension of s\n\nThe same held-out episodes of each PSRL-0 agent, "
                     "scored per dimension of s (raw units), mean +- std over seeds. 'explained' is 1 - MSE / "
                     "variance of s: 1 for a perfect g, 0 for one no better than guessing the mean state, below 0 "
                     "for one worse (a biased g can track s and still score below 0); the correlation is 1 for a g "
                     "off by an affine map only. Envs whose probe.json predates these scores are left out.\n\n"
                     + table1_dims_markdown(dims)) if dims else ""
    (out / "table1.md").write_text(
        "# Table 1: test MSE of g(o) against s (raw units)\n\n" + table1_markdown(rows)
        + f"\nMean +- std over seeds. Each agent rolls out {PROBE_EPISODES} held-out episodes with its own policy "
        "(greedy for DDQN, the mean action for PPO); every number is the MSE over all their steps and state "
        "dimensions. PSRL-0 is the psrl cell's K = 0 agent; E2E-(0+n) its beta = 0 agent, whose n-dim g is "
        "trained by RL alone: 'raw' reads it as the state as the paper does, the linear probe (least squares "
        f"with a bias from g to s) is fitted on another {PROBE_EPISODES} episodes of the same agent. The variance "
        "of s on an agent's held-out episodes (mean over dimensions) is the MSE of always guessing the mean "
        "state: agents whose policies differ see states of different spread, so their MSEs compare only beside "
        "it. 'On PSRL-0's episodes' fits and scores the E2E-(0+n) probe on the episodes of the PSRL-0 agent of "
        "the same seed instead, where both are scored on the same states. '-': not recorded by this run. The "
        "paper's E2E column is its 'E2E' embedding of dimension n.\n" + per_dimension)


# The report --------------------------------------------------------------------------------


class Claim(NamedTuple):
    text: str  # the paper's words
    checks: list  # (relation, a, b): relation of method labels (or a number) that the claim needs
    any_of: bool = False  # one check suffices (else all must hold)


def compare(x: np.ndarray, y: np.ndarray) -> int:
    """+1 if mean(x) exceeds mean(y) by more than two standard errors (Welch, over seeds), -1 if
    it falls short by more, 0 (comparable) otherwise."""
    se = np.sqrt(sum(np.var(v, ddof=1) / len(v) if len(v) > 1 else 0.0 for v in (x, y)))
    diff = np.mean(x) - np.mean(y)
    return int(diff > 2 * se) - int(diff < -2 * se)


def paper_claims(env: str, algo: str) -> dict[str, list[Claim]]:
    """The paper's claims about `env` (its Results section and Table 1), by report section."""
    asym = asym_label(algo)
    e2es = [("better", "PSRL-0", "E2E"), ("better", "PSRL-0", "E2E-(0+n)")]
    no_gain_k = [("not_better", f"PSRL-{k}", "PSRL-0") for k in KS[1:]]
    pre = {m: [f"{m} {100 * f:g}%" for f in FRACS] for m in ("repr-first", "policy-first")}
    beats_repr_first, beats_policy_first = ([("better", "PSRL-0", p) for p in pre[m]]
                                            for m in ("repr-first", "policy-first"))
    main = {
        "acrobot": [
            Claim("PSRL is essentially as effective as learning in its fully observable counterpart",
                  [("not_better", "true-state", "PSRL-0")]),
            Claim("both variants of end-to-end learning [learn] considerably slower", e2es),
            Claim(f"{asym} significantly outperforms E2E approaches",
                  [("better", asym, "E2E"), ("better", asym, "E2E-(0+n)")]),
            Claim("but remains clearly below PSRL", [("better", "PSRL-0", asym)]),
            Claim("there appears to be little advantage to PSRL-K for K>0", no_gain_k),
            Claim("PSRL-0 solves Acrobot-v1 (Gym's threshold, mean final return >= -100)",
                  [("solves", "PSRL-0", SOLVED["acrobot"])])],
        "cartpole": [
            Claim("PSRL again exhibits a clear advantage over end-to-end approaches as well as asymmetric DQN",
                  [*e2es, ("better", "PSRL-0", asym)]),
            Claim("in this domain there is a clear advantage in the knowledge of true state",
                  [("better", "true-state", "PSRL-0")]),
            Claim("there appears to be little advantage to PSRL-K for K>0", no_gain_k),
            Claim("PSRL-0 solves CartPole-v1 (Gym's threshold, mean final return >= 475)",
                  [("solves", "PSRL-0", SOLVED["cartpole"])])],
        "mountaincar": [
            Claim("end-to-end performs extremely well, essentially no different from using the true state",
                  [("comparable", "E2E", "true-state")]),
            Claim("PSRL-0 is tangibly worse", [("better", "E2E", "PSRL-0")]),
            Claim("but in this case PSRL-2 performs better", [("better", "PSRL-2", "PSRL-0")])],
        "pendulum": [
            Claim("both asymmetric actor-critic and PSRL outperform end-to-end approaches by a large margin",
                  [("better", asym, "E2E"), ("better", asym, "E2E-(0+n)"), *e2es]),
            Claim("although [they] learn tangibly slower than true-state PPO",
                  [("better", "true-state", "PSRL-0"), ("better", "true-state", asym)]),
            Claim("PSRL-0 learns somewhat faster than asymmetric actor-critic", [("better", "PSRL-0", asym)]),
            Claim("PSRL-0 performance is comparable to PSRL-K for several values of K", no_gain_k)],
        "cartpole-continuous": [
            Claim("asymmetric actor critic no longer outperforms one of the end-to-end baselines",
                  [("not_better", asym, "E2E"), ("not_better", asym, "E2E-(0+n)")], any_of=True),
            Claim("PSRL, however, maintains an advantage over both", e2es),
            Claim("PSRL-0 performance is comparable to PSRL-K for several values of K", no_gain_k)],
        "reacher": [
            Claim("PSRL and APPO are both comparable", [("comparable", "PSRL-0", asym)]),
            Claim("and actually learn somewhat faster than the approach which knows the true state",
                  [("better", "PSRL-0", "true-state"), ("better", asym, "true-state")]),
            Claim("whereas end-to-end approaches are considerably worse", e2es)],
    }[env]
    if DEFAULT_ALGO[env] == "ddqn":  # the paper's setting of the env, whatever algo ran
        ablations = [Claim("the joint representation and policy training in PSRL appears uniformly more "
                           "advantageous than [representation first] in the DQN setting", beats_repr_first),
                     Claim("... and than [policy first]", beats_policy_first)]
    else:
        ablations = [{
            "pendulum": Claim("neither the representation first nor the policy first baselines are as effective "
                              "as PSRL in the majority of cases (Pendulum is not among the exceptions)",
                              beats_repr_first),
            "cartpole-continuous": Claim("representation first is effective in Continuous Cart Pole ..., actually "
                                         "outperforming [PSRL] under one configuration",
                                         [("better", p, "PSRL-0") for p in pre["repr-first"]], any_of=True),
            "reacher": Claim("representation first is ... indistinguishable from PSRL in [Reacher]",
                             [("comparable", p, "PSRL-0") for p in pre["repr-first"]]),
        }[env], Claim("the policy first baseline is nearly always poor", beats_policy_first)]
    paper_mse = PAPER_TABLE1[env][0][0]
    interpretability = [
        Claim("while PSRL yields highly accurate state predictions, latent embedding in E2E is entirely "
              "uninterpretable, with distance to true state often many orders of magnitude higher",
              [("lower_mse", "psrl0", "e2e_raw")]),
        Claim(f"Table 1: PSRL-0 test MSE {paper_mse:g} (ours at or below it)",
              [("at_most", "psrl0", paper_mse)]),
        Claim("(not the paper's: the fair comparison of DESIGN.md) PSRL-0's g is at least 10 times closer to s "
              "than a linear probe of the E2E-(0+n) embedding", [("tenfold_lower_mse", "psrl0", "e2e_probe")]),
        Claim("(not the paper's) ... and so when the probe is fitted and scored on PSRL-0's episodes",
              [("tenfold_lower_mse", "psrl0", "e2e_probe_on_psrl0")])]
    return {"results": main, "ablations": ablations, "interpretability": interpretability}


def check(relation: str, a: str, b, data: dict) -> tuple[bool | str | None, str]:
    """One relation on an env's numbers: AUC (mean evaluation return) for better / comparable /
    not_better, the final return for solves, Table 1's per-seed MSEs for lower_mse,
    tenfold_lower_mse (10 x a's below b's) and at_most (a's mean at most the number b).
    -> (holds; None if a method did not run; "no signal" if the two methods' every evaluation
    of every seed was one and the same return, as when neither learned; the numbers)."""
    if relation in ("lower_mse", "tenfold_lower_mse", "at_most"):
        mse = table1_values(data)
        names = {name: header for name, header, *_ in TABLE1_COLUMNS}
        if not len(mse[a]):
            return None, "no Table 1"
        unrecorded = [names[c] for c in (a, b) if c in mse and not np.isfinite(mse[c]).all()]
        if unrecorded:
            return None, f"{' and '.join(unrecorded)}: not recorded by this run"
        if relation == "at_most":
            ratio = float(np.mean(mse[a])) / b
            return ratio <= 1, f"{names[a]} MSE {pm(mse[a].mean(), mse[a].std())}, {ratio:.3g} x the paper's"
        factor = 10 if relation == "tenfold_lower_mse" else 1
        c = compare(factor * mse[a], mse[b])
        return c < 0, (f"{names[a]} MSE {pm(mse[a].mean(), mse[a].std())} vs "
                       f"{names[b]} {pm(mse[b].mean(), mse[b].std())}, {mse[b].mean() / mse[a].mean():.3g} x")
    curves = data["curves"]
    missing = [m for m in ([a] if relation == "solves" else [a, b]) if m not in curves]
    if missing:
        return None, f"no run of {', '.join(missing)}"
    if relation == "solves":
        final = curves[a]["return"][:, -1]
        return bool(final.mean() >= b), f"{a} final return {pm(final.mean(), final.std(), 4)}"
    x, y = (curves[m]["return"].mean(1) for m in (a, b))  # AUC per seed
    numbers = f"AUC {a} {pm(x.mean(), x.std(), 4)} vs {b} {pm(y.mean(), y.std(), 4)}"
    flat = np.unique(np.concatenate([curves[m]["return"].ravel() for m in (a, b)]))
    if len(flat) == 1:
        return "no signal", f"{numbers}: every evaluation {flat[0]:g}"
    c = compare(x, y)
    holds = {"better": c > 0, "comparable": c == 0, "not_better": c <= 0}[relation]
    return holds, numbers


def verdict(claim: Claim, data: dict) -> tuple[str, str]:
    """-> ("agrees" | "does not agree" | "no signal" | "not run", the numbers behind it); "no
    signal" where a check compared two methods that both returned one value throughout."""
    results = [check(*c, data) for c in claim.checks]
    missing = list(dict.fromkeys(text for holds, text in results if holds is None))
    if missing:
        return "not run", "; ".join(missing)
    numbers = "; ".join(text for _, text in results)
    if any(h == "no signal" for h, _ in results):
        return "no signal", numbers
    holds = (any if claim.any_of else all)(h for h, _ in results)
    return ("agrees" if holds else "does not agree"), numbers


def method_table(data: dict) -> str:
    """Markdown: every method of an env with its final return, AUC and final test MSE of g."""
    lines = ["| method | seeds | final return | AUC | final test MSE of g (raw) |", "| --- | --- | --- | --- | --- |"]
    for name, c in data["curves"].items():
        final, auc, mse = c["return"][:, -1], c["return"].mean(1), c["state_mse"][:, -1]
        mse_text = pm(mse.mean(), mse.std()) if np.isfinite(mse).all() else "-"
        lines.append(f"| {name} | {len(c['seeds'])} | {pm(final.mean(), final.std(), 4)} | "
                     f"{pm(auc.mean(), auc.std(), 4)} | {mse_text} |")
    return "\n".join(lines) + "\n"


def _agreeing(verdicts: list[str]) -> str:
    """'2 of 4', and what did not count, as '2 of 4 (1 not run)'."""
    others = [f"{verdicts.count(v)} {v}" for v in ("no signal", "not run") if v in verdicts]
    return f"{verdicts.count('agrees')} of {len(verdicts)}" + (f" ({', '.join(others)})" if others else "")


def report(data: dict[str, dict], table: list[dict], timing: dict) -> str:
    """report.md: how many of the claims tested agree, per env and section; then per env (in the
    paper's order, every env of the paper, run or not) our numbers and each claim with its verdict;
    Table 1; timing."""
    devices = sorted({d["device"] for d in data.values() if d["device"]})
    text = [
        "# psrl-jax against the paper, env by env\n",
        f"Written by `python -m psrl_jax.reproduce` from the runs under this folder (device: "
        f"{', '.join(devices) or 'none'}). Every verdict is computed from the numbers beside it:\n",
        "- *A outperforms / learns faster than B*: A's AUC (an agent's mean evaluation return over training, "
        "averaged over seeds) exceeds B's by more than two standard errors (Welch, over seeds); *comparable*: "
        "neither exceeds the other so; *no advantage*: A does not exceed B so.",
        "- *solves*: the mean final evaluation return reaches Gym's threshold.",
        "- *no signal*: both methods returned one and the same value at every evaluation of every seed "
        "(neither learned), so the comparison says nothing.",
        "- Table 1 claims use the per-seed test MSEs of table1.md, compared the same way (*10 times closer*: "
        "10 x A's MSE is below B's by more than two standard errors); *at or below* the paper's compares our "
        "mean with the paper's.",
        "- PSRL-K's comparisons use PSRL-0 unless the claim names K; E2E-(0+n) is PSRL-0's architecture "
        "trained by RL alone (beta = 0).\n",
        "With few seeds or short budgets the verdicts say little (the paper gives neither its seeds nor its "
        "budgets).\n"]
    algos = {env: data[env]["algo"] if env in data else DEFAULT_ALGO[env] for env in ENVS}
    runs = {env: data[env] if env in data and data[env]["curves"] else {"env": env, "curves": {}, "probe": None}
            for env in ENVS}
    rows = {env: {section: [(claim, *verdict(claim, runs[env])) for claim in claims]
                  for section, claims in paper_claims(env, algos[env]).items()} for env in ENVS}
    sections = list(rows[ENVS[0]])
    text.append("## Summary\n\nVerdicts that agree, of the claims tested per env and section, each one in the "
                "env's tables below (two of Interpretability's per env are not the paper's: the linear-probe "
                "comparisons of DESIGN.md).\n\n| env | " + " | ".join(s.capitalize() for s in sections)
                + " | all |\n| --- |" + " --- |" * (len(sections) + 1))

    def summary_row(name: str, envs: list[str]) -> str:
        per = [[result for env in envs for _, result, _ in rows[env].get(s, [])] for s in sections]
        return f"| {name} | " + " | ".join(map(_agreeing, per)) + f" | {_agreeing(sum(per, []))} |"

    text += [summary_row(TITLES[env], [env]) for env in ENVS] + [summary_row("**all envs**", list(ENVS)), ""]
    for env in ENVS:
        d, algo = runs[env], algos[env]
        figures = ("2 and 4" if algo == "ddqn" else "3 and 5")
        text.append(f"## {TITLES[env]} ({algo.upper()}; Figures {figures})\n")
        if d["curves"]:
            seeds = max(len(c["seeds"]) for c in d["curves"].values())
            text.append(f"{d['total_steps']:,} env steps per agent, {seeds} seeds.\n\n" + method_table(d))
        else:
            text.append("Not run.\n")
        for section, claims in rows[env].items():
            text.append(f"**{section.capitalize()}**\n\n| paper's claim | our numbers | verdict |\n| --- | --- | --- |")
            for claim, result, numbers in claims:
                text.append(f"| {claim.text} | {numbers} | {result} |")
            text.append("")
    text.append("## Table 1\n\n" + (table1_markdown(table) if table else "Not run.\n"))
    text.append("## Timing\n\nWall time of each cell (the invocations that trained it), compile and training "
                "time from its summary; a compile marked ahead ran while the cell before it trained. Each env's "
                "'all' row names the card its psrl cell ran on.\n\n| env | cell | status | agents | compile s | run s | wall s |\n"
                "| --- | --- | --- | --- | --- | --- | --- |")
    for env in (e for e in ENVS if e in timing["envs"]):  # the paper's order, not the order envs ran or merged
        entry = timing["envs"][env]
        for cell, t in entry["cells"].items():
            text.append(f"| {env} | {cell} | {t['status']} | {t['agents']} | {t.get('compile_s', float('nan')):.1f}"
                        f"{' (ahead)' if t.get('compiled_ahead') else ''} | "
                        f"{t.get('run_s', float('nan')):.1f} | {t['wall_s']:.1f} |")
        text.append(f"| {env} | probe | | | | | {entry.get('probe_s', 0.0):.1f} |")
        device = (data.get(env) or {}).get("device") or ""  # envs may have run on different cards
        text.append(f"| **{env}** | **all** | {device} | | | | **{entry['wall_s']:.1f}** |")
    text.append(f"| **all envs** | | | | | | **{sum(e['wall_s'] for e in timing['envs'].values()):.1f}** |")
    return "\n".join(text) + "\n"


def write_results(out: str | Path) -> list[Path]:
    """Figures, Table 1 and the report from every env folder under `out`. -> the files written."""
    out = Path(out)
    data = {env: read_env(out / env) for env in ENVS if (out / env).is_dir()}
    data = {env: d for env, d in data.items() if d["curves"]}
    written = write_figures(data, out)
    table = table1(data)
    write_table1(table, table1_dims(data), out)
    (out / "report.md").write_text(report(data, table, load_timing(out)))
    return [*written, out / "table1.csv", out / "table1_dims.csv", out / "table1.md", out / "report.md"]
