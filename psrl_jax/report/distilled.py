"""The distilled policies of each env's psrl cell (explanation.py): per env, PSRL-0's and E2E-(0+n)'s
decision trees, how often each acts as its agent and what it returns as the policy, mean +- std over seeds."""

from __future__ import annotations

import numpy as np

from psrl_jax.experiment import ENVS, EXPLAIN_DEPTH, TITLES
from psrl_jax.explanation import DEPTH_SCAN, smallest_within
from psrl_jax.report.table1 import pm

AGENTS = [("psrl0", "PSRL-0", True), ("e2e", "E2E-(0+n)", False)]  # (column prefix, label, whether g is supervised)


def distilled_values(rows: list[dict], supervised: bool) -> dict:
    """The K = 0 agents' numbers (PSRL-0's where supervised, else E2E-(0+n)'s): "return", "fidelity",
    "tree_return" f64[S] (the tree of the explanation's depth), "scan" f64[S, D] (the tree returns at
    depths 1 to DEPTH_SCAN), and "fidelity_kind"."""
    chosen = [r for r in rows or [] if r["k"] == 0 and (r["beta"] > 0) == supervised]
    return {"return": np.array([r["return"] for r in chosen]),
            "fidelity": np.array([r["tree"]["fidelity"] for r in chosen]),
            "tree_return": np.array([r["tree"]["return"] for r in chosen]),
            "scan": np.array([[s["return"] for s in r["depth_scan"][:DEPTH_SCAN]] for r in chosen]),
            "fidelity_kind": chosen[0]["tree"]["fidelity_kind"] if chosen else None}


def distilled_table(data: dict[str, dict]) -> list[dict]:
    """A row per env whose psrl cell was explained, in the paper's order: for PSRL-0 and E2E-(0+n), the
    mean and std over seeds of the agent's return, its tree's fidelity and the tree's return, and the
    smallest depth (up to DEPTH_SCAN) whose tree, by its mean return over seeds, is within 10% of the
    agents' mean return (None: no depth is)."""
    rows = []
    for env in ENVS:
        explained = (data.get(env) or {}).get("explain")
        if not explained:
            continue
        row = {"env": env, "depth": EXPLAIN_DEPTH}
        for prefix, _, supervised in AGENTS:
            v = distilled_values(explained, supervised)
            row[f"{prefix}_seeds"] = len(v["return"])
            row[f"{prefix}_fidelity_kind"] = v["fidelity_kind"]
            for key in ("return", "fidelity", "tree_return"):
                row.update({f"{prefix}_{key}_mean": float(np.mean(v[key])) if len(v[key]) else np.nan,
                            f"{prefix}_{key}_std": float(np.std(v[key])) if len(v[key]) else np.nan})
            row[f"{prefix}_within_depth"] = (smallest_within(list(range(1, DEPTH_SCAN + 1)), list(v["scan"].mean(0)),
                                                             float(v["return"].mean())) if len(v["return"]) else None)
        rows.append(row)
    return rows


def distilled_markdown(rows: list[dict]) -> str:
    """The table, and what its columns are."""
    if not rows:
        return "Not run.\n"
    head = ["Environment"] + [f"{label} {part}" for _, label, _ in AGENTS
                              for part in ("seeds", "return", "tree fidelity", "tree return", "within 10% from depth")]
    lines = ["| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]
    for r in rows:
        cells = [TITLES[r["env"]]]
        for prefix, _, _ in AGENTS:
            if not r[f"{prefix}_seeds"]:
                cells += ["0", "-", "-", "-", "-"]
                continue
            kind = "R^2 " if r[f"{prefix}_fidelity_kind"] == "R^2" else ""
            cells += [str(r[f"{prefix}_seeds"]), pm(r[f"{prefix}_return_mean"], r[f"{prefix}_return_std"], 4),
                      kind + pm(r[f"{prefix}_fidelity_mean"], r[f"{prefix}_fidelity_std"]),
                      pm(r[f"{prefix}_tree_return_mean"], r[f"{prefix}_tree_return_std"], 4),
                      str(r[f"{prefix}_within_depth"] or f"none up to {DEPTH_SCAN}")]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _dagger_note(data: dict[str, dict]) -> str:
    """How the trees were fitted, as their explain.json rows record it: the rounds of DAgger per env."""
    rounds = {env: max(r["tree"].get("dagger", 0) for r in d["explain"]) for env, d in data.items() if d.get("explain")}
    used = sorted(set(rounds.values()) - {0})
    if not used:
        return ""
    which = "The trees are" if all(rounds.values()) else "The trees of " + ", ".join(
        TITLES[env] for env in ENVS if rounds.get(env)) + " are"
    rest = "" if all(rounds.values()) else " The others are fitted once, on the agent's own episodes."
    return (f"{which} refitted over {' or '.join(map(str, used))} rounds of DAgger with VIPER's weights (each tree "
            "acts, the agent labels the states it meets, weighted by its margin) and, per depth, the round whose "
            f"tree returns most on other episodes is kept.{rest} ")


def distilled_section(data: dict[str, dict]) -> str:
    """report.md's paragraph on the distilled trees, with the table."""
    return (f"**Distilled policies** (`python -m psrl_jax.explain`): a decision tree of depth at most {EXPLAIN_DEPTH} "
            "fitted from the agent's g(o) to its actions on half of its episodes; its fidelity is the share of steps "
            "of the other half where it acts as the agent (R^2 of the mean action for PPO), and its return is that "
            "of the tree acting as the policy on g(o) from pixels, from the agent's starting states. "
            + _dagger_note(data) + "For "
            "E2E-(0+n) the tree splits on the unsupervised bottleneck, whose dimensions have no names. 'Within "
            f"10%': the smallest depth up to {DEPTH_SCAN} whose tree's mean return over seeds is at least the agents' "
            "mean return less 10% of its size. Mean +- std over seeds.\n\n" + distilled_markdown(distilled_table(data)))
