"""A reproduction's cells read back from their files: learning curves by method label, and the
probe's Table 1 rows."""

from __future__ import annotations

from collections import defaultdict

import numpy as np

from psrl_jax.experiment import CELLS, method_label
from psrl_jax.explanation import read_explanation
from psrl_jax.run_folder import ResultsFolder, RunFolder


def read_cell(folder: RunFolder, cell: str) -> dict[str, dict]:
    """A finished cell's learning curves from its metrics.csv, by method label:
    label -> {"seeds": [S], "env_steps": f64[E], "return": f64[S, E], "state_mse": f64[S, E], "switch":
    a two-stage method's pretrain_frac (else None), "return_on_s": policy-first's pi~ on s, f64[S, E] (else None)}."""
    by_agent = defaultdict(list)
    for row in folder.read_metrics():
        by_agent[int(row["agent"])].append(row)
    curves = {}
    for _, rows in sorted(by_agent.items()):
        rows.sort(key=lambda r: int(r["eval"]))
        c = curves.setdefault(method_label(cell, rows[0]), {"seeds": [], "return": [], "state_mse": [], "return_on_s": []})
        c["seeds"].append(int(rows[0]["seed"]))
        c["switch"] = float(rows[0]["pretrain_frac"]) if cell in ("repr-first", "policy-first") else None
        c["env_steps"] = np.array([float(r["env_steps"]) for r in rows])
        for key in ("return", "state_mse", "return_on_s"):
            if key in rows[0]:
                c[key].append([float(r[key]) for r in rows])
    return {name: {**c, "return": np.array(c["return"]), "state_mse": np.array(c["state_mse"]),
                   "return_on_s": np.array(c["return_on_s"]) if c["return_on_s"] else None}
            for name, c in curves.items()}


def read_env(results: ResultsFolder, env: str) -> dict:
    """Everything written for one env: {"env", "algo", "total_steps", "device", "last_action", "curves": label ->
    read_cell's curve (finished cells only), "probe": the psrl cell's probe rows or None, "explain":
    its explain.json rows (explanation.py) or None}."""
    data = {"env": env, "curves": {}, "probe": None, "explain": None, "algo": None, "total_steps": None,
            "device": None, "last_action": None}
    for cell in CELLS:
        folder = results.cell(env, cell)
        if not folder.is_finished():
            continue
        data["curves"].update(read_cell(folder, cell))
        config = folder.read_config()
        data["algo"], data["total_steps"] = config["algo"], config["total_steps"]
        data["last_action"] = config.get("last_action", False)
        data["device"] = folder.read_summary()["device"]
    psrl = results.cell(env, "psrl")
    if psrl.holds_probe():
        data["probe"] = psrl.read_probe()["agents"]
    explained = read_explanation(psrl.path)
    if explained:
        data["explain"] = explained["agents"]
    return data
