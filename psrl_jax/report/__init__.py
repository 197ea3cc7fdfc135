"""The reproduction's report, made from the cell folders under a results folder (reproduction.py
writes them): Figures 2-5, Table 1 (CSV and Markdown) and report.md, which sets each of the paper's
claims beside our numbers with a verdict computed from them.

    read.py      the cells' curves and probe rows          figures.py   Figures 2-5
    table1.py    Table 1, and g per dimension of s          claims.py    the paper's claims as checks
    verdicts.py  each check computed from the numbers      markdown.py  report.md
    distilled.py the psrl cell's distilled trees (explain), a table of report.md
"""

from __future__ import annotations

from pathlib import Path

from psrl_jax.experiment import ENVS
from psrl_jax.report.figures import write_figures
from psrl_jax.report.markdown import report
from psrl_jax.report.read import read_env
from psrl_jax.report.table1 import table1, table1_dims, write_table1
from psrl_jax.run_folder import ResultsFolder, write_text


def read_results(results: ResultsFolder) -> dict[str, dict]:
    """read_env of every env under `results` that has a finished cell, in the paper's order."""
    data = {env: read_env(results, env) for env in ENVS if results.has_env(env)}
    return {env: d for env, d in data.items() if d["curves"]}


def write_results(out: str | Path) -> list[Path]:
    """Figures, Table 1 and the report from every env folder under `out`, and likewise those of its
    grid without the last-action marker (out/unmarked/), whose numbers the report sets beside the
    marked ones. -> the files written."""
    results = ResultsFolder(out)
    unmarked = ResultsFolder(results.unmarked)
    plain = read_results(unmarked)
    written = _write(unmarked, plain, {}) if plain else []
    return written + _write(results, read_results(results), plain)


def _write(results: ResultsFolder, data: dict[str, dict], unmarked: dict[str, dict]) -> list[Path]:
    """The figures, Table 1 and report.md of `data` (read_results) into `results`, the report with
    `unmarked` beside it. -> the files written."""
    written = write_figures(data, results)
    table = table1(data)
    write_table1(table, table1_dims(data), results)
    write_text(results.report_file, report(data, table, results.load_timing(), unmarked))
    return [*written, results.table1_csv, results.table1_dims_csv, results.table1_md, results.report_file]
