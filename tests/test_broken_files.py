"""Every kind of file psrl-jax reads, broken as a hand, a copy cut short or another version would
break it: configs, a run folder's spec, plan and checkpoints, a sweep's and a grid's files. Each
stops its command in one line that names the file and says what to do, with no traceback, and
leaves every file as it was. The run is conftest's TINY_DDQN_LONG, as the resume and watch tests'
(its programs come from the compilation cache where one of them ran first), checkpointed at its end.
"""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import numpy as np
import pytest

from conftest import TINY_DDQN, TINY_DDQN_LONG, sets

from psrl_jax import reproduce, sweep, train, watch
from psrl_jax.errors import BrokenFile
from psrl_jax.report import read
from psrl_jax.run_folder import ResultsFolder, RunFolder, digest

EVALS = TINY_DDQN_LONG["num_evals"]
GROUP = Path("checkpoint") / "group-000"
LAST = GROUP / f"evals-{EVALS:04d}"  # the run's one checkpoint


@pytest.fixture(scope="module")
def run(tmp_path_factory) -> Path:
    """A finished run of 2 agents, checkpointed once, after its last evaluation."""
    out = tmp_path_factory.mktemp("broken") / "run"
    assert train.main(["--env", "cartpole", "--seeds", "2", "--no-progress", *sets(TINY_DDQN_LONG),
                       "--set=checkpoint_every=8", "--out", str(out)]) == 0
    return out


def _files(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def _refused(main, args: list[str], capsys) -> str:
    """main(args) -> its one line on stderr, after checking it exits with 2 and prints no traceback."""
    assert main(args) == 2
    printed = capsys.readouterr()
    assert "Traceback" not in printed.out + printed.err
    assert printed.err.startswith("error: ") and printed.err.count("\n") == 1, printed.err
    return printed.err


def _cut(path: Path, keep: float = 0.5) -> None:
    """The first `keep` of a file's bytes, as a copy or a write interrupted leaves it."""
    data = path.read_bytes()
    path.write_bytes(data[: int(len(data) * keep)])


def _json(path: Path, change) -> None:
    path.write_text(json.dumps(change(json.loads(path.read_text()))))


def _another_version(folder: Path) -> None:
    """config.yaml and run.json as a later version with a key this one lacks would write them."""
    text = (folder / "config.yaml").read_text() + "temperature: 2.0\n"
    (folder / "config.yaml").write_text(text)
    _json(folder / "run.json", lambda spec: {**spec, "version": "9.9.9", "config_sha256": digest(text)})


def _half_a_config(folder: Path) -> None:
    """config.yaml cut at a line's end: still YAML, but without the keys after the cut."""
    lines = (folder / "config.yaml").read_text().splitlines(keepends=True)
    (folder / "config.yaml").write_text("".join(lines[: len(lines) // 2]))


def _resume(folder: Path) -> list[str]:
    return ["--resume", str(folder), "--no-progress"]


WHOLE = f"the group's last whole checkpoint is {{run}}/{LAST}: write {{{{\"evals_done\": {EVALS}}}}} into " \
        f"{{run}}/{GROUP}/progress.json, then python -m psrl_jax.train --resume {{run}}"
NONE_LEFT = f"no whole checkpoint of this group is left: delete {{run}}/{GROUP}, then python -m psrl_jax.train " \
            "--resume {run} trains its agents again from the start"

# (what is broken, how, the file named, the command, what the line says)
RUN_CASES = [
    ("run.json cut short", lambda f: _cut(f / "run.json"), "run.json", train.main, _resume,
     "is not valid JSON at line .* (cut short?).*; restore it from a copy, or start the run again with another --out"),
    ("run.json of another version", lambda f: _json(f / "run.json", lambda s: {
        **s, "version": "9.9.9", "agents": [{**a, "temperature": 2.0} for a in s["agents"]]}), "run.json", train.main,
     _resume, "has agents[0].temperature, which is no hyperparameter of psrl-jax .*; the run was written by psrl-jax "
              "9.9.9, and this is .*: resume it with that version"),
    ("run.json of another schema", lambda f: _json(f / "run.json", lambda s: {**s, "chunk": "all"}), "run.json",
     train.main, _resume, 'has chunk = "all", not an integer or null; restore it'),
    ("config.yaml cut short", _half_a_config, "config.yaml", train.main, _resume,
     "is not the config the run was started with (cut short or edited: its digest is not run.json's); restore it"),
    ("config.yaml of another version", _another_version, "config.yaml", train.main, _resume,
     "is not a valid config: unknown config key 'temperature'.*; the run was written by psrl-jax 9.9.9"),
    ("plan.json cut short", lambda f: _cut(f / "checkpoint" / "plan.json"), "checkpoint/plan.json", train.main, _resume,
     'is not valid JSON .*; write {{"agents_per_group": 2}} into it (the groups its checkpoints hold), then '
     "python -m psrl_jax.train --resume {run}"),
    ("progress.json cut short", lambda f: _cut(f / GROUP / "progress.json"), f"{GROUP}/progress.json", train.main,
     _resume, "is not valid JSON .*; " + WHOLE),
    ("progress.json naming a checkpoint that is not there", lambda f: _json(f / GROUP / "progress.json", lambda p: {
        "evals_done": 4}), f"{GROUP}/evals-0004.npz", train.main, _resume,
     "is missing, though progress.json names evaluation 4; " + WHOLE),
    ("progress.json beyond the run", lambda f: _json(f / GROUP / "progress.json", lambda p: {"evals_done": 12}),
     f"{GROUP}/progress.json", train.main, _resume, f"names evaluation 12, but the run has {EVALS}; " + WHOLE),
    ("a checkpoint folder half deleted", lambda f: shutil.rmtree(f / LAST / "ocdbt.process_0"), str(LAST),
     train.main, _resume, "is damaged: its file ocdbt.process_0/.* is missing; " + NONE_LEFT),
    ("a checkpoint's metrics cut short", lambda f: _cut(f / f"{LAST}.npz"), f"{LAST}.npz", train.main, _resume,
     "cannot be read (not a whole .npz file: .*); " + NONE_LEFT),
    ("a checkpoint's metrics of another length", lambda f: np.savez(f / f"{LAST}.npz", env_steps=np.zeros((2, 5))),
     f"{LAST}.npz", train.main, _resume, f"holds env_steps of shape [2, 5], not {EVALS} evaluations of 2 agents as "
                                         "progress.json says; " + NONE_LEFT),
    ("a checkpoint's list of files cut short", lambda f: _cut(f / f"{LAST}.json"), f"{LAST}.json", train.main,
     _resume, "is not valid JSON .*; " + NONE_LEFT),
    ("summary.json cut short", lambda f: _cut(f / "summary.json"), "summary.json", train.main, _resume,
     "is not valid JSON .*; delete it: python -m psrl_jax.train --resume {run} writes it again"),
    ("progress.json cut short, read by watch", lambda f: _cut(f / GROUP / "progress.json"), f"{GROUP}/progress.json",
     watch.main, lambda f: [str(f)], "is not valid JSON .*; " + WHOLE),
    ("sweep.json cut short", lambda f: (f / "sweep.json").write_text('{"grid": {"lr": [0.001, 0.0'), "sweep.json",
     sweep.main, lambda f: ["--resume", str(f)], "is not valid JSON .* (cut short?).*; restore it from a copy, or "
                                                 "continue the run without the sweep's table and figure"),
    ("sweep.json of another schema", lambda f: (f / "sweep.json").write_text('{"grid": [0.001, 0.01]}'), "sweep.json",
     sweep.main, lambda f: ["--resume", str(f)], "holds a list at grid, not a mapping; restore it"),
]


@pytest.mark.parametrize("what,breaks,name,main,args,says", RUN_CASES, ids=[c[0] for c in RUN_CASES])
def test_a_broken_run_folder_stops_in_one_line_naming_the_file(run, tmp_path, capsys, what, breaks, name, main, args,
                                                               says):
    folder = tmp_path / "run"
    shutil.copytree(run, folder)
    breaks(folder)
    before = _files(folder)
    line = _refused(main, args(folder), capsys)
    named = f"config file '{folder / name}'" if name.endswith(".yaml") else folder / name
    pattern = re.escape(f"error: {named} ") + re.escape(says.format(run=folder)).replace(r"\.\*", ".*")
    assert re.fullmatch(pattern + r".*\n", line), line
    assert _files(folder) == before  # nothing written, the broken file included


@pytest.mark.parametrize("text,says", [
    ("{{{", "is not valid YAML at line 1, column 4: "),
    ("lr: [1, 2\n", "is not valid YAML at line 2, column 1: "),
    ("- lr\n- 0.001\n", "must hold a mapping of keys to values"),
    ("lr_decy: 0.5\n", "is not a valid config: unknown config key 'lr_decy' (did you mean 'lr_decay'?); valid keys: "),
    ("lr: fast\n", "is not a valid config: config key 'lr' must be float, got 'fast'"),
])
def test_a_broken_config_file_stops_in_one_line_naming_it(tmp_path, capsys, text, says):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    line = _refused(train.main, ["--env", "cartpole", "--config", str(path), "--dry-run"], capsys)
    assert line.startswith(f"error: config file '{path}' {says}"), line
    assert path.read_text() == text


def test_a_broken_timing_file_stops_the_grid_before_it_trains(tmp_path, capsys):
    results = ResultsFolder(tmp_path / "results")
    results.path.mkdir()
    for text, says in (('{"envs": {"cartpole": {"cells": {"psrl": {"wall_s": 1', "is not valid JSON at line 1, column"),
                       ('{"envs": {"cartpole": {"cells": []}}}', "holds a list at envs.cartpole.cells, not a mapping")):
        results.timing_file.write_text(text)
        line = _refused(reproduce.main, ["--envs", "cartpole", "--cells", "psrl", "--seeds", "1", "--out",
                                         str(results.path), *sets(TINY_DDQN)], capsys)
        assert line.startswith(f"error: {results.timing_file} {says}") and "; delete it: the cells are kept" in line
        assert sorted(p.name for p in results.path.iterdir()) == ["timing.json"]  # nothing trained or written
        assert results.timing_file.read_text() == text


def test_a_broken_cell_of_a_grid_stops_its_merge_and_its_report_in_one_line(run, tmp_path, capsys):
    """A grid's cell folder: its run.json read by --merge, its probe.json and metrics.csv by the report."""
    source, out = ResultsFolder(tmp_path / "machine-a"), ResultsFolder(tmp_path / "results")
    cell = source.cell("cartpole", "psrl")
    shutil.copytree(run, cell.path)
    _cut(cell.spec_file)
    line = _refused(reproduce.main, ["--merge", str(source.path), "--out", str(out.path)], capsys)
    assert line.startswith(f"error: {cell.spec_file} is not valid JSON at line ") and not out.path.exists()
    shutil.copy(run / "run.json", cell.spec_file)
    for path, says in ((cell.probe_file, "is not valid JSON at line 1, column 13 (cut short?)"),
                       (cell.metrics_file, "has a row of another length at line ")):
        shutil.copy(run / "metrics.csv", cell.metrics_file)
        cell.probe_file.write_text('{"agents": [')
        if path == cell.metrics_file:
            cell.probe_file.write_text('{"agents": []}')
            _cut(cell.metrics_file)
        before = _files(source.path)
        with pytest.raises(BrokenFile) as e:
            read.read_env(source, "cartpole")
        assert str(e.value).startswith(f"{path} {says}") and "\n" not in str(e.value)
        assert _files(source.path) == before


def test_a_run_folder_of_an_older_version_is_read_as_it_was(run, tmp_path):
    """run.json without version or digest, checkpoints without their list of files: what psrl-jax wrote
    before it kept them is still resumed, watched and probed."""
    folder = RunFolder(tmp_path / "old")
    shutil.copytree(run, folder.path)
    _json(folder.spec_file, lambda s: {"agents": s["agents"], "chunk": s["chunk"]})
    (folder.path / f"{LAST}.json").unlink()
    config, agents, _ = folder.load_spec()
    assert config == RunFolder(run).load_spec()[0] and len(agents) == 2
    assert folder.evals_done([0, 1]) == [EVALS, EVALS] and folder.load_part([0, 1]) is not None
