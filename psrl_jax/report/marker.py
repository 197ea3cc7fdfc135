"""report.md's section on the last-action marker: the grid of the envs whose configs show the last
action in each frame, run again without it as the paper observes them (out/unmarked/), its numbers and
verdicts beside the marked grid's."""

from __future__ import annotations

from psrl_jax.experiment import ENVS, TITLES
from psrl_jax.report.table1 import pm
from psrl_jax.report.verdicts import auc, verdict

HOW = "`python -m psrl_jax.reproduce --unmarked` runs it into unmarked/"


def observations_note(data: dict[str, dict]) -> str:
    """Which observations the report's tables use: each env's config, the marker where it is on."""
    marked = [TITLES[env] for env, d in data.items() if d.get("last_action")]
    if not marked:
        return "- Observations: every env's frames as the paper's, without the last-action marker."
    return (f"- Observations: each env's config as committed, so on {' and '.join(marked)} each frame also shows "
            "the action that led to it (the last-action marker), which the paper's frames do not. Every table "
            "uses these observations but the section *Without the last-action marker*, which sets the grid "
            "run without it beside them.")


def _auc(data: dict, label: str) -> str:
    """A method's AUC, mean +- std over seeds (a two-stage method's after its switch), and its final return."""
    c = data["curves"][label]
    aucs, final = auc(c, data["total_steps"]), c["return"][:, -1]
    return f"{pm(aucs.mean(), aucs.std(), 4)} | {pm(final.mean(), final.std(), 4)}"


def marker_section(rows: dict[str, dict], data: dict[str, dict], unmarked: dict[str, dict]) -> str:
    """Markdown: per env run both with and without the marker, each method's AUC and final return, and
    each claim's verdict, with the marker (`rows`: env -> section -> the report's (claim, verdict,
    numbers) of `data`) and without."""
    text = ["## Without the last-action marker\n"]
    envs = [env for env in ENVS if env in data and env in unmarked]
    if not envs:
        return "\n".join(text + [f"Not run: {HOW}.\n"])
    text.append("The same grid (configs, seeds, budgets) with frames that do not show the last action, as the "
                "paper's do not: from unmarked/, whose report.md, figures and Table 1 hold its numbers in full.\n")
    for env in envs:
        marked, plain = data[env], unmarked[env]
        text += [f"**{TITLES[env]}**\n", "| method | AUC, marked | final return, marked | AUC, unmarked | "
                 "final return, unmarked |", "| --- | --- | --- | --- | --- |"]
        text += [f"| {label} | {_auc(marked, label)} | {_auc(plain, label)} |"
                 for label in marked["curves"] if label in plain["curves"]]
        text += ["", "| paper's claim or project target | verdict, marked | verdict, unmarked |", "| --- | --- | --- |"]
        for claims in rows[env].values():
            text += [f"| {claim.text} | {result} | {verdict(claim, plain)[0]} |" for claim, result, _ in claims]
        text.append("")
    return "\n".join(text) + "\n"
