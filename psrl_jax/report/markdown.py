"""report.md: how many of the paper's claims agree, then env by env our numbers and each claim with its
verdict, Table 1 with the distilled policies, and the timing."""

from __future__ import annotations

import numpy as np

from psrl_jax.config import DEFAULT_ALGO
from psrl_jax.experiment import ENVS, TITLES
from psrl_jax.report.claims import paper_claims
from psrl_jax.report.distilled import distilled_section
from psrl_jax.report.table1 import pm, table1_markdown
from psrl_jax.report.verdicts import verdict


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
                "comparisons, which read the E2E embedding as fairly as a linear map can).\n\n| env | "
                + " | ".join(s.capitalize() for s in sections) + " | all |\n| --- |" + " --- |" * (len(sections) + 1))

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
    text.append(distilled_section(data))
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
        if "explain_s" in entry:
            text.append(f"| {env} | explain | | | | | {entry['explain_s']:.1f} |")
        device = (data.get(env) or {}).get("device") or ""  # envs may have run on different cards
        text.append(f"| **{env}** | **all** | {device} | | | | **{entry['wall_s']:.1f}** |")
    text.append(f"| **all envs** | | | | | | **{sum(e['wall_s'] for e in timing['envs'].values()):.1f}** |")
    return "\n".join(text) + "\n"
