"""--log tensorboard and --log wandb: read back with TensorBoard's and W&B's own readers, the curves are
metrics.csv's, one series per agent and metric."""

from __future__ import annotations

import csv
import json
from collections import defaultdict

import pytest
from conftest import TINY_DDQN, sets

from psrl_jax import loggers, train


def _csv(run) -> dict[int, list[dict]]:
    rows = defaultdict(list)
    for r in csv.DictReader(open(run / "metrics.csv")):
        rows[int(r["agent"])].append(r)
    return rows


def test_tensorboard_gets_every_agents_curves_and_hyperparameters(tmp_path):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    run = tmp_path / "run"
    assert train.main(["--env", "cartpole", "--k", "0,1", "--seeds", "2", "--no-progress", "--log", "tensorboard",
                       "--out", str(run), *sets(TINY_DDQN)]) == 0
    rows = _csv(run)
    assert sorted(p.name for p in (run / "tensorboard").iterdir()) == [f"agent-{i:03d}" for i in range(4)]
    for agent, evals in rows.items():
        events = EventAccumulator(str(run / "tensorboard" / f"agent-{agent:03d}"))
        events.Reload()
        tags = set(events.Tags()["scalars"])
        assert {"return", "state_mse", "state_mse/x_dot", "train_td_loss", "epsilon"} <= tags
        for tag, column in (("return", "return"), ("state_mse/theta_dot", "state_mse_theta_dot"),
                            ("train_td_loss", "train_td_loss")):
            got = [(e.step, e.value) for e in events.Scalars(tag)]
            assert got == [(int(r["env_steps"]), pytest.approx(float(r[column]), rel=1e-5)) for r in evals], tag
        hparams = EventAccumulator(str(run / "tensorboard" / f"agent-{agent:03d}" / "hparams"))
        hparams.Reload()
        assert hparams.Scalars("hparam/final_return")[0].value == pytest.approx(float(evals[-1]["return"]), rel=1e-5)


def _wandb_records(path):
    """The protobuf records of a W&B transaction log (.wandb): after a 7-byte header (":W&B", a magic
    number, a version), LevelDB-log blocks of 32 KiB whose records carry a 7-byte header (CRC, length,
    type: 1 whole, 2 first, 3 middle, 4 last part)."""
    data = path.read_bytes()
    assert data[:4] == b":W&B"
    pos, part = 7, b""
    while pos + 7 <= len(data):
        if 32768 - pos % 32768 < 7:  # a block's tail too short for a header is padding
            pos += 32768 - pos % 32768
            continue
        length, kind = int.from_bytes(data[pos + 4:pos + 6], "little"), data[pos + 6]
        part, pos = part + data[pos + 7:pos + 7 + length], pos + 7 + length
        if kind in (1, 4):
            yield part
            part = b""


def test_wandb_logs_every_agent_offline(tmp_path, monkeypatch):
    pytest.importorskip("wandb")
    from wandb.proto import wandb_internal_pb2

    monkeypatch.setenv("WANDB_MODE", "offline")
    monkeypatch.setenv("WANDB_SILENT", "true")
    run = tmp_path / "run"
    assert train.main(["--env", "cartpole", "--seeds", "2", "--no-progress", "--log", "wandb", "--out", str(run),
                       *sets(TINY_DDQN)]) == 0
    (log,) = (run / "wandb").glob("wandb/offline-run-*/*.wandb")
    history = []
    for data in _wandb_records(log):
        record = wandb_internal_pb2.Record()
        record.ParseFromString(data)
        if record.WhichOneof("record_type") == "history":
            history.append({i.key or "/".join(i.nested_key): json.loads(i.value_json) for i in record.history.item})
    for agent, evals in _csv(run).items():
        logged = [(h["env_steps"], h[f"agent-{agent:03d}/return"]) for h in history if f"agent-{agent:03d}/return" in h]
        assert logged == [(int(r["env_steps"]), pytest.approx(float(r["return"]), rel=1e-5)) for r in evals]


def test_a_logger_whose_library_is_missing_is_one_line(monkeypatch, tmp_path, capsys):
    monkeypatch.setitem(loggers.LOGGERS, "tensorboard", ("no_such_library", "psrl-jax[tensorboard]"))
    assert train.main(["--env", "cartpole", "--log", "tensorboard", "--out", str(tmp_path / "r")]) == 2
    assert capsys.readouterr().err == ("error: --log tensorboard needs no_such_library: "
                                       "pip install 'psrl-jax[tensorboard]'\n")
    assert not (tmp_path / "r").exists()  # refused before anything was written
