"""The paper's Table 1: test MSE of g(o) against s, ours beside the paper's, and per dimension of s."""

from __future__ import annotations

import numpy as np

from psrl_jax import envs
from psrl_jax.experiment import PROBE_EPISODES, TITLES
from psrl_jax.outputs import write_csv
from psrl_jax.run_folder import ResultsFolder, write_text

# Paper Table 1, test MSE of PSRL-0 and of E2E (mean, std), in the order of its rows.
PAPER_TABLE1 = {"acrobot": ((0.78, 0.27), (16260, 7435)), "mountaincar": ((0.0003, 0.0001), (337, 37)),
                "cartpole": ((0.20, 0.005), (56, 5.6)), "reacher": ((0.30, 0.13), (0.88, 0.13)),
                "cartpole-continuous": ((0.05, 0.001), (805, 146)), "pendulum": ((1.04, 0.18), (134, 21))}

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


def write_table1(rows: list[dict], dims: list[dict], results: ResultsFolder) -> None:
    """table1.csv, table1_dims.csv (`table1_dims`' rows) and table1.md, which holds both."""
    fields = ["env", "n", "seeds"] + [f"{c}_{s}" for c, *_ in TABLE1_COLUMNS for s in ("mean", "std")] + \
        ["paper_psrl0_mean", "paper_psrl0_std", "paper_e2e_mean", "paper_e2e_std"]
    write_csv(rows, fields, results.table1_csv)
    write_csv(dims, ["env", "dimension", "seeds"] + [f"{k}_{s}" for k, _ in DIMENSION_SCORES for s in ("mean", "std")],
              results.table1_dims_csv)
    per_dimension = ("\n## PSRL-0's g per dimension of s\n\nThe same held-out episodes of each PSRL-0 agent, "
                     "scored per dimension of s (raw units), mean +- std over seeds. 'explained' is 1 - MSE / "
                     "variance of s: 1 for a perfect g, 0 for one no better than guessing the mean state, below 0 "
                     "for one worse (a biased g can track s and still score below 0); the correlation is 1 for a g "
                     "off by an affine map only. Envs whose probe.json predates these scores are left out.\n\n"
                     + table1_dims_markdown(dims)) if dims else ""
    write_text(results.table1_md,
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
