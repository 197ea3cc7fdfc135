"""Verdicts: each claim's checks computed from a reproduction's numbers, with the numbers behind them."""

from __future__ import annotations

import numpy as np

from psrl_jax.report.claims import Claim
from psrl_jax.report.table1 import TABLE1_COLUMNS, pm, table1_values


def compare(x: np.ndarray, y: np.ndarray) -> int:
    """+1 if mean(x) exceeds mean(y) by more than two standard errors (Welch, over seeds), -1 if
    it falls short by more, 0 (comparable) otherwise."""
    se = np.sqrt(sum(np.var(v, ddof=1) / len(v) if len(v) > 1 else 0.0 for v in (x, y)))
    diff = np.mean(x) - np.mean(y)
    return int(diff > 2 * se) - int(diff < -2 * se)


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
