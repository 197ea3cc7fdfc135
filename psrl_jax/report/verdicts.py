"""Verdicts: each claim's checks computed from a reproduction's numbers, with the numbers behind them."""

from __future__ import annotations

import numpy as np

from psrl_jax.report.claims import Claim, margin
from psrl_jax.report.statistics import compare, equivalence
from psrl_jax.report.table1 import TABLE1_COLUMNS, pm, table1_values

EQUALITY = ("comparable", "not_better")  # claims of equality (or of no advantage): tested for equivalence


def switch_of(curves: dict, labels) -> float | None:
    """The latest switch (pretrain_frac) among the two-stage methods of `labels`; None if none is one."""
    fracs = [curves[m]["switch"] for m in labels if curves[m].get("switch") is not None]
    return max(fracs) if fracs else None


def scored(curve: dict, after: float | None, total_steps) -> np.ndarray:
    """A method's returns f64[S, E'] over the evaluations that a comparison scores: every one, or
    (after: a two-stage method's switch) those taken after it, by which its pretraining is over."""
    if after is None:
        return curve["return"]
    return curve["return"][:, np.asarray(curve["env_steps"]) > after * total_steps]


def auc(curve: dict, total_steps) -> np.ndarray:
    """A method's AUC per seed, f64[S], as the tables give it: its mean evaluation return, a two-stage
    method's over the evaluations after its own switch."""
    return scored(curve, curve.get("switch"), total_steps).mean(1)


def _auc_check(relation: str, a: str, b: str, data: dict):
    curves = data["curves"]
    after = switch_of(curves, (a, b))
    ra, rb = (scored(curves[m], after, data.get("total_steps")) for m in (a, b))
    x, y = ra.mean(1), rb.mean(1)  # AUC per seed
    numbers = f"AUC {a} {pm(x.mean(), x.std(), 4)} vs {b} {pm(y.mean(), y.std(), 4)}"
    if after is not None:
        fa, fb = (curves[m]["return"][:, -1] for m in (a, b))
        numbers = (f"after the switch at {100 * after:g}%: {numbers}; final {pm(fa.mean(), fa.std(), 4)} vs "
                   f"{pm(fb.mean(), fb.std(), 4)}")
    flat = np.unique(np.concatenate([ra.ravel(), rb.ravel()]))
    if len(flat) == 1:
        return "no signal", f"{numbers}: every evaluation {flat[0]:g}"
    if relation == "better":
        return compare(x, y) > 0, numbers
    width = margin(data["env"])
    found = equivalence(x, y, width, one_sided=relation == "not_better")
    numbers += f"; equal within {width:.3g}: {found}"
    return {"equal": True, "differ": False, "inconclusive": "inconclusive"}[found], numbers


def check(relation: str, a: str, b, data: dict) -> tuple[bool | str | None, str]:
    """One relation on an env's numbers: AUC (mean evaluation return; after the switch where a
    two-stage method takes part) for better, comparable and not_better (these two tested for
    equivalence within claims.margin), the final return for solves, Table 1's per-seed MSEs for
    lower_mse, tenfold_lower_mse (10 x a's below b's) and at_most (a's mean at most the number b).
    -> (holds: True, False, "inconclusive" where neither a difference nor an equivalence is shown,
    None if a method did not run, "no signal" if the two methods' every evaluation of every seed was
    one and the same return, as when neither learned; the numbers)."""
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
    return _auc_check(relation, a, b, data)


def verdict(claim: Claim, data: dict) -> tuple[str, str]:
    """-> ("agrees" | "does not agree" | "inconclusive" | "no signal" | "not run", the numbers behind
    it); "no signal" where a check compared two methods that both returned one value throughout;
    "inconclusive" where the checks that did not hold were inconclusive ones (for any_of: none held)."""
    results = [check(*c, data) for c in claim.checks]
    missing = list(dict.fromkeys(text for holds, text in results if holds is None))
    if missing:
        return "not run", "; ".join(missing)
    numbers = "; ".join(text for _, text in results)
    held = [h for h, _ in results]
    if "no signal" in held:
        return "no signal", numbers
    if claim.any_of:
        return ("agrees" if True in held else "inconclusive" if "inconclusive" in held else "does not agree"), numbers
    if False in held:
        return "does not agree", numbers
    return ("inconclusive" if "inconclusive" in held else "agrees"), numbers
