"""report.md: how many of the paper's claims agree, then env by env our numbers and each claim with its
verdict, Table 1 with the distilled policies, and the timing."""

from __future__ import annotations

import numpy as np

from psrl_jax.config import DEFAULT_ALGO
from psrl_jax.experiment import ENVS, TITLES, asym_label
from psrl_jax.report.claims import EQUIVALENCE_MARGIN, RETURN_RANGE, paper_claims
from psrl_jax.report.distilled import distilled_section
from psrl_jax.report.marker import marker_section, observations_note
from psrl_jax.report.statistics import iqm_interval
from psrl_jax.report.table1 import pm, table1_markdown
from psrl_jax.report.verdicts import auc, verdict

VERDICTS = ("agrees", "does not agree", "inconclusive", "no signal", "not run")
ACROSS = ("true-state", "E2E", "E2E-(0+n)", "asymmetric", "PSRL-0")  # the across-envs table's methods


def _interval(values: list[np.ndarray]) -> str:
    middle, low, high = iqm_interval(values)
    return f"{middle:.4g} [{low:.4g}, {high:.4g}]"


def _policy_first_note(data: dict[str, dict]) -> str:
    """How policy-first's evaluations acted, as its runs' metrics.csv tell (return_on_s or not)."""
    runs = [c for d in data.values() for label, c in d["curves"].items() if label.startswith("policy-first")]
    if runs and all(c["return_on_s"] is not None for c in runs):
        return ("Policy-first's evaluations act as pi~(g(o)) from pixels throughout; its pi~ on the true state s, "
                "which it acts on while it pretrains, is recorded beside (return_on_s in metrics.csv).")
    return ("Policy-first's evaluations here acted as it acts, on s while it pretrains, on g(o) after: only those "
            "after the switch, from pixels, are scored.") if runs else ""


def method_table(data: dict) -> str:
    """Markdown: every method of an env with its final return, AUC (mean +- std, and IQM with its 95%
    bootstrap interval; a two-stage method's after its switch) and final test MSE of g."""
    lines = ["| method | seeds | final return | AUC | AUC IQM [95% CI] | final test MSE of g (raw) |",
             "| --- | --- | --- | --- | --- | --- |"]
    for name, c in data["curves"].items():
        final, mse = c["return"][:, -1], c["state_mse"][:, -1]
        aucs = auc(c, data["total_steps"])
        mse_text = pm(mse.mean(), mse.std()) if np.isfinite(mse).all() else "-"
        lines.append(f"| {name} | {len(c['seeds'])} | {pm(final.mean(), final.std(), 4)} | "
                     f"{pm(aucs.mean(), aucs.std(), 4)} | {_interval([aucs])} | {mse_text} |")
    return "\n".join(lines) + "\n"


def across_envs(runs: dict[str, dict]) -> str:
    """Markdown: per method of Figures 2 and 3, the IQM over every (env, seed) of the AUC scaled to the
    env's return range (0: a random policy, 1: the largest return), with its stratified-bootstrap 95%
    interval (each env's seeds resampled)."""
    lines = ["| method | envs | runs | scaled AUC IQM [95% CI] |", "| --- | --- | --- | --- |"]
    for method in ACROSS:
        scores = []
        for env, d in runs.items():
            label = asym_label(d.get("algo") or DEFAULT_ALGO[env]) if method == "asymmetric" else method
            if label in d["curves"]:
                low, high = RETURN_RANGE[env]
                scores.append((d["curves"][label]["return"].mean(1) - low) / (high - low))
        if scores:
            lines.append(f"| {method} | {len(scores)} | {sum(map(len, scores))} | {_interval(scores)} |")
    return "\n".join(lines) + "\n"


def _agreeing(verdicts: list[str]) -> str:
    """'2 of 4', and what neither agreed nor disagreed, as '2 of 4 (1 inconclusive)'."""
    if not verdicts:
        return "-"
    others = [f"{verdicts.count(v)} {v}" for v in VERDICTS[2:] if v in verdicts]
    return f"{verdicts.count('agrees')} of {len(verdicts)}" + (f" ({', '.join(others)})" if others else "")


def report(data: dict[str, dict], table: list[dict], timing: dict, unmarked: dict[str, dict] | None = None) -> str:
    """report.md: how many of the claims tested agree, per env and section; then per env (in the
    paper's order, every env of the paper, run or not) our numbers and each claim with its verdict;
    the grid without the last-action marker beside the marked one (`unmarked`: env -> read_env, of the
    envs run again without it); Table 1; timing."""
    unmarked = unmarked or {}
    devices = sorted({d["device"] for d in data.values() if d["device"]})
    text = [
        "# psrl-jax against the paper, env by env\n",
        f"Written by `python -m psrl_jax.reproduce` from the runs under this folder (device: "
        f"{', '.join(devices) or 'none'}). Every verdict is computed from the numbers beside it:\n",
        "- *A outperforms / learns faster than B*: A's AUC (an agent's mean evaluation return over training, "
        "averaged over seeds) exceeds B's by more than two standard errors (Welch, over seeds).",
        "- *comparable*, *no advantage*, *essentially as effective*: claims of equality, tested for equivalence "
        f"within a margin of {100 * EQUIVALENCE_MARGIN:g}% of the env's return range (from a uniformly random "
        "policy's mean return to the largest return an episode can have; the margin is printed with each). Two "
        "one-sided Welch t-tests at 5% each: *agrees* where the 90% interval of the AUC difference lies inside "
        "the margin (for *no advantage*, below its upper end), *does not agree* where the difference the claim "
        "denies exceeds two standard errors, else *inconclusive*.",
        "- Repr-first and policy-first are scored after their switch: AUC over the evaluations taken after "
        "pretrain_frac of training, for them (in the method tables too) and for the method they are compared "
        "with (the final return beside it). " + _policy_first_note(data),
        "- *solves*: the mean final evaluation return reaches Gym's threshold.",
        "- *no signal*: both methods returned one and the same value at every evaluation of every seed "
        "(neither learned), so the comparison says nothing.",
        "- Table 1 claims use the per-seed test MSEs of table1.md, compared the same way (*10 times closer*: "
        "10 x A's MSE is below B's by more than two standard errors); *at or below* the paper's compares our "
        "mean with the paper's.",
        "- PSRL-K's comparisons use PSRL-0 unless the claim names K; E2E-(0+n) is PSRL-0's architecture "
        "trained by RL alone (beta = 0).",
        "- AUC IQM: the interquartile mean over seeds, with a 95% percentile interval over "
        "2,000 bootstrap resamples of the seeds; across envs, of the AUC scaled to each env's return range, "
        "the seeds resampled within each env (stratified).",
        observations_note(data) + "\n",
        "With few seeds or short budgets the verdicts say little (the paper gives neither its seeds nor its "
        "budgets).\n"]
    algos = {env: data[env]["algo"] if env in data else DEFAULT_ALGO[env] for env in ENVS}
    runs = {env: data[env] if env in data and data[env]["curves"] else {"env": env, "curves": {}, "probe": None}
            for env in ENVS}
    rows = {env: {section: [(claim, *verdict(claim, runs[env])) for claim in claims]
                  for section, claims in paper_claims(env, algos[env]).items()} for env in ENVS}
    sections = list(rows[ENVS[0]])

    def summary(target: bool) -> list[str]:
        kept = {env: {s: [r for r in rows[env][s] if r[0].target == target] for s in sections} for env in ENVS}
        shown = [s for s in sections if any(kept[env][s] for env in ENVS)]

        def row(name: str, envs: list[str]) -> str:
            per = [[result for env in envs for _, result, _ in kept[env][s]] for s in shown]
            return f"| {name} | " + " | ".join(map(_agreeing, per)) + f" | {_agreeing(sum(per, []))} |"

        head = "| env | " + " | ".join(s.capitalize() for s in shown) + " | all |\n| --- |" + " --- |" * (len(shown) + 1)
        return [head, *(row(TITLES[env], [env]) for env in ENVS), row("**all envs**", list(ENVS)), ""]

    text.append("## Summary\n\n**The paper's claims**: verdicts that agree, of the claims tested per env and "
                "section, each one in the env's tables below.\n")
    text += summary(False)
    text.append("**The project's targets**, which the paper does not state: PSRL-0 solves the env by Gym's "
                "threshold, g's test MSE at or below the paper's, and the linear-probe comparisons, which read "
                "the E2E embedding as fairly as a linear map can.\n")
    text += summary(True)
    text.append("**Across envs** (Figures 2 and 3's methods; asymmetric is ADQN or APPO):\n\n" + across_envs(
        {env: d for env, d in runs.items() if d["curves"]}))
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
    if unmarked or any(d.get("last_action") for d in data.values()):
        text.append(marker_section(rows, data, unmarked))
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
